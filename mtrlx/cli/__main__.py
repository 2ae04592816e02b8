"""``python -m mtrlx.cli``: the ``mtrlx`` command."""

from mtrlx.cli.app import main

main()
