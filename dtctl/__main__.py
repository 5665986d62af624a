"""``python -m dtctl``: the same command-line interface as ``dtctl`` (:mod:`dtctl.cli.main`)."""

from dtctl.cli.main import main

if __name__ == "__main__":
    main()
