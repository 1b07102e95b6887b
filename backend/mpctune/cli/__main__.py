"""``python -m mpctune.cli``: the same as the ``mpctune`` console script."""

from mpctune.cli import main

main()
