"""``python -m needlebend.cli``."""

from .app import main

main()
