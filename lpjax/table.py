"""``python -m lpjax.table``: Table I regenerated (:mod:`lpjax.paper.table`)."""

import sys

from lpjax.paper.table import *  # noqa: F401,F403 (the old module path)
from lpjax.paper.table import main

if __name__ == "__main__":
    sys.exit(main())
