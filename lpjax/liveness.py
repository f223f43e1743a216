"""Liveness (paper Sec. IV-B): detecting symmetric, deadlock-prone pairs and resolving them by a
minimally invasive change of speed.

Liveness angle of a pair (i, j) with dp = p_j - p_i, dv = v_j - v_i:

    theta = arccos( clip(<dp, dv> / (|dp| |dv| + eps), -1, 1) ) in [0, pi].

Approaching head-on gives theta = pi, receding gives 0. The paper states ell = theta and flags
ell <= ell_thresh, which as written never flags an approaching pair; the released code folds,
ell = min(theta, pi - theta), which flags near-collinear approach and recession alike.
``approaching_only`` keeps the fold but flags only pairs with <dp, dv> < 0.

Resolution: the liveness set of a pair's speeds (s_i, s_j) >= 0 is the union of the two convex
cones {s_i >= zeta s_j} and {s_j >= zeta s_i}. The joint speed is projected on its nearest
point; the robot made slower "yields". The heading is untouched: each robot scales its own
reference speed by s_new / s (applied through the control input, never by writing the state).
An exact tie (s_i == s_j) is broken by robot index: the lower index yields, as in the released
code, where robot 0 is the one perturbed.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from lpjax.geometry import safe_norm


def _safe_arccos(cosine: Array) -> Array:
    """arccos with value exact on [-1, 1] and a zero (finite) gradient at +-1."""
    inside = jnp.abs(cosine) < 1
    return jnp.where(inside, jnp.arccos(jnp.where(inside, cosine, 0.0)), jnp.where(cosine > 0, 0.0, jnp.pi))


def relative_angle(relative_position: Array, relative_velocity: Array, epsilon: Array) -> Array:
    """theta = arccos(<dp, dv> / (|dp| |dv| + eps)) in [0, pi] [rad]; pi/2 when dv = 0."""
    cosine = (relative_position @ relative_velocity) / (
        safe_norm(relative_position) * safe_norm(relative_velocity) + epsilon
    )
    return _safe_arccos(jnp.clip(cosine, -1.0, 1.0))


def liveness_angle(relative_position: Array, relative_velocity: Array, epsilon: Array, fold: bool = True) -> Array:
    """The liveness value ell [rad] of a pair: theta, folded to min(theta, pi - theta) if ``fold``."""
    theta = relative_angle(relative_position, relative_velocity, epsilon)
    return jnp.minimum(theta, jnp.pi - theta) if fold else theta


def deadlock_flag(
    relative_position: Array,
    relative_velocity: Array,
    threshold: Array,
    epsilon: Array,
    fold: bool = True,
    approaching_only: bool = False,
) -> Array:
    """True where ell <= threshold (and, with ``approaching_only``, the pair closes in)."""
    flagged = liveness_angle(relative_position, relative_velocity, epsilon, fold) <= threshold
    if approaching_only:
        flagged = flagged & (relative_position @ relative_velocity < 0)
    return flagged


def threshold_from_zeta(zeta: float) -> float:
    """The paper's ell_thresh = pi/4 - atan(1/zeta) (0.3218 for zeta = 2)."""
    import math

    return math.pi / 4 - math.atan(1.0 / zeta)


class SpeedProjection(NamedTuple):
    """speeds (2,): the nearest point of the liveness set; yielding: index (0 or 1) of the robot
    that ends slower; distance: how far the joint speed moved (0 when already live)."""

    speeds: Array
    yielding: Array
    distance: Array


def project_to_liveness_set(speed_i: Array, speed_j: Array, zeta: Array) -> SpeedProjection:
    """Nearest point of {s_i >= zeta s_j} U {s_j >= zeta s_i} to (s_i, s_j), speeds >= 0, zeta >= 1."""
    norm = jnp.sqrt(1.0 + zeta**2)
    # signed margins of the two half-planes; the projection on a violated one moves along its normal
    margin_i_fast = speed_i - zeta * speed_j  # >= 0: i fast enough, j yields
    margin_j_fast = speed_j - zeta * speed_i  # >= 0: j fast enough, i yields
    live = (margin_i_fast >= 0) | (margin_j_fast >= 0)
    # distances to each cone's boundary; ties (equal speeds) -> robot i (lower index) yields
    j_yields = -margin_i_fast < -margin_j_fast
    step_i_fast = -margin_i_fast / (norm**2)
    step_j_fast = -margin_j_fast / (norm**2)
    projected_i_fast = jnp.stack([speed_i + step_i_fast, speed_j - zeta * step_i_fast])
    projected_j_fast = jnp.stack([speed_i - zeta * step_j_fast, speed_j + step_j_fast])
    projected = jnp.where(j_yields, projected_i_fast, projected_j_fast)
    original = jnp.stack([speed_i, speed_j])
    speeds = jnp.where(live, original, projected)
    yielding = jnp.where(j_yields, 1, 0)
    return SpeedProjection(speeds=speeds, yielding=yielding, distance=safe_norm(speeds - original))


def speed_scale(new_speed: Array, speed: Array, floor: Array) -> Array:
    """Factor s_new / s applied to a robot's reference speed (1 below ``floor`` [m/s])."""
    moving = speed > floor
    return jnp.where(moving, new_speed / jnp.where(moving, speed, 1.0), 1.0)
