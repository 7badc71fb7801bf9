"""``python -m needlebend.cli``."""

from . import main

main()
