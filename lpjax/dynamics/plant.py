"""Quadrotor rigid-body plant (paper eqs. quadrotor_dynamics1/2) and its RK4 integrator.

State ``(p, v, R, omega)``: position p [m] and velocity v [m/s] in the world frame, rotation
R in SO(3) (body to world), body angular velocity omega [rad/s]. Inputs: collective thrust
f >= 0 [N] along the body z axis and body moment M [N m].

    p' = v,   m v' = f R e3 - m g e3,   R' = R hat(omega),   I omega' = M - omega x I omega.

``PlantParams.acceleration_divisor`` is the mass (consistent physics) or 1 (the released code,
which omits the division, so every acceleration but hover is m times too large):
v' = (f R e3 - m g e3) / acceleration_divisor.

The control is held for one control step (zero-order hold) and integrated with classic RK4
in ``substeps`` equal sub-steps. All functions act on one robot; batch with ``jax.vmap``.

``plant.model=point_mass`` (:func:`point_mass_advance`) replaces the rigid body by the double
integrator the force-level CBF assumes: p' = v, v' = (F - m g e3) / acceleration_divisor with the
commanded force F itself (no thrust direction, no attitude loop); R and omega stay as they are
(level and still from rest). Under a held F the sub-steps are exact (RK4 integrates a quadratic in
time without error): p(t) = p0 + v0 t + a t^2 / 2, v(t) = v0 + a t.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from lpjax.dynamics.geometry import hat


class QuadState(NamedTuple):
    """State of one quadrotor. Shapes: position (3,), velocity (3,), rotation (3, 3), angular_velocity (3,)."""

    position: Array
    velocity: Array
    rotation: Array
    angular_velocity: Array


class PlantParams(NamedTuple):
    """Dynamic (traced) physical parameters of the plant.

    mass [kg] scalar; inertia (3, 3) [kg m^2]; inertia_inverse (3, 3); gravity [m/s^2] scalar;
    substep_dt [s] scalar, the RK4 step; acceleration_divisor [kg] scalar: the force is divided
    by it to give the acceleration (the mass, or 1 for the released code's plant).
    """

    mass: Array
    inertia: Array
    inertia_inverse: Array
    gravity: Array
    substep_dt: Array
    acceleration_divisor: Array


def make_plant_params(
    mass: float = 0.92,
    inertia: float | np.ndarray = 0.0023,
    gravity: float = 9.81,
    substep_dt: float = 1e-3,
    dtype=jnp.float32,
    divide_by_mass: bool = True,
) -> PlantParams:
    """Build :class:`PlantParams`; a scalar ``inertia`` means ``inertia * I3``.

    ``divide_by_mass=False`` gives the released code's plant, v' = f R e3 - m g e3.
    """
    inertia_matrix = np.asarray(inertia, dtype=np.float64)
    if inertia_matrix.ndim == 0:
        inertia_matrix = float(inertia_matrix) * np.eye(3)
    if inertia_matrix.shape != (3, 3):
        raise ValueError(f"plant.inertia: shape {inertia_matrix.shape} is not a scalar or (3, 3)")
    return PlantParams(
        mass=jnp.asarray(mass, dtype),
        inertia=jnp.asarray(inertia_matrix, dtype),
        inertia_inverse=jnp.asarray(np.linalg.inv(inertia_matrix), dtype),
        gravity=jnp.asarray(gravity, dtype),
        substep_dt=jnp.asarray(substep_dt, dtype),
        acceleration_divisor=jnp.asarray(mass if divide_by_mass else 1.0, dtype),
    )


def rest_state(position: Array) -> QuadState:
    """A quadrotor at rest at ``position`` (3,), level (R = I)."""
    position = jnp.asarray(position)
    zeros = jnp.zeros_like(position)
    return QuadState(position, zeros, jnp.eye(3, dtype=position.dtype), zeros)


def state_derivative(state: QuadState, thrust: Array, moment: Array, params: PlantParams) -> QuadState:
    """Time derivative of ``state`` under thrust [N] (scalar) and moment [N m] (3,)."""
    dtype = state.position.dtype
    e3 = jnp.array([0.0, 0.0, 1.0], dtype)
    body_z = state.rotation[:, 2]
    acceleration = (thrust * body_z - params.mass * params.gravity * e3) / params.acceleration_divisor
    omega = state.angular_velocity
    angular_acceleration = params.inertia_inverse @ (moment - jnp.cross(omega, params.inertia @ omega))
    return QuadState(
        position=state.velocity,
        velocity=acceleration,
        rotation=state.rotation @ hat(omega),
        angular_velocity=angular_acceleration,
    )


def point_mass_derivative(state: QuadState, force: Array, params: PlantParams) -> QuadState:
    """Time derivative of a point mass under the world-frame force ``force`` (3,) [N] plus gravity;
    rotation and angular velocity do not change."""
    dtype = state.position.dtype
    e3 = jnp.array([0.0, 0.0, 1.0], dtype)
    acceleration = (force - params.mass * params.gravity * e3) / params.acceleration_divisor
    return QuadState(state.velocity, acceleration, jnp.zeros_like(state.rotation),
                     jnp.zeros_like(state.angular_velocity))


def _axpy(scale: Array, delta: QuadState, state: QuadState) -> QuadState:
    return jax.tree.map(lambda d, s: s + scale * d, delta, state)


def rk4_step(state: QuadState, thrust: Array, moment: Array, params: PlantParams, dt: Array) -> QuadState:
    """One classic fourth-order Runge-Kutta step of length ``dt`` [s] with inputs held."""
    return rk4(lambda s: state_derivative(s, thrust, moment, params), state, dt)


def rk4(derivative: Callable[[QuadState], QuadState], state: QuadState, dt: Array) -> QuadState:
    """One classic fourth-order Runge-Kutta step of length ``dt`` [s] of ``derivative`` (state -> its rate)."""
    k1 = derivative(state)
    k2 = derivative(_axpy(dt / 2, k1, state))
    k3 = derivative(_axpy(dt / 2, k2, state))
    k4 = derivative(_axpy(dt, k3, state))
    return jax.tree.map(
        lambda s, a, b, c, d: s + dt / 6 * (a + 2 * b + 2 * c + d), state, k1, k2, k3, k4
    )


def clamp_to_plane(state: QuadState) -> QuadState:
    """Planar clamp: reset the z position to 0 (the z velocity is left as it is)."""
    return state._replace(position=state.position.at[2].set(0.0))


def advance(
    state: QuadState,
    thrust: Array,
    moment: Array,
    params: PlantParams,
    substeps: int,
    planar: bool = False,
    record_substeps: bool = False,
    after_substep: Callable[[QuadState], QuadState] | None = None,
):
    """Advance one control step: ``substeps`` RK4 steps of ``params.substep_dt`` with the input held.

    ``substeps``, ``planar`` and ``after_substep`` are static. ``after_substep`` (state -> state)
    is applied after every sub-step (after the planar clamp): the released code's liveness
    perturbation writes the velocity state there. Returns the final state, or with
    ``record_substeps`` the pair ``(final_state, states)`` where ``states`` stacks the state
    after every sub-step along a leading axis of length ``substeps``.
    """
    return _substeps(lambda current: rk4_step(current, thrust, moment, params, params.substep_dt), state, substeps,
                     planar, record_substeps, after_substep)


def point_mass_advance(
    state: QuadState,
    force: Array,
    params: PlantParams,
    substeps: int,
    planar: bool = False,
    record_substeps: bool = False,
    after_substep: Callable[[QuadState], QuadState] | None = None,
):
    """:func:`advance` for the point mass (``plant.model=point_mass``): the commanded ``force`` (3,) [N],
    world frame, held over the control step (:func:`point_mass_derivative`)."""
    return _substeps(lambda current: rk4(lambda s: point_mass_derivative(s, force, params), current,
                                         params.substep_dt), state, substeps, planar, record_substeps, after_substep)


def _substeps(one_substep, state: QuadState, substeps: int, planar: bool, record_substeps: bool, after_substep):
    """``substeps`` applications of ``one_substep`` (state -> state), each followed by the planar clamp
    and ``after_substep``; the final state, or with ``record_substeps`` (final, stacked states)."""

    def substep(current, _):
        nxt = one_substep(current)
        if planar:
            nxt = clamp_to_plane(nxt)
        if after_substep is not None:
            nxt = after_substep(nxt)
        return nxt, (nxt if record_substeps else None)

    final, trajectory = jax.lax.scan(substep, state, None, length=substeps)
    return (final, trajectory) if record_substeps else final
