"""``python -m lpjax.sweep``."""

import sys

from lpjax.sweep.command import main

if __name__ == "__main__":
    sys.exit(main())
