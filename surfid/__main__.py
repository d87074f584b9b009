"""``python -m surfid`` runs the command line."""

from surfid.cli import main

if __name__ == "__main__":  # pragma: no cover
    main()
