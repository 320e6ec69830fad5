"""``python -m mrtool.cli``: the same as the ``mrtool`` console script."""

from mrtool.cli import main

main()
