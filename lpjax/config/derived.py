"""Key defaults derived from other keys' values, in plain Python (no JAX): the resolvers that
:mod:`lpjax.config.schema` registers compute them while a config is composed."""

from __future__ import annotations

import math


def threshold_from_zeta(zeta: float) -> float:
    """``liveness.thresh``'s default ``${lpjax.thresh_from_zeta:${liveness.zeta}}``: the paper's
    ell_thresh = pi/4 - atan(1/zeta) [rad] (0.3218 for zeta = 2); zeta >= 1, the required speed ratio."""
    return math.pi / 4 - math.atan(1.0 / zeta)
