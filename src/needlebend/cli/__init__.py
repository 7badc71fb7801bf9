"""The ``needlebend`` command line: each module registers one domain's commands.

The CLI only parses and prints; every rule and computation lives in the library.
``needlebend --version`` is answered here, before click or any command is
imported (the same text as click's ``--version``); everything else goes to
:func:`needlebend.cli.app.main`.
"""

from __future__ import annotations

import sys

__all__ = ["cli", "main", "version_text"]


def version_text() -> str:
    """What ``needlebend --version`` prints."""
    from .. import __version__
    from ..model.kernel import kernel_name

    return f"needlebend, version {__version__} (lumped-model kernel: {kernel_name()})"


def main(argv: list[str] | None = None) -> int:
    """Console entry point (see :func:`needlebend.cli.app.main`)."""
    args = sys.argv[1:] if argv is None else list(argv)
    if args == ["--version"]:
        print(version_text())
        sys.exit(0)
    from .app import main as run

    return run(args)


def __getattr__(name: str):
    if name == "cli":
        from .app import cli

        return cli
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
