"""``python -m lpjax.bench``: the named benchmark workloads (:mod:`lpjax.paper.bench`)."""

import sys

from lpjax.paper.bench import *  # noqa: F401,F403 (the old module path)
from lpjax.paper.bench import main

if __name__ == "__main__":
    sys.exit(main())
