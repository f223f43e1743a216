"""``python -m lpjax.sweep``."""

import sys

from lpjax.sweep.executor import main

if __name__ == "__main__":
    sys.exit(main())
