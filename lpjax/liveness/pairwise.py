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

The released code instead always perturbs robot 0 and writes its velocity state after every
sub-step (:func:`velocity_state_perturbation`), driving |v_0| to |v_1| / zeta.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from lpjax.dynamics.geometry import safe_norm
from lpjax.config.derived import threshold_from_zeta  # noqa: F401 (re-exported; liveness.thresh default)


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


class SpeedProjection(NamedTuple):
    """speeds (2,): the nearest point of the liveness set; yielding: index (0 or 1) of the robot
    that ends slower; distance: how far the joint speed moved (0 when already live)."""

    speeds: Array
    yielding: Array
    distance: Array


def project_to_cone(speed_fast: Array, speed_slow: Array, zeta: Array) -> tuple[Array, Array]:
    """Nearest point of the cone {s_fast >= zeta s_slow} to (s_fast, s_slow) (unchanged if inside).

    Outside, the joint speed moves along the cone boundary's normal (1, -zeta): the fast robot
    speeds up and the slow one slows down. Returns (new_fast, new_slow).
    """
    margin = speed_fast - zeta * speed_slow
    step = jnp.maximum(-margin, 0.0) / (1.0 + zeta**2)
    return speed_fast + step, speed_slow - zeta * step


def project_to_liveness_set(speed_i: Array, speed_j: Array, zeta: Array) -> SpeedProjection:
    """Nearest point of {s_i >= zeta s_j} U {s_j >= zeta s_i} to (s_i, s_j), speeds >= 0, zeta >= 1."""
    # the nearer cone is the one whose boundary is violated less; ties (equal speeds) -> robot i
    # (lower index) yields
    j_yields = -(speed_i - zeta * speed_j) < -(speed_j - zeta * speed_i)
    i_fast = jnp.stack(project_to_cone(speed_i, speed_j, zeta))
    j_fast_j, j_fast_i = project_to_cone(speed_j, speed_i, zeta)
    projected = jnp.where(j_yields, i_fast, jnp.stack([j_fast_i, j_fast_j]))
    original = jnp.stack([speed_i, speed_j])
    yielding = jnp.where(j_yields, 1, 0)
    return SpeedProjection(speeds=projected, yielding=yielding, distance=safe_norm(projected - original))


#: The released code's epsilon in the velocity-state perturbation [m/s].
VELOCITY_PERTURBATION_EPSILON = 1e-6


def velocity_state_perturbation(velocity: Array, partner_speed: Array, zeta: Array) -> Array:
    """The released code's perturbation of the yielding robot's velocity state (3,) [m/s].

    With c = (|v|, s_partner) and the unit ray d = (1, zeta) / |(1, zeta)| of the boundary
    |v| = s_partner / zeta, the joint speed is projected on the ray and v rescaled to its first
    component: v <- v ((c . d) d)_0 / (|v| + 1e-6). Direction kept; repeated (the code applies it
    after every RK4 sub-step) |v| converges to s_partner / zeta, slowing the robot down or
    speeding it up. (The code writes the factor as zeta_code = 0.33 = 1 / zeta.)
    """
    speed = safe_norm(velocity)
    norm2 = 1.0 + zeta**2
    target = (speed + zeta * partner_speed) / norm2  # ((c . d) d)_0
    return velocity * (target / (speed + VELOCITY_PERTURBATION_EPSILON))


def speed_scale(new_speed: Array, speed: Array, floor: Array) -> Array:
    """Factor s_new / s applied to a robot's reference speed (1 below ``floor`` [m/s])."""
    moving = speed > floor
    return jnp.where(moving, new_speed / jnp.where(moving, speed, 1.0), 1.0)
