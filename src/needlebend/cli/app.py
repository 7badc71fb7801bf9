"""The ``needlebend`` command group, its entry point and its error handling.

Lengths are in millimetres and loads in newtons on the command line (the flag
names say so); everything is converted to SI at this edge. ``--json`` prints
one JSON object for programs; otherwise rich tables for people.

Bad input exits with code 2 and one line ``error: ...`` naming the field and
the allowed range; a file that cannot be read or written, with one line naming
it and the system's reason; no traceback. ``needlebend`` alone prints the
usage and exits 0.

Each section of commands lives in its own module (``cli/model.py``,
``cli/sensing.py``, ...) with a ``register(group)`` function. The group loads a
section only when one of its commands is run (or ``--help`` lists them all),
so ``needlebend --version`` imports neither numpy nor any command.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import MutableMapping
from pathlib import Path

import click

from . import version_text

#: section module (under needlebend.cli) -> the commands its register() adds
SECTIONS: dict[str, tuple[str, ...]] = {
    "model": ("free-space", "predict", "identify", "demo"),
    "sensing": ("virtual-sensor", "tip-load"),
    "imaging": ("track-us", "segment"),
    "experiments": ("simulate", "check", "evaluate", "demo-chain"),
    "live": ("serve", "replay"),
    "plan": ("plan",),
    "sample": ("sample",),
}


class _LazyCommands(MutableMapping):
    """The group's command table: a section's commands are registered on first look-up.

    A command not listed in :data:`SECTIONS` is found by loading every section.
    """

    def __init__(self):
        self._loaded: dict[str, click.Command] = {}
        self._pending = dict(SECTIONS)

    def _load(self, section: str) -> None:
        if self._pending.pop(section, None) is None:
            return
        holder = click.Group()
        importlib.import_module(f"{__package__}.{section}").register(holder)
        for name, cmd in holder.commands.items():
            self._loaded.setdefault(name, cmd)

    def _load_all(self) -> None:
        for section in list(self._pending):
            self._load(section)

    def _find(self, name: str) -> None:
        if name in self._loaded:
            return
        for section, names in list(self._pending.items()):
            if name in names:
                self._load(section)
                return
        self._load_all()

    def __getitem__(self, name):
        self._find(name)
        return self._loaded[name]

    def __contains__(self, name):
        self._find(name)
        return name in self._loaded

    def __setitem__(self, name, cmd):
        self._loaded[name] = cmd

    def __delitem__(self, name):
        self._find(name)
        del self._loaded[name]

    def __iter__(self):
        self._load_all()
        return iter(dict(self._loaded))

    def __len__(self):
        self._load_all()
        return len(self._loaded)


class LazyGroup(click.Group):
    """A :class:`click.Group` whose commands are imported when used."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.commands = _LazyCommands()


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]}, no_args_is_help=True)
@click.version_option(message=version_text())
def cli():
    """Flexible-needle tip deflection: model, identification from one image, prediction.

    Lengths in mm, loads in N, as the flag names say. Deflections are positive
    in the direction of the tip load.
    """


# ---------------------------------------------------------------------- entry point
def main(argv: list[str] | None = None) -> int:
    """Console entry point: one-line errors with exit code 2; no arguments: the usage, exit 0."""
    try:
        rv = cli.main(args=argv, prog_name="needlebend", standalone_mode=False)
    except click.exceptions.NoArgsIsHelpError as exc:
        click.echo(exc.ctx.get_help() if exc.ctx is not None else exc.format_message())
        sys.exit(0)
    except click.exceptions.UsageError as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(2)
    except click.exceptions.ClickException as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code if exc.exit_code else 2)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(1)
    except ValueError as exc:
        click.echo(f"error: {str(exc).splitlines()[0]}", err=True)
        sys.exit(2)
    except OSError as exc:  # a file or folder the user named cannot be read or written
        reason = exc.strerror or str(exc).splitlines()[0]
        if isinstance(exc, FileExistsError) and exc.filename and not Path(exc.filename).is_dir():
            reason = "exists and is not a folder"
        click.echo(f"error: {exc.filename}: {reason}" if exc.filename else f"error: {reason}", err=True)
        sys.exit(2)
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
