"""Geometric force tracking: a desired force F (world frame) -> thrust f and moment M.

Thrust is the projection of F on the current body z axis (clipped at f >= 0, the rotors cannot
pull). The desired attitude puts the body z axis along F, keeps the current heading
(b1d = R e1; yaw is not controlled), and an attitude PD with K_R, K_omega plus the gyroscopic
feed-forward gives the moment:

    z_d = F / |F|,  y_d = z_d x b1d (normalised unless ``normalize_y`` is off),  x_d = y_d x z_d,
    e_R = vee(R_d^T R - R^T R_d) / 2,  e_omega = omega,
    M = -K_R e_R - K_omega e_omega + omega x I omega.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from lpjax.dynamics.geometry import safe_norm, vee
from lpjax.dynamics.plant import QuadState


class TrackingGains(NamedTuple):
    """Dynamic attitude gains: attitude K_R [N m / rad], rate K_omega [N m s / rad] (scalars)."""

    attitude: Array
    rate: Array


def make_tracking_gains(attitude: float = 0.08, rate: float = 0.02, dtype=jnp.float32) -> TrackingGains:
    return TrackingGains(jnp.asarray(attitude, dtype), jnp.asarray(rate, dtype))


def desired_rotation(force: Array, rotation: Array, normalize_y: bool = True) -> Array:
    """Desired attitude (3, 3) with body z along ``force`` (3,) and the heading of ``rotation``.

    A zero force keeps the body z axis of ``rotation``. ``normalize_y`` (static) normalises
    the y axis; the released code leaves it unnormalised (its length is sin of the angle
    between z_d and b1d, close to 1 in near-level flight).
    """
    force_norm = safe_norm(force)
    z_desired = jnp.where(force_norm > 0, force / jnp.where(force_norm > 0, force_norm, 1.0), rotation[:, 2])
    heading = rotation[:, 0]
    y_desired = jnp.cross(z_desired, heading)
    if normalize_y:
        y_norm = safe_norm(y_desired)
        y_desired = jnp.where(y_norm > 0, y_desired / jnp.where(y_norm > 0, y_norm, 1.0), rotation[:, 1])
    x_desired = jnp.cross(y_desired, z_desired)
    return jnp.stack([x_desired, y_desired, z_desired], axis=1)


def force_tracking(
    state: QuadState,
    force: Array,
    gains: TrackingGains,
    inertia: Array,
    normalize_y: bool = True,
) -> tuple[Array, Array]:
    """Thrust f [N] (scalar, >= 0) and body moment M [N m] (3,) that track ``force`` (3,) [N]."""
    rotation = state.rotation
    thrust = jnp.maximum(force @ rotation[:, 2], 0.0)
    rotation_desired = desired_rotation(force, rotation, normalize_y)
    attitude_error = 0.5 * vee(rotation_desired.T @ rotation - rotation.T @ rotation_desired)
    omega = state.angular_velocity
    moment = -gains.attitude * attitude_error - gains.rate * omega + jnp.cross(omega, inertia @ omega)
    return thrust, moment
