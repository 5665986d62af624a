"""``python -m dtctl``: the same as the ``dtctl`` command."""

from dtctl.cli.main import main

main()
