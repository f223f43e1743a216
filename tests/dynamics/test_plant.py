"""Plant: equilibrium, analytic free fall, RK4 order, SO(3) drift."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lpjax.dynamics.geometry import orthonormality_error
from lpjax.dynamics.plant import QuadState, advance, make_plant_params, rest_state, rk4_step


def test_hover_is_an_equilibrium():
    params = make_plant_params(dtype=jnp.float64)
    state = rest_state(jnp.array([0.3, -0.2, 1.0]))
    final = advance(state, params.mass * params.gravity, jnp.zeros(3), params, substeps=20 * 400)
    for leaf, initial in zip(final, state):
        np.testing.assert_allclose(leaf, initial, atol=1e-12)


def test_free_fall_matches_analytic_solution():
    params = make_plant_params(dtype=jnp.float64)
    p0, v0 = jnp.array([0.0, 1.0, 5.0]), jnp.array([0.5, -0.3, 2.0])
    state = QuadState(p0, v0, jnp.eye(3), jnp.zeros(3))
    steps = 20 * 50
    final = advance(state, jnp.asarray(0.0), jnp.zeros(3), params, substeps=steps)
    t = steps * float(params.substep_dt)
    expected_p = p0 + v0 * t - 0.5 * 9.81 * t**2 * jnp.array([0.0, 0.0, 1.0])
    expected_v = v0 - 9.81 * t * jnp.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(final.position, expected_p, atol=1e-10)
    np.testing.assert_allclose(final.velocity, expected_v, atol=1e-10)


def tumbling_state():
    angle = 0.4
    rotation = jnp.array([[1.0, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    return QuadState(jnp.zeros(3), jnp.array([0.2, 0.0, 0.1]), rotation, jnp.array([1.5, -2.0, 0.7]))


def integrate(state, dt, duration, params, thrust, moment):
    steps = int(round(duration / dt))

    def body(s, _):
        return rk4_step(s, thrust, moment, params, jnp.asarray(dt)), None

    return jax.lax.scan(body, state, None, length=steps)[0]


def test_rk4_error_falls_with_fourth_power_of_step():
    params = make_plant_params(inertia=np.diag([0.0023, 0.003, 0.004]), dtype=jnp.float64)
    thrust, moment = jnp.asarray(12.0), jnp.array([0.002, -0.001, 0.0005])
    duration = 0.4
    reference = integrate(tumbling_state(), 1e-4, duration, params, thrust, moment)
    errors = []
    for dt in (0.04, 0.02, 0.01):
        final = integrate(tumbling_state(), dt, duration, params, thrust, moment)
        errors.append(max(float(jnp.max(jnp.abs(a - b))) for a, b in zip(final, reference)))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    for ratio in ratios:  # 2^4 = 16 for a fourth-order method
        assert 12.0 < ratio < 20.0, (errors, ratios)


@pytest.mark.parametrize("dtype,tolerance", [(jnp.float64, 1e-9), (jnp.float32, 2e-5)])
def test_rotation_stays_orthonormal_over_400_control_steps(dtype, tolerance):
    """No re-orthonormalisation: RK4 drift of R^T R from I stays below ``tolerance`` while tumbling."""
    params = make_plant_params(dtype=dtype)
    state = jax.tree.map(lambda x: jnp.asarray(x, dtype), tumbling_state())
    thrust, moment = jnp.asarray(9.0, dtype), jnp.array([1e-4, -2e-4, 5e-5], dtype)

    def control_step(s, _):
        s = advance(s, thrust, moment, params, substeps=20)
        return s, orthonormality_error(s.rotation)

    _, errors = jax.lax.scan(control_step, state, None, length=400)
    assert float(jnp.max(errors)) < tolerance


def test_planar_clamp_resets_height_only():
    params = make_plant_params(dtype=jnp.float64)
    state = rest_state(jnp.zeros(3))
    final = advance(state, jnp.asarray(0.0), jnp.zeros(3), params, substeps=20, planar=True)
    assert float(final.position[2]) == 0.0
    assert float(final.velocity[2]) < 0.0  # falling, z velocity kept as in the released code
