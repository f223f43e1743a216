"""Nominal LQR force and geometric force tracking."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lpjax.dynamics.geometry import orthonormality_error
from lpjax.dynamics.nominal import (
    cosine_reference, goal_velocity_reference, lqr_gains, nominal_force, make_nominal_gains,
)
from lpjax.dynamics.plant import QuadState, advance, make_plant_params, rest_state
from lpjax.dynamics.tracking import desired_rotation, force_tracking, make_tracking_gains


@pytest.mark.parametrize("mass", [0.92, 0.5, 2.0])
def test_lqr_gains_match_the_per_axis_riccati_solution(mass):
    # per axis, A = [[0, 1], [0, 0]], B = [0, 1/m], Q = I2, R = 1: solving the 2x2 CARE by hand
    # gives P = [[m sqrt(1+2m), m], [m, m^2 sqrt(1+2m)]] and K = [1, sqrt(1 + 2m)]
    kp, kd = lqr_gains(mass)
    np.testing.assert_allclose(kp, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(kd, np.sqrt(1 + 2 * mass) * np.eye(3), atol=1e-9)


def test_lqr_gains_scale_with_weights():
    kp, kd = lqr_gains(1.0, state_weight=4.0, input_weight=1.0)
    # q = 4: b = m sqrt(q) -> Kp = sqrt(q) = 2; c^2 = m^2 (2 sqrt(q) m + q) -> Kd = sqrt(2*2 + 4)
    np.testing.assert_allclose(kp, 2 * np.eye(3), atol=1e-9)
    np.testing.assert_allclose(kd, np.sqrt(8.0) * np.eye(3), atol=1e-9)


def test_cosine_reference_is_consistent_and_hits_the_endpoints():
    start, goal, horizon = jnp.array([0.25, 0.0, 0.0]), jnp.array([0.5, 3.0, 0.0]), 5.0
    x0, v0, _ = cosine_reference(0.0, start, goal, horizon)
    np.testing.assert_allclose(x0, start, atol=1e-12)
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)
    xT, vT, aT = cosine_reference(horizon + 0.1, start, goal, horizon)
    np.testing.assert_allclose(xT, goal)
    np.testing.assert_allclose(vT, 0.0)
    for t in (0.7, 2.5, 4.1):
        position = lambda s: cosine_reference(s, start, goal, horizon)[0]
        velocity = lambda s: cosine_reference(s, start, goal, horizon)[1]
        _, dx = jax.jvp(position, (jnp.asarray(t),), (jnp.asarray(1.0),))
        _, dv = jax.jvp(velocity, (jnp.asarray(t),), (jnp.asarray(1.0),))
        np.testing.assert_allclose(dx, cosine_reference(t, start, goal, horizon)[1], atol=1e-12)
        np.testing.assert_allclose(dv, cosine_reference(t, start, goal, horizon)[2], atol=1e-12)


def test_goal_velocity_reference_speed_and_taper():
    goal = jnp.array([0.0, 3.0, 0.0])
    far = goal_velocity_reference(jnp.zeros(3), goal, 1.2, 0.5)
    np.testing.assert_allclose(far, [0.0, 1.2, 0.0], atol=1e-12)
    near = goal_velocity_reference(jnp.array([0.0, 2.75, 0.0]), goal, 1.2, 0.5)
    np.testing.assert_allclose(near, [0.0, 0.6, 0.0], atol=1e-12)
    at = goal_velocity_reference(goal, goal, 1.2, 0.5)
    np.testing.assert_allclose(at, 0.0)
    assert np.all(np.isfinite(jax.grad(lambda p: goal_velocity_reference(p, goal, 1.0, 0.5)[1])(goal)))


def test_nominal_force_at_reference_is_gravity_compensation():
    gains = make_nominal_gains(0.92, dtype=jnp.float64)
    p, v = jnp.array([1.0, 2.0, 0.0]), jnp.array([0.3, 0.0, 0.0])
    force = nominal_force(p, v, p, v, jnp.zeros(3), gains, 0.92, 9.81)
    np.testing.assert_allclose(force, [0.0, 0.0, 0.92 * 9.81], atol=1e-12)


def test_desired_rotation_is_a_rotation_with_z_along_force():
    rng = np.random.default_rng(0)
    for _ in range(20):
        force = jnp.asarray(rng.normal(size=3) + np.array([0, 0, 5.0]))
        rd = desired_rotation(force, jnp.eye(3))
        np.testing.assert_allclose(rd[:, 2], force / jnp.linalg.norm(force), atol=1e-12)
        assert float(orthonormality_error(rd)) < 1e-12
        assert float(jnp.linalg.det(rd)) == pytest.approx(1.0)


def test_tracking_is_quiet_when_aligned_and_levels_a_tilted_quadrotor():
    params = make_plant_params(dtype=jnp.float64)
    gains = make_tracking_gains(dtype=jnp.float64)
    hover = params.mass * params.gravity * jnp.array([0.0, 0.0, 1.0])
    thrust, moment = force_tracking(rest_state(jnp.zeros(3)), hover, gains, params.inertia)
    np.testing.assert_allclose(thrust, params.mass * params.gravity)
    np.testing.assert_allclose(moment, 0.0, atol=1e-15)
    angle = 0.3
    tilted = QuadState(
        jnp.zeros(3), jnp.zeros(3),
        jnp.array([[1.0, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]]),
        jnp.zeros(3),
    )

    def step(state, _):
        thrust, moment = force_tracking(state, hover, gains, params.inertia)
        return advance(state, thrust, moment, params, substeps=20), None

    final, _ = jax.lax.scan(step, tilted, None, length=200)  # 4 s
    assert float(jnp.abs(final.rotation[2, 2] - 1.0)) < 1e-4
    assert float(jnp.linalg.norm(final.angular_velocity)) < 1e-2
