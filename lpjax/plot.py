"""``python -m lpjax.plot``: the figures of a run directory (:mod:`lpjax.figures.command`)."""

import sys

from lpjax.figures.command import *  # noqa: F401,F403 (the old module path)
from lpjax.figures.command import main

if __name__ == "__main__":
    sys.exit(main())
