"""Point clouds, nearest points, barrier derivatives and the CBF constraints."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from lpjax.barriers.point_cloud import (
    barrier_analytic, barrier_quadratic_fit, barrier_value, fit_offsets, force_cbf_constraint, nearest_point, quadratic_derivatives, quadratic_fit_operator, velocity_cbf_constraint,
)
from lpjax.sensing.cloud import PointCloud, sphere_grid_size, sphere_surface_cloud


def test_released_code_sphere_sampling_sizes():
    # doorway: 6 static spheres + the other robot -> 10000 // 7 = 1428 -> G = 37
    assert sphere_grid_size(7) == 37
    assert sphere_grid_size(13) == 27  # intersection
    cloud = sphere_surface_cloud(jnp.array([[0.1, 2.0, 0.0]] * 7), jnp.full(7, 0.25), 37)
    assert cloud.points.shape == (7 * 37 * 37, 3)  # 9583 points, "about 9,500"
    np.testing.assert_allclose(np.linalg.norm(cloud.points - np.array([0.1, 2.0, 0.0]), axis=1), 0.25, atol=1e-12)


def random_cloud(rng, n=500, masked=100):
    points = rng.normal(size=(n, 3))
    mask = np.ones(n, bool)
    mask[rng.choice(n, masked, replace=False)] = False
    return PointCloud(jnp.asarray(points), jnp.asarray(mask))


def test_nearest_point_and_value_match_brute_force():
    rng = np.random.default_rng(0)
    cloud = random_cloud(rng)
    valid = np.asarray(cloud.points)[np.asarray(cloud.mask)]
    for _ in range(50):
        q = rng.normal(size=3)
        d2 = np.sum((valid - q) ** 2, axis=1)
        point, dist2 = nearest_point(jnp.asarray(q), cloud)
        np.testing.assert_allclose(point, valid[np.argmin(d2)])
        np.testing.assert_allclose(dist2, d2.min())
        np.testing.assert_allclose(barrier_value(jnp.asarray(q), cloud, 0.1), d2.min() - 0.01)


def test_empty_cloud_is_harmless():
    cloud = PointCloud(jnp.zeros((4, 3)), jnp.zeros(4, bool))
    info = barrier_analytic(jnp.array([1.0, 2.0, 0.0]), cloud, 0.1)
    assert float(info.value) > 1e10
    np.testing.assert_allclose(info.gradient, 0.0)


@pytest.mark.parametrize("hessian", ["point", "plane"])
def test_analytic_gradient_matches_finite_differences(hessian):
    rng = np.random.default_rng(1)
    cloud = random_cloud(rng, masked=0)
    for _ in range(30):
        q = jnp.asarray(rng.normal(size=3))
        info = barrier_analytic(q, cloud, 0.1, hessian)
        eps = 1e-7
        fd = [(barrier_value(q + eps * e, cloud, 0.1) - barrier_value(q - eps * e, cloud, 0.1)) / (2 * eps)
              for e in jnp.eye(3)]
        np.testing.assert_allclose(info.gradient, fd, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(info.gradient, jax.grad(barrier_value)(q, cloud, 0.1), atol=1e-12)


def test_plane_hessian_is_exact_for_a_wall():
    # a dense planar patch at y = 0: h = y^2 - delta^2 near its middle, Hessian 2 e_y e_y^T
    xs, zs = np.meshgrid(np.linspace(-1, 1, 201), np.linspace(-1, 1, 201))
    wall = np.stack([xs.ravel(), np.zeros(xs.size), zs.ravel()], axis=1)
    cloud = PointCloud(jnp.asarray(wall), jnp.ones(len(wall), bool))
    info = barrier_analytic(jnp.array([0.0, 0.3, 0.0]), cloud, 0.1, "plane")
    np.testing.assert_allclose(info.hessian, np.diag([0.0, 2.0, 0.0]), atol=1e-12)
    fitted = barrier_quadratic_fit(jnp.array([0.0, 0.3, 0.0]), cloud, 0.1)
    np.testing.assert_allclose(fitted.gradient, [0.0, 0.6, 0.0], atol=2e-3)
    np.testing.assert_allclose(fitted.hessian[1, 1], 2.0, atol=2e-2)


def test_quadratic_fit_recovers_a_known_quadratic_exactly():
    rng = np.random.default_rng(2)
    offsets = fit_offsets()
    assert offsets.shape == (216, 3)
    operator = quadratic_fit_operator()
    for _ in range(10):
        a = rng.normal(size=(3, 3))
        s = a + a.T
        b, c = rng.normal(size=3), rng.normal()
        values = 0.5 * np.einsum("ni,ij,nj->n", offsets, s, offsets) + offsets @ b + c
        gradient, hessian = quadratic_derivatives(jnp.asarray(operator @ values))
        np.testing.assert_allclose(gradient, b, atol=1e-9)
        np.testing.assert_allclose(hessian, s, atol=1e-8)


def test_quadratic_fit_of_a_single_point_cloud_is_exact():
    cloud = PointCloud(jnp.array([[0.3, -0.2, 0.1]]), jnp.ones(1, bool))
    q = jnp.array([1.0, 0.5, -0.4])
    info = barrier_quadratic_fit(q, cloud, 0.1)
    np.testing.assert_allclose(info.gradient, 2 * (q - cloud.points[0]), atol=1e-9)
    np.testing.assert_allclose(info.hessian, 2 * np.eye(3), atol=1e-8)
    np.testing.assert_allclose(info.value, jnp.sum((q - cloud.points[0]) ** 2) - 0.01)


def test_force_constraint_is_the_second_order_condition_along_the_dynamics():
    """a . F + b == h'' + alpha1 h' + alpha0 h, derivatives taken by autodiff along v' = F/m - g e3."""
    rng = np.random.default_rng(3)
    p_obs = jnp.array([0.5, 1.0, 0.0])
    cloud = PointCloud(p_obs[None], jnp.ones(1, bool))
    m, g, a0, a1 = 0.92, 9.81, 4.0, 3.0
    for _ in range(10):
        q, v, force = (jnp.asarray(rng.normal(size=3)) for _ in range(3))
        accel = force / m - g * jnp.array([0.0, 0.0, 1.0])
        path = lambda t: q + v * t + 0.5 * accel * t**2
        h = lambda t: jnp.sum((path(t) - p_obs) ** 2) - 0.01
        h_dot = jax.grad(h)(0.0)
        h_ddot = jax.grad(jax.grad(h))(0.0)
        normal, offset = force_cbf_constraint(barrier_analytic(q, cloud, 0.1, "point"), v, m, g, a0, a1)
        np.testing.assert_allclose(normal @ force + offset, h_ddot + a1 * h_dot + a0 * h(0.0), rtol=1e-10)
        vel_normal, vel_offset = velocity_cbf_constraint(barrier_analytic(q, cloud, 0.1), 2.0)
        np.testing.assert_allclose(vel_normal @ v + vel_offset, jax.grad(lambda t: jnp.sum((q + v * t - p_obs) ** 2))(0.0) + 2.0 * h(0.0), rtol=1e-10)
