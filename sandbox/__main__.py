"""``python -m sandbox`` runs the ``sandbox`` command line."""

import sys

from sandbox.cli import main

if __name__ == "__main__":
    sys.exit(main())
