"""The paper's liveness threshold from the required speed ratio, in plain Python (no JAX): the
default of ``liveness.thresh`` (the config's ``${lpjax.thresh_from_zeta:${liveness.zeta}}``,
registered by :mod:`lpjax.config.schema`, which composes configs without starting JAX)."""

from __future__ import annotations

import math


def threshold_from_zeta(zeta: float) -> float:
    """The paper's ell_thresh = pi/4 - atan(1/zeta) [rad] (0.3218 for zeta = 2); zeta >= 1."""
    return math.pi / 4 - math.atan(1.0 / zeta)
