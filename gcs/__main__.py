"""``python -m gcs``: the command line of ``gcs.cli.main``."""

import sys

from gcs.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
