"""``python -m cass``: the ``cass`` command (also ``torchrun ... -m cass train ...``)."""

import sys

from cass.cli import main

if __name__ == "__main__":
    sys.exit(main())
