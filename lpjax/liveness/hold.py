"""Holding a liveness yield across control steps (``liveness.hold``).

The paper's liveness step (:func:`lpjax.controllers.livepoint.liveness_decision`) is memoryless:
a pair acts only in the steps its liveness value ell is at or below ``liveness.thresh``. Once the
yield has made the speeds differ, ell rises above the threshold, the flag drops and both robots
return to their preferred speeds. A hold keeps the pair, and its roles, until a release rule says
the deadlock-prone approach is over.

State (:class:`HoldState`, carried from one control step to the next by the joint stage): a
(k, k) bool matrix ``yields``, ``yields[i, j]``: robot i yields to robot j in a held pair (for a
held pair exactly one of ``[i, j]`` and ``[j, i]`` is set).

One step (:func:`hold_step`), from the step-start states:

1. a pair held after the previous step stays held when both robots are still controlled and
   moving and the release rule does not hold for it now;
2. the pairs that act this step are the held ones and the ones the paper's detection flags now
   (the hold only adds pairs: every pair the paper flags still acts). A held pair keeps its
   roles even where the detection flags it again; a pair flagged afresh takes the detection's
   roles (``fidelity.yielding_robot``);
3. for every acting pair with yielder y and leader l the factor is recomputed from the current
   speeds with those roles: (s_l, s_y) is projected on the cone {s_l >= zeta s_y} (unchanged
   inside it; outside, moved along (1, -zeta):
   s_l' = s_l + m, s_y' = s_y - zeta m, m = (zeta s_y - s_l) / (1 + zeta^2)), and each robot's
   factor is s'/s (1 below ``liveness.speed_floor``). A robot in several acting pairs takes the
   smallest factor; a robot in none keeps 1. So the yielder is pulled back to
   s_y <= s_l / zeta every step it drifts out of the cone, and left alone while it is inside;
4. every acting pair is held after this step with the roles it acted with.

Release rules (``liveness.hold``), evaluated on the step-start states of the step:

- ``none``: nothing is held (the paper's behaviour; the joint stage carries no state);
- ``angle``: hysteresis on the detection itself: released when the detection with
  ``liveness.release_thresh`` in place of ``liveness.thresh`` no longer flags the pair, i.e.
  ell > release_thresh, or, where the detection counts approaching pairs only
  (``fidelity.liveness_approaching_only``), <dp, dv> >= 0. (Without that second clause a folded
  ell stays near 0 for a pair receding along its line of centres, and the pair would stay held
  after passing.)
- ``passed``: released once the pair's closest approach (of the straight-line relative motion)
  has passed, <dp, dv> > 0 (the distance grows), or the distance |dp| exceeds
  ``liveness.release_distance``. The distance only grows while <dp, dv> > 0, so the distance
  clause decides only whether a pair flagged beyond that range is held at all.

Here dp = p_j - p_i [m], dv = v_j - v_i [m/s] of pair (i, j). Everything is over (k, k) pair
arrays with a validity mask, fixed shapes, no Python branching on values.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from lpjax.config.choices import HOLDS  # noqa: F401 (liveness.hold's choices, declared there)
from lpjax.liveness.pairwise import liveness_angle, project_to_cone, speed_scale


class HoldState(NamedTuple):
    """The held pairs after a control step: yields (k, k) bool, [i, j]: robot i yields to robot j."""

    yields: Array


def initial_state(k: int) -> HoldState:
    """Nothing held (the start of a run)."""
    return HoldState(jnp.zeros((k, k), bool))


class PairGeometry(NamedTuple):
    """The quantities the release rules read, per ordered pair [i, j] (k, k): angle [rad], the
    liveness value ell of the pair (as the detection computes it); approach [m^2/s],
    <p_j - p_i, v_j - v_i> (> 0: separating); distance [m], |p_j - p_i|."""

    angle: Array
    approach: Array
    distance: Array


def pair_geometry(positions: Array, velocities: Array, epsilon: Array, fold: bool) -> PairGeometry:
    """:class:`PairGeometry` of every pair from positions (k, 3) [m] and velocities (k, 3) [m/s]."""
    relative_position = positions[None, :, :] - positions[:, None, :]  # [i, j] = p_j - p_i
    relative_velocity = velocities[None, :, :] - velocities[:, None, :]
    angle = jax.vmap(jax.vmap(lambda dp, dv: liveness_angle(dp, dv, epsilon, fold)))(relative_position,
                                                                                    relative_velocity)
    approach = jnp.sum(relative_position * relative_velocity, axis=-1)
    distance = jnp.sqrt(jnp.sum(relative_position * relative_position, axis=-1))
    return PairGeometry(angle, approach, distance)


def released(rule: str, geometry: PairGeometry, release_threshold: Array, release_distance: Array,
             approaching_only: bool) -> Array:
    """(k, k) bool: the pairs whose hold the rule ``rule`` (``angle`` or ``passed``) releases now.

    ``release_threshold`` [rad] (rule ``angle``), ``release_distance`` [m] (rule ``passed``),
    ``approaching_only``: the detection counts approaching pairs only (rule ``angle``)."""
    if rule == "angle":
        release = geometry.angle > release_threshold
        if approaching_only:
            release = release | (geometry.approach >= 0)
        return release
    if rule == "passed":
        return (geometry.approach > 0) | (geometry.distance > release_distance)
    raise ValueError(f"liveness.hold: {rule!r} has no release rule (one of {HOLDS[1:]})")


class HeldPairs(NamedTuple):
    """The pairs acting in one step (k, k): active bool (flagged now or held); yields bool,
    [i, j]: robot i yields to robot j (active pairs only); kept bool: held over from the
    previous step (whether or not the detection flags it again)."""

    active: Array
    yields: Array
    kept: Array


def combine(previous: HoldState, flag: Array, fresh_yields: Array, valid: Array, release: Array) -> HeldPairs:
    """This step's acting pairs and roles (all (k, k) bool).

    ``flag``: the detection's flags now (symmetric, valid pairs only); ``fresh_yields``: its
    roles ([i, j]: i would yield to j; read where ``flag``); ``valid``: both robots controlled and
    moving, i != j; ``release``: the release rule holds now.
    """
    held = previous.yields | previous.yields.T
    kept = held & valid & ~release
    yields = jnp.where(kept, previous.yields, fresh_yields & flag)
    return HeldPairs(kept | flag, yields, kept)


def pair_factors(speed: Array, pairs: HeldPairs, zeta: Array, floor: Array) -> tuple[Array, Array]:
    """Each robot's speed factor (k,) and the partner (k,) int it yields to, from the current
    speeds (k,) [m/s] and the acting pairs' roles (the projection of the module docstring).

    The partner of a robot that yields to several is the slowest of them (as in the paper's
    step); 0 for a robot that yields to none.
    """
    own = speed[:, None]
    other = speed[None, :]
    # [i, j] with i yielding: j is the leader, (s_j, s_i) onto {s_j >= zeta s_i}
    _, yielding_speed = project_to_cone(other, own, zeta)
    # [i, j] with j yielding: i is the leader, (s_i, s_j) onto {s_i >= zeta s_j}
    leading_speed, _ = project_to_cone(own, other, zeta)
    new_speed = jnp.where(pairs.yields, yielding_speed, leading_speed)
    factor = speed_scale(new_speed, own, floor)
    factor = jnp.min(jnp.where(pairs.active, factor, jnp.inf), axis=1)
    factor = jnp.where(jnp.isfinite(factor), factor, 1.0)
    yields_to = pairs.active & pairs.yields
    partner = jnp.argmin(jnp.where(yields_to, other, jnp.inf), axis=1)
    return factor, partner


def hold_step(previous: HoldState, flag: Array, fresh_yields: Array, valid: Array, geometry: PairGeometry,
              speed: Array, rule: str, zeta: Array, floor: Array, release_threshold: Array, release_distance: Array,
              approaching_only: bool) -> tuple[HeldPairs, Array, Array, HoldState]:
    """One control step of the hold: (acting pairs, factor (k,), partner (k,), the next state).

    Arguments as in :func:`combine`, :func:`released` and :func:`pair_factors`; ``speed`` (k,)
    [m/s], ``zeta`` the required speed ratio, ``floor`` [m/s] the speed floor.
    """
    release = released(rule, geometry, release_threshold, release_distance, approaching_only)
    pairs = combine(previous, flag, fresh_yields, valid, release)
    factor, partner = pair_factors(speed, pairs, zeta, floor)
    return pairs, factor, partner, HoldState(pairs.yields & pairs.active)
