"""``python -m navtool``: the same CLI as the ``navtool`` command."""

from navtool.cli import main

main()
