"""The ``needlebend`` command line: each module registers one domain's commands.

The CLI only parses and prints; every rule and computation lives in the library.
"""

from .app import cli, main

__all__ = ["cli", "main"]
