"""The point-mass plant (plant.model=point_mass): its closed form, and the stages that feed it the force."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import simulation_inputs
from lpjax.dynamics.plant import QuadState, make_plant_params, point_mass_advance, rest_state
from lpjax.sim import stages

E3 = np.array([0.0, 0.0, 1.0])
finite = st.floats(-3.0, 3.0, allow_nan=False, width=64)
vectors = st.tuples(finite, finite, finite)


@settings(max_examples=25, deadline=None)
@given(p0=vectors, v0=vectors, force=vectors, substeps=st.integers(1, 40), divide=st.booleans())
def test_point_mass_matches_its_closed_form(p0, v0, force, substeps, divide):
    """Under a held force F the state is p0 + v0 t + a t^2 / 2, v0 + a t with a = (F - m g e3) / divisor:
    RK4 integrates a quadratic in time exactly, so only rounding separates the two."""
    params = make_plant_params(dtype=jnp.float64, divide_by_mass=divide)
    p0, v0, force = (jnp.asarray(x, jnp.float64) for x in (p0, v0, force))
    state = QuadState(p0, v0, jnp.eye(3, dtype=jnp.float64), jnp.zeros(3, jnp.float64))
    final = point_mass_advance(state, force, params, substeps)
    t = substeps * float(params.substep_dt)
    divisor = float(params.mass) if divide else 1.0
    a = (np.asarray(force) - float(params.mass) * float(params.gravity) * E3) / divisor
    np.testing.assert_allclose(final.position, np.asarray(p0) + np.asarray(v0) * t + 0.5 * a * t * t, atol=1e-12)
    np.testing.assert_allclose(final.velocity, np.asarray(v0) + a * t, atol=1e-12)
    np.testing.assert_array_equal(final.rotation, np.eye(3))
    np.testing.assert_array_equal(final.angular_velocity, np.zeros(3))


def test_point_mass_planar_clamp_resets_z_only():
    params = make_plant_params(dtype=jnp.float64)
    state = rest_state(jnp.zeros(3, jnp.float64))
    force = jnp.array([0.5, -0.2, 3.0], jnp.float64)  # below hover: it would fall without the clamp
    final = point_mass_advance(state, force, params, 20, planar=True)
    assert float(final.position[2]) == 0.0
    assert float(final.velocity[2]) < 0.0  # the clamp keeps v_z, as the quadrotor's does
    t = 20 * float(params.substep_dt)
    np.testing.assert_allclose(final.position[:2], 0.5 * np.array([0.5, -0.2]) / float(params.mass) * t * t,
                               atol=1e-12)


@pytest.mark.parametrize("model", ["quadrotor", "point_mass"])
def test_track_stage_hands_the_plant_what_it_takes(model):
    """track: the quadrotor gets the force tracking's thrust and moment, the point mass the force itself,
    and one control step of the point mass moves the robot as the force says."""
    cfg, scenario, config, params = simulation_inputs("scenario=intersection", f"plant.model={model}",
                                                      "sim.dtype=float64")
    assert config.plant.model == model
    state = rest_state(jnp.asarray(scenario.starts[0]))
    force = jnp.array([0.3, -0.1, float(params.plant.mass * params.plant.gravity)], jnp.float64)
    plant_input = stages.track(state, force, params, config)
    np.testing.assert_array_equal(plant_input.force, force)
    if model == "quadrotor":
        assert plant_input.thrust is not None and plant_input.moment is not None
    else:
        assert plant_input.thrust is None and plant_input.moment is None
        final = jax.jit(lambda s, f: point_mass_advance(s, f, params.plant, config.sim.substeps, True))(state, force)
        dt = float(params.sim.control_dt)
        expected = np.asarray(state.position) + 0.5 * np.array([0.3, -0.1, 0.0]) / float(params.plant.mass) * dt * dt
        np.testing.assert_allclose(final.position, expected, atol=1e-12)
