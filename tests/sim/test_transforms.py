"""Every public function: the same result jitted and not, unbatched and with batch dims (2, 1)."""

import functools
import zlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lpjax.barriers import point_cloud as barrier
from lpjax.sensing import cloud
from lpjax.dynamics import geometry
from lpjax.liveness import pairwise as liveness
from lpjax.dynamics import nominal
from lpjax.dynamics import plant
from lpjax.solvers import closed_form as qp
from lpjax.dynamics import tracking


def quad_state(rng):
    angle = rng.uniform(-0.3, 0.3)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1.0]])
    return plant.QuadState(
        jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3)), jnp.asarray(rotation),
        jnp.asarray(rng.normal(size=3) * 0.1)
    )


def point_cloud(rng):
    return cloud.PointCloud(jnp.asarray(rng.normal(size=(64, 3))), jnp.asarray(rng.uniform(size=64) > 0.2))


PARAMS = plant.make_plant_params(dtype=jnp.float64)
GAINS = nominal.make_nominal_gains(0.92, dtype=jnp.float64)
TRACKING = tracking.make_tracking_gains(dtype=jnp.float64)

vec = lambda rng: jnp.asarray(rng.normal(size=3))
scalar = lambda rng: jnp.asarray(rng.uniform(0.1, 1.0))

CASES = {
    "geometry.hat": (geometry.hat, [vec]),
    "geometry.vee": (geometry.vee, [lambda r: jnp.asarray(r.normal(size=(3, 3)))]),
    "geometry.safe_norm": (geometry.safe_norm, [vec]),
    "plant.state_derivative": (functools.partial(plant.state_derivative, params=PARAMS), [quad_state, scalar, vec]),
    "plant.rk4_step": (lambda s, f, m: plant.rk4_step(s, f, m, PARAMS, 1e-3), [quad_state, scalar, vec]),
    "plant.advance": (lambda s, f, m: plant.advance(s, f, m, PARAMS, substeps=5, planar=True), [quad_state, scalar, vec]),
    "plant.rest_state": (plant.rest_state, [vec]),
    "nominal.cosine_reference": (lambda t, a, b: nominal.cosine_reference(t, a, b, 2.0), [scalar, vec, vec]),
    "nominal.goal_velocity_reference": (lambda p, g, s: nominal.goal_velocity_reference(p, g, s, 0.5), [vec, vec, scalar]),
    "nominal.nominal_force": (
        lambda p, v, xd, vd, ad: nominal.nominal_force(p, v, xd, vd, ad, GAINS, 0.92, 9.81), [vec] * 5
    ),
    "tracking.desired_rotation": (lambda f, s: tracking.desired_rotation(f, s.rotation), [vec, quad_state]),
    "tracking.force_tracking": (lambda s, f: tracking.force_tracking(s, f, TRACKING, PARAMS.inertia), [quad_state, vec]),
    "cloud.sphere_surface_cloud": (
        lambda c, r: cloud.sphere_surface_cloud(c, r, 5), [lambda g: jnp.asarray(g.normal(size=(3, 3))),
                                                            lambda g: jnp.asarray(g.uniform(0.1, 0.3, size=3))]
    ),
    "barrier.nearest_point": (barrier.nearest_point, [vec, point_cloud]),
    "barrier.barrier_value": (lambda q, c: barrier.barrier_value(q, c, 0.1), [vec, point_cloud]),
    "barrier.barrier_analytic": (lambda q, c: barrier.barrier_analytic(q, c, 0.1, "plane"), [vec, point_cloud]),
    "barrier.barrier_quadratic_fit": (lambda q, c: barrier.barrier_quadratic_fit(q, c, 0.1), [vec, point_cloud]),
    "barrier.force_cbf_constraint": (
        lambda q, c, v: barrier.force_cbf_constraint(barrier.barrier_analytic(q, c, 0.1), v, 0.92, 9.81, 4.0, 4.0),
        [vec, point_cloud, vec],
    ),
    "barrier.velocity_cbf_constraint": (
        lambda q, c: barrier.velocity_cbf_constraint(barrier.barrier_analytic(q, c, 0.1), 1.0), [vec, point_cloud]
    ),
    "qp.solve_halfspace_qp": (qp.solve_halfspace_qp, [vec, vec, lambda r: jnp.asarray(r.normal())]),
    "liveness.liveness_angle": (lambda p, v: liveness.liveness_angle(p, v, 1e-8), [vec, vec]),
    "liveness.deadlock_flag": (lambda p, v: liveness.deadlock_flag(p, v, 0.3, 1e-8, True, True), [vec, vec]),
    "liveness.project_to_liveness_set": (
        lambda a, b: liveness.project_to_liveness_set(a, b, 2.0), [scalar, scalar]
    ),
}


def rounding_tolerance(name, args):
    """Absolute tolerance for batched vs unbatched (XLA may sum in another order).

    1e-12 for everything but the quadratic fit, whose coefficients are a 216-term dot product
    with weights up to |op|_inf ~ 1e4 (1 / offset^2): a reordering can move them by up to
    216 * eps * |op|_inf * max|h| (the worst-case floating-point summation bound).
    """
    if name != "barrier.barrier_quadratic_fit":
        return 1e-12
    query, point_cloud_ = args
    h_max = float(np.max(np.sum((np.asarray(point_cloud_.points) - np.asarray(query)) ** 2, axis=1))) + 0.1
    operator_norm = np.abs(barrier.quadratic_fit_operator()).sum(axis=1).max()
    return max(1e-12, 216 * np.finfo(np.float64).eps * operator_norm * h_max)


def assert_trees_close(a, b, atol=1e-12):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-12, atol=atol)


@pytest.mark.parametrize("name", sorted(CASES))
def test_jit_and_batch_consistency(name):
    fn, makers = CASES[name]
    rng = np.random.default_rng(zlib.crc32(name.encode()))  # str hash() varies between processes
    samples = [[make(rng) for make in makers] for _ in range(2)]
    expected = [fn(*args) for args in samples]
    assert_trees_close(jax.jit(fn)(*samples[0]), expected[0])
    # batch dims (2, 1): stack the two samples, add a unit axis, vmap twice
    stacked = [jax.tree.map(lambda a, b: jnp.stack([a, b])[:, None], x, y) for x, y in zip(*samples)]
    batched = jax.jit(jax.vmap(jax.vmap(fn)))(*stacked)
    for i in range(2):
        atol = rounding_tolerance(name, samples[i])
        assert_trees_close(jax.tree.map(lambda x: x[i, 0], batched), expected[i], atol)
