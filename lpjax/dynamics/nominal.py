"""Nominal (safety-unaware) force controllers.

The nominal force is LQR on a double integrator per axis (state [p, v], input the force F,
v' = F / m), plus feed-forward of the reference acceleration and of gravity:

    F_nom = Kp (x_d - p) + Kd (v_d - v) + m a_d + m g e3.

Gains come from the continuous algebraic Riccati equation for the weights Q, R (scipy), never
typed in; for Q = I6, R = I3 and m = 0.92 they are Kp = 1, Kd = sqrt(1 + 2m) = 1.68523.

Two references are provided:

- :func:`cosine_reference` -- the released code's cosine blend from a start to the goal over a
  horizon ``Ts`` (a set-point once ``t > Ts``);
- :func:`goal_velocity_reference` -- a velocity reference toward the goal at a preferred speed,
  tapering linearly inside ``taper_distance`` (the ``paper`` preset; the liveness step scales
  its speed).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
import scipy.linalg
from jax import Array

from lpjax.dynamics.geometry import safe_norm


class NominalGains(NamedTuple):
    """Dynamic LQR gains: position_gain Kp (3, 3) [N/m], velocity_gain Kd (3, 3) [N s/m]."""

    position_gain: Array
    velocity_gain: Array


def lqr_gains(mass: float, state_weight=1.0, input_weight=1.0) -> tuple[np.ndarray, np.ndarray]:
    """LQR gains (Kp, Kd), each (3, 3), of the 3-D double integrator v' = F / m.

    ``state_weight`` is Q (a scalar times I6 or a (6, 6) matrix on [p, v]); ``input_weight`` is
    R (a scalar times I3 or a (3, 3) matrix). Solved with ``scipy.linalg.solve_continuous_are``.
    """
    a = np.zeros((6, 6))
    a[:3, 3:] = np.eye(3)
    b = np.zeros((6, 3))
    b[3:, :] = np.eye(3) / mass
    q = np.asarray(state_weight, dtype=np.float64)
    q = q * np.eye(6) if q.ndim == 0 else q
    r = np.asarray(input_weight, dtype=np.float64)
    r = r * np.eye(3) if r.ndim == 0 else r
    riccati = scipy.linalg.solve_continuous_are(a, b, q, r)
    gain = np.linalg.solve(r, b.T @ riccati)  # (3, 6): F = -K [p - x_d, v - v_d]
    return gain[:, :3], gain[:, 3:]


def make_nominal_gains(mass: float, state_weight=1.0, input_weight=1.0, dtype=jnp.float32) -> NominalGains:
    """:func:`lqr_gains` as a :class:`NominalGains` pytree of ``dtype``."""
    kp, kd = lqr_gains(mass, state_weight, input_weight)
    return NominalGains(jnp.asarray(kp, dtype), jnp.asarray(kd, dtype))


def cosine_reference(time: Array, start: Array, goal: Array, horizon: Array):
    """Cosine blend from ``start`` to ``goal`` (both (3,)) over ``horizon`` [s] at ``time`` [s].

    With phi = pi t / Ts: x_d = x0 + (g - x0)(1 - cos phi)/2, v_d = (g - x0)(pi / (2 Ts)) sin phi,
    a_d = (g - x0)(pi / Ts)^2 cos(phi) / 2; for t > Ts (or Ts <= 0) the goal as a set-point.
    Returns (x_d, v_d, a_d), each (3,).
    """
    dtype = start.dtype
    time = jnp.asarray(time, dtype)
    horizon = jnp.asarray(horizon, dtype)
    running = (time <= horizon) & (horizon > 0)
    safe_horizon = jnp.where(running, horizon, 1.0)
    phase = jnp.pi * time / safe_horizon
    span = goal - start
    position = start + span * (1 - jnp.cos(phase)) / 2
    velocity = span * (jnp.pi / (2 * safe_horizon)) * jnp.sin(phase)
    acceleration = span * (jnp.pi / safe_horizon) ** 2 * jnp.cos(phase) / 2
    zeros = jnp.zeros_like(goal)
    return (
        jnp.where(running, position, goal),
        jnp.where(running, velocity, zeros),
        jnp.where(running, acceleration, zeros),
    )


def rebuilt_cosine_reference(time: Array, stale_start: Array, goal: Array, end_time: Array, divisor: Array):
    """The released code's reference: a cosine blend rebuilt every control step.

    Rebuilt at the shared clock ``time`` [s] from ``stale_start`` (3,) (the robot's position one
    step earlier) to ``goal`` over the horizon Ts = (end_time - time) / divisor (20 and 4 in the
    code) and evaluated at ``time``; once time > Ts (t > 4 s in the code) it is the goal as a
    plain set-point. Returns (x_d, v_d, a_d), each (3,).
    """
    horizon = (end_time - time) / divisor
    return cosine_reference(time, stale_start, goal, horizon)


def goal_velocity_reference(position: Array, goal: Array, preferred_speed: Array, taper_distance: Array) -> Array:
    """Velocity reference (3,) [m/s] toward ``goal`` at ``preferred_speed``, tapering near it.

    Speed is ``preferred_speed * min(1, d / taper_distance)`` with d the distance to the goal,
    so the reference is smooth at the goal (where it is zero).
    """
    offset = goal - position
    distance = safe_norm(offset)
    taper = jnp.minimum(1.0, distance / taper_distance)
    direction = offset / jnp.where(distance > 0, distance, 1.0)
    return preferred_speed * taper * direction


def nominal_force(
    position: Array,
    velocity: Array,
    reference_position: Array,
    reference_velocity: Array,
    reference_acceleration: Array,
    gains: NominalGains,
    mass: Array,
    gravity: Array,
) -> Array:
    """F_nom = Kp (x_d - p) + Kd (v_d - v) + m a_d + m g e3, shape (3,) [N]."""
    e3 = jnp.array([0.0, 0.0, 1.0], position.dtype)
    return (
        gains.position_gain @ (reference_position - position)
        + gains.velocity_gain @ (reference_velocity - velocity)
        + mass * reference_acceleration
        + mass * gravity * e3
    )
