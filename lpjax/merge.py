"""``python -m lpjax.merge``: shards into one sweep's tables (:mod:`lpjax.sweep.merge`)."""

import sys

from lpjax.sweep.merge import *  # noqa: F401,F403 (the old module path)
from lpjax.sweep.merge import main

if __name__ == "__main__":
    sys.exit(main())
