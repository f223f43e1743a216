"""The composite barriers (cbf.barrier = softmin | multi), the neighbours' motion in the constraint
(cbf.neighbor_motion = velocity) and the exact active-set QP, against independent references:
numpy/scipy log-sum-exp and brute-force minima over the built cloud, finite differences (float64),
scipy's LP for feasibility and proxsuite for the QP solutions; then the safety properties of
tests/test_safety_properties.py for each barrier.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import proxsuite
import pytest
import scipy.optimize
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

from helpers import compose_config, robot_command, simulation_inputs
from lpjax.barriers import point_cloud as barrier_lib
from lpjax.barriers import composite as cb
from lpjax.sim import from_config as config_lib
from lpjax.sensing import perception
from lpjax.config import schema
from lpjax.solvers.active_set import solve_active_set_qp, subsets
from lpjax.barriers.point_cloud import barrier_value
from lpjax.sensing.cloud import PointCloud
from lpjax.dynamics.plant import advance, rest_state
from lpjax.solvers.closed_form import solve_halfspace_qp
from lpjax.scenarios.scene import make_scenario
from lpjax.sim.types import replaced

# ----- the soft-min barrier itself -----


def random_cloud(rng, n=400, masked=50, scale=1.0):
    points = rng.normal(size=(n, 3)) * scale
    mask = np.ones(n, bool)
    mask[rng.choice(n, masked, replace=False)] = False
    return points, mask


def reference_softmin(q, points, delta, kappa):
    """h = -(1/kappa) logsumexp(-kappa h_j) over the given points (numpy, float64)."""
    h = np.sum((points - q) ** 2, axis=1) - delta**2
    return -logsumexp(-kappa * h) / kappa


def test_softmin_tends_to_nearest_within_log_n_over_kappa():
    rng = np.random.default_rng(0)
    points, mask = random_cloud(rng)
    cloud = PointCloud(jnp.asarray(points), jnp.asarray(mask))
    valid = points[mask]
    n = len(valid)
    f = jax.jit(lambda q, kappa: cb.softmin_barrier(q, cloud, 0.1, kappa).value)
    for _ in range(20):
        q = rng.normal(size=3)
        nearest = np.min(np.sum((valid - q) ** 2, axis=1)) - 0.01
        gaps = []
        for kappa in (1.0, 10.0, 1e2, 1e3, 1e4, 1e5, 1e6):
            soft = float(f(jnp.asarray(q), kappa))
            # min - log(N)/kappa <= softmin <= min: a lower bound of the nearest-point barrier
            assert nearest - math.log(n) / kappa - 1e-12 <= soft <= nearest + 1e-12, (kappa, soft, nearest)
            np.testing.assert_allclose(soft, reference_softmin(q, valid, 0.1, kappa), rtol=1e-12, atol=1e-12)
            gaps.append(nearest - soft)
        assert gaps[-1] <= math.log(n) / 1e6 and all(a >= b for a, b in zip(gaps, gaps[1:]))


@pytest.mark.parametrize("kappa", [3.0, 30.0, 300.0])
def test_softmin_gradient_and_hessian_match_finite_differences(kappa):
    rng = np.random.default_rng(int(kappa))
    points, mask = random_cloud(rng, n=60, masked=10, scale=0.5)
    valid = points[mask]
    cloud = PointCloud(jnp.asarray(points), jnp.asarray(mask))
    exact = jax.jit(lambda q: cb.softmin_barrier(q, cloud, 0.1, kappa, "point"))
    plane = jax.jit(lambda q: cb.softmin_barrier(q, cloud, 0.1, kappa, "plane"))
    eye = np.eye(3)
    for _ in range(10):
        q = rng.normal(size=3) * 0.5
        info = exact(jnp.asarray(q))
        value = lambda x: reference_softmin(x, valid, 0.1, kappa)  # noqa: E731 (scipy, independent of lpjax)
        step = 1e-5
        grad = np.array([(value(q + step * e) - value(q - step * e)) / (2 * step) for e in eye])
        np.testing.assert_allclose(info.gradient, grad, rtol=1e-6, atol=1e-8)
        step = 2e-5  # truncation ~ step^2 kappa^2, rounding ~ eps / step^2
        hess = np.array([[(value(q + step * (a + b)) - value(q + step * (a - b)) - value(q - step * (a - b))
                           + value(q - step * (a + b))) / (4 * step**2) for b in eye] for a in eye])
        np.testing.assert_allclose(info.hessian, hess, rtol=1e-4, atol=1e-4 * max(1.0, np.abs(hess).max()))
        # the tangent-plane variant lies below the exact Hessian (conservative): exact - plane is PSD
        assert np.linalg.eigvalsh(np.asarray(info.hessian - plane(jnp.asarray(q)).hessian)).min() >= -1e-9


def test_softmin_of_an_empty_cloud_is_harmless():
    cloud = PointCloud(jnp.zeros((4, 3)), jnp.zeros(4, bool))
    info = cb.softmin_barrier(jnp.array([1.0, 2.0, 0.0]), cloud, 0.1, 500.0)
    assert float(info.value) > 1e10 and np.all(np.isfinite(info.hessian))
    np.testing.assert_allclose(info.gradient, 0.0)


# ----- scenes: sampled static spheres and robots, as perception sees them -----


def random_scene(rng, spheres=6, robots=3, budget=1500, dtype=jnp.float64):
    centers = rng.uniform(-1.5, 1.5, size=(spheres, 2))
    starts = rng.uniform(-1.5, 1.5, size=(robots, 2))
    scenario = make_scenario(starts.tolist(), starts.tolist(), centers.tolist(), 0.25, point_budget=budget,
                             dtype=dtype)
    positions = jnp.asarray(np.concatenate([starts, np.zeros((robots, 1))], axis=1), dtype)
    return scenario, positions


def moving_robot_zero(rng, positions):
    """Robot 0 put at a random planar query point q with a random planar velocity v, every other robot
    given a random planar velocity: (q (3,), positions (k, 3), v (3,), velocities (k, 3)), numpy."""
    q = rng.uniform(-1.5, 1.5, size=3) * np.array([1, 1, 0])
    pos = np.asarray(positions).copy()
    pos[0] = q
    v = rng.normal(size=3) * np.array([1, 1, 0])
    vel = rng.normal(size=(positions.shape[0], 3)) * np.array([1, 1, 0])
    vel[0] = v
    return q, pos, v, vel


def cloud_by_owner(robot, positions, present, scenario, radius):
    """The built cloud's valid points, each one's owner (robot index, k for static) and obstacle id."""
    cloud = perception.perceived_cloud(robot, positions, present, scenario, radius)
    points, mask = np.asarray(cloud.points), np.asarray(cloud.mask)
    per = scenario.robot_sphere_unit.shape[0]
    static = scenario.static_cloud.points.shape[0]
    k = positions.shape[0]
    slot = np.arange(len(points))
    owner = np.where(slot < static, k, (slot - static) // per)
    obstacle = slot // per  # static spheres first, then the robots' spheres (one block of M each)
    return points[mask], owner[mask], obstacle[mask]


def reference_softmin_parts(q, points, owner, delta, kappa, owners):
    """Value, gradient and each owner's share of the gradient of the unpruned soft-min (numpy)."""
    h = np.sum((points - q) ** 2, axis=1) - delta**2
    w = np.exp(-kappa * (h - h.min()))
    w /= w.sum()
    g = 2 * (q - points)
    share = np.stack([(w[owner == o, None] * g[owner == o]).sum(axis=0) for o in range(owners)])
    return -logsumexp(-kappa * h) / kappa, (w[:, None] * g).sum(axis=0), share


def test_pruned_softmin_is_within_its_bound_of_the_unpruned_sum():
    """On random scenes, for few and for the default number of candidate spheres: the kept points'
    soft-min h_K and gradient are within the stated bound of the whole cloud's, and h_K >= h."""
    rng = np.random.default_rng(3)
    biting = 0
    radius = jnp.asarray(0.1)
    programs = {count: jax.jit(lambda q, positions, present, scenario, kappa, c=count: cb.softmin_rows(
        0, q, positions, present, scenario, 0.1, radius, kappa, "point", count=c)) for count in (1, 2, cb.SOFTMIN_SPHERES)}
    for trial in range(8):
        scenario, positions = random_scene(rng)  # one shape for every trial: one compile per count
        k = positions.shape[0]
        present = jnp.asarray(rng.random(k) < 0.8).at[0].set(True)
        points, owner, _ = cloud_by_owner(0, positions, present, scenario, radius)
        for count, f in programs.items():
            for _ in range(4):
                q = rng.uniform(-1.5, 1.5, size=3) * np.array([1, 1, 0])
                kappa = float(10 ** rng.uniform(1.0, 3.0))
                rows, bound = f(jnp.asarray(q), positions, present, scenario, kappa)
                value, gradient, share = reference_softmin_parts(q, points, owner, 0.1, kappa, k + 1)
                kept = float(rows.value[0])
                assert -1e-11 <= kept - value <= float(bound.value) + 1e-11, (count, kept - value, bound)
                error = np.linalg.norm(np.asarray(rows.gradient[0]) - gradient)
                assert error <= float(bound.gradient) + 1e-9, (count, error, bound)
                np.testing.assert_allclose(np.asarray(rows.owner_gradient[0]).sum(axis=0), rows.gradient[0],
                                           atol=1e-12)
                if float(bound.weight) < 1e-12:  # nothing dropped that matters: the owners' shares are exact
                    np.testing.assert_allclose(np.asarray(rows.owner_gradient[0]), share, atol=1e-9)
                biting += kept - value > 1e-8
    assert biting >= 4  # the bound was tested where the dropped points do change h


@pytest.mark.parametrize("name", ["doorway", "intersection"])
def test_pruning_bound_is_negligible_where_the_constraint_acts(name):
    """In the paper's scenes with the default kappa and candidate count, the bound on what the dropped
    points change is below 1e-9 m^2 (value) wherever the kept soft-min h <= 0.05 m^2."""
    cfg = compose_config(f"scenario={name}", "sim.dtype=float64")
    scenario = config_lib.scenario_from_config(cfg)
    params = config_lib.sim_params_from_config(cfg)
    rng = np.random.default_rng(4)
    queries = rng.uniform([-1.2, -1.2, 0.0], [1.2, 3.0, 0.0], size=(400, 3))
    others = rng.uniform([-1.2, -1.2, 0.0], [1.2, 3.0, 0.0], size=(400, 3))
    f = jax.jit(jax.vmap(lambda q, o: cb.softmin_rows(0, q, jnp.stack([q, o]), jnp.ones(2, bool), scenario,
                                                      params.cbf.delta, params.sensor.robot_radius,
                                                      params.cbf.softmin_kappa)))
    rows, bound = f(jnp.asarray(queries), jnp.asarray(others))
    near = np.asarray(rows.value[:, 0]) <= 0.05
    assert near.sum() > 20
    assert np.asarray(bound.value)[near].max() <= 1e-9
    assert np.asarray(bound.gradient)[near].max() <= 1e-8


def test_softmin_row_hessians_exact_and_per_obstacle():
    """The unpruned row's exact Hessian is the reference soft-min's (itself checked against finite
    differences above); the per-obstacle one (the default) is the exact one plus the transfer term
    kappa sum_g W_g (gbar_g - grad h)(gbar_g - grad h)^T, computed here in numpy from the built cloud."""
    rng = np.random.default_rng(5)
    radius, delta = jnp.asarray(0.1), 0.1
    program = jax.jit(lambda q, positions, present, scenario, kappa, curvature: cb.softmin_rows(
        0, q, positions, present, scenario, delta, radius, kappa, "point", count=64, curvature=curvature)[0],
        static_argnums=5)
    for _ in range(4):
        scenario, positions = random_scene(rng, spheres=4, robots=3, budget=800)
        present = jnp.ones(3, bool)
        points, owner, obstacle = cloud_by_owner(0, positions, present, scenario, radius)
        cloud = PointCloud(jnp.asarray(points), jnp.ones(len(points), bool))
        for _ in range(5):
            q = rng.uniform(-1.5, 1.5, size=3) * np.array([1, 1, 0])
            kappa = float(10 ** rng.uniform(1.0, 2.7))
            exact = program(jnp.asarray(q), positions, present, scenario, kappa, "exact")
            reference = cb.softmin_barrier(jnp.asarray(q), cloud, delta, kappa, "point")
            np.testing.assert_allclose(exact.hessian[0], reference.hessian, rtol=1e-9, atol=1e-9 * kappa)
            np.testing.assert_allclose(exact.value[0], reference.value, rtol=1e-12, atol=1e-12)
            h = np.sum((points - q) ** 2, axis=1) - delta**2
            w = np.exp(-kappa * (h - h.min()))
            w /= w.sum()
            g = 2 * (q - points)
            grad = w @ g
            transfer = np.zeros((3, 3))
            for i in np.unique(obstacle):
                share = w[obstacle == i].sum()
                if share == 0.0:  # underflowed: no weight, no term
                    continue
                mean = (w[obstacle == i] @ g[obstacle == i]) / share
                transfer += kappa * share * np.outer(mean - grad, mean - grad)
            per_obstacle = program(jnp.asarray(q), positions, present, scenario, kappa, "obstacle")
            np.testing.assert_allclose(per_obstacle.hessian[0], np.asarray(exact.hessian[0]) + transfer,
                                       rtol=1e-8, atol=1e-8 * kappa)
            np.testing.assert_allclose(per_obstacle.gradient[0], exact.gradient[0], rtol=1e-12, atol=1e-12)


def test_static_spheres_of_several_radii_are_searched_as_one_cloud():
    """Without one static radius the scenario stores no sphere centres: the soft-min keeps all static
    points (exact against the reference) and multi counts the static cloud as one obstacle."""
    rng = np.random.default_rng(6)
    centers = rng.uniform(-1.5, 1.5, size=(4, 2))
    starts = rng.uniform(-1.5, 1.5, size=(3, 2))
    scenario = make_scenario(starts.tolist(), starts.tolist(), centers.tolist(), [0.2, 0.25, 0.3, 0.35],
                             point_budget=800, dtype=jnp.float64)
    assert scenario.static_sphere_centers is None
    positions = jnp.asarray(np.concatenate([starts, np.zeros((3, 1))], axis=1))
    present = jnp.ones(3, bool)
    points, owner, obstacle = cloud_by_owner(0, positions, present, scenario, 0.1)
    soft = jax.jit(lambda q: cb.softmin_rows(0, q, positions, present, scenario, 0.1, 0.1, 60.0, count=8)[0])
    multi = jax.jit(lambda q: cb.multi_rows(0, q, positions, present, scenario, 0.1, 0.1, 3))
    for _ in range(10):
        q = rng.uniform(-1.5, 1.5, size=3) * np.array([1, 1, 0])
        value, gradient, share = reference_softmin_parts(q, points, owner, 0.1, 60.0, 4)
        rows = soft(jnp.asarray(q))
        np.testing.assert_allclose(rows.value[0], value, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(rows.gradient[0], gradient, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(rows.owner_gradient[0], share, rtol=1e-9, atol=1e-10)
        d2 = np.sum((points - q) ** 2, axis=1)
        group = np.where(owner == 3, -1, obstacle)  # the static points: one obstacle
        per = sorted(d2[group == i].min() - 0.01 for i in np.unique(group))
        np.testing.assert_allclose(np.asarray(multi(jnp.asarray(q)).value), per[:3], rtol=1e-12, atol=1e-12)


# ----- one row per obstacle -----


@pytest.mark.parametrize("count", [2, 3, 4])
def test_multi_rows_are_the_nearest_distinct_obstacles(count):
    rng = np.random.default_rng(count)
    radius = jnp.asarray(0.1)
    program = jax.jit(lambda q, positions, present, scenario: cb.multi_rows(0, q, positions, present, scenario, 0.1,
                                                                         radius, count, "plane"))
    for _ in range(6):
        scenario, positions = random_scene(rng, spheres=5, robots=3)
        k = positions.shape[0]
        present = jnp.asarray(rng.random(k) < 0.7).at[0].set(True)
        points, owner, obstacle = cloud_by_owner(0, positions, present, scenario, radius)
        f = lambda q: program(q, positions, present, scenario)  # noqa: E731
        for _ in range(5):
            q = rng.uniform(-1.5, 1.5, size=3) * np.array([1, 1, 0])
            d2 = np.sum((points - q) ** 2, axis=1)
            ids = np.unique(obstacle)
            per_obstacle = np.array([d2[obstacle == i].min() for i in ids])
            order = np.argsort(per_obstacle)[:count]
            expected = per_obstacle[order] - 0.01
            expected_owner = np.array([owner[obstacle == ids[i]][0] for i in order])
            rows = f(jnp.asarray(q))
            valid = np.asarray(rows.valid)
            assert valid.sum() == min(count, len(ids))
            np.testing.assert_allclose(np.asarray(rows.value)[valid], expected, rtol=1e-12, atol=1e-12)
            assert np.array_equal(np.asarray(rows.owner_gradient).any(axis=2).argmax(axis=1)[valid], expected_owner)


def test_multi_rows_pad_when_there_are_fewer_obstacles():
    scenario = make_scenario([[0.0, 0.0]], [[1.0, 0.0]], [[0.0, 1.0]], 0.25, point_budget=500, dtype=jnp.float64)

    @jax.jit
    def rows_and_constraint(scenario):
        rows = cb.multi_rows(0, jnp.zeros(3), jnp.zeros((1, 3)), jnp.ones(1, bool), scenario, 0.1, 0.1, 3)
        return rows, barrier_lib.force_cbf_rows(rows, jnp.zeros(3), None, 1.0, 9.81, 4.0, 4.0)

    rows, (normals, offsets) = rows_and_constraint(scenario)
    assert np.asarray(rows.valid).tolist() == [True, False, False]
    np.testing.assert_allclose(normals[1:], 0.0)
    assert np.all(np.asarray(offsets[1:]) > 0)


@pytest.mark.parametrize("count", [2, 3])
def test_urgent_rows_are_the_obstacles_of_smallest_first_order_condition(count):
    """cbf.multi_order=urgency: of the count + MULTI_EXTRA_SPHERES nearest obstacles, the rows kept are
    the ``count`` of smallest psi = h' + (alpha1 / 2) h, with h' the time derivative of the moving
    cloud's per-obstacle barrier (numpy, central differences), most urgent first."""
    rng = np.random.default_rng(11 + count)
    radius, delta, alpha1, tau = 0.1, 0.1, 4.0, 1e-6
    candidates = count + cb.MULTI_EXTRA_SPHERES

    @jax.jit
    def urgent(q, pos, v, owners, scenario):
        rows = cb.multi_rows(0, q, pos, jnp.ones(pos.shape[0], bool), scenario, delta, radius, candidates, "plane")
        return barrier_lib.most_urgent_rows(rows, v, owners, alpha1, count)

    checked = 0
    for _ in range(8):
        scenario, positions = random_scene(rng, spheres=5, robots=3)
        k = positions.shape[0]
        for _ in range(5):
            q, pos, v, vel = moving_robot_zero(rng, positions)

            def per_obstacle(t):
                points, _, obstacle = cloud_by_owner(0, jnp.asarray(pos + t * vel), jnp.ones(k, bool), scenario, radius)
                d2 = np.sum((points - (q + t * v)) ** 2, axis=1)
                ids = np.unique(obstacle)
                return ids, np.array([d2[obstacle == i].min() for i in ids]) - delta**2

            ids, h = per_obstacle(0.0)
            _, ahead = per_obstacle(tau)
            _, behind = per_obstacle(-tau)
            psi = (ahead - behind) / (2 * tau) + 0.5 * alpha1 * h
            nearest = np.argsort(h)[:candidates]
            chosen = nearest[np.argsort(psi[nearest])[:count]]
            if len(nearest) > count and np.sort(psi[nearest])[count] - psi[chosen].max() < 1e-6:
                continue  # a near tie in psi: either choice is right
            owners = jnp.asarray(np.concatenate([vel, np.zeros((1, 3))]))
            rows = urgent(jnp.asarray(q), jnp.asarray(pos), jnp.asarray(v), owners, scenario)
            np.testing.assert_allclose(np.asarray(rows.value), h[chosen], rtol=1e-10, atol=1e-12)
            checked += 1
    assert checked >= 30


@pytest.mark.parametrize("grid, radius", [(6, 0.25), (28, 0.25), (37, 0.1), (50, 0.4)])
def test_cover_delta_keeps_delta_from_the_sphere_between_its_samples(grid, radius):
    """cbf.sampling_margin=cover: every query at clearance in [0, delta) from the sphere (any direction,
    the poles and the gaps between samples included) has a sample closer than cover_delta, so h < 0
    there; without the margin some of them have h >= 0."""
    from lpjax.sensing.cloud import unit_sphere_grid, unit_sphere_grid_cover_cos
    rng = np.random.default_rng(grid)
    delta = 0.1
    samples = radius * unit_sphere_grid(grid)
    safe = float(cb.cover_delta(jnp.asarray(delta), jnp.asarray(radius), jnp.asarray(unit_sphere_grid_cover_cos(grid))))
    assert safe > delta
    directions = rng.normal(size=(20000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    clearance = rng.uniform(0.0, delta, size=(20000, 1))
    queries = (radius + clearance) * directions
    nearest = np.sqrt(np.min(np.sum((queries[:, None, :] - samples[None]) ** 2, axis=-1), axis=1))
    assert np.all(nearest < safe), (nearest.max(), safe)
    # the delta on the samples alone lets some of these queries through (the margin is needed)
    assert np.any(nearest > delta)


def test_multi_rows_with_the_cover_margin_use_each_spheres_own_delta():
    rng = np.random.default_rng(3)
    radius, delta = 0.1, 0.1
    scenario, positions = random_scene(rng, spheres=5, robots=3)
    present = jnp.ones(positions.shape[0], bool)
    for _ in range(10):
        q = jnp.asarray(rng.uniform(-1.5, 1.5, size=3) * np.array([1, 1, 0]))
        plain = cb.multi_rows(0, q, positions, present, scenario, delta, radius, 3, "plane")
        cover = cb.multi_rows(0, q, positions, present, scenario, delta, radius, 3, "plane", "cover")
        c = scenario.robot_sphere_cover_cos
        owner = np.asarray(plain.owner_gradient).any(axis=2).argmax(axis=1)
        sphere_radius = np.where(owner < positions.shape[0], radius, float(scenario.static_sphere_radius))
        expected = np.asarray(plain.value) + delta**2 - np.asarray(cb.cover_delta(delta, sphere_radius, c)) ** 2
        np.testing.assert_allclose(np.asarray(cover.value), expected, rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(np.asarray(cover.gradient), np.asarray(plain.gradient))


# ----- the neighbours' motion in h' and h'' -----


def moving_barrier(kind, q, v, positions, velocities, scenario, radius, delta, kappa, t, row=0):
    """The barrier at time t (numpy, from the built cloud) when the robot moves at v and every other
    robot's sphere at its velocity: nearest, softmin, or multi's ``row``-th obstacle (fixed by id)."""
    moved = positions + t * velocities
    points, owner, obstacle = cloud_by_owner(0, jnp.asarray(moved), jnp.ones(len(positions), bool), scenario, radius)
    d2 = np.sum((points - (q + t * v)) ** 2, axis=1)
    if kind == "nearest":
        return d2.min() - delta**2
    if kind == "softmin":
        return -logsumexp(-kappa * (d2 - delta**2)) / kappa
    return d2[obstacle == row].min() - delta**2


@pytest.mark.parametrize("kind", ["nearest", "softmin", "multi"])
def test_neighbor_motion_rows_are_the_time_derivatives(kind):
    """With each point moving at its owner's velocity, h' and the force-free part of h'' of every
    row (the exact 'point' Hessian) equal central differences in time of the moving cloud's barrier."""
    rng = np.random.default_rng(7)
    scenario, positions = random_scene(rng, spheres=4, robots=3, budget=800)
    k = positions.shape[0]
    radius, delta, kappa, mass, gravity = 0.1, 0.1, 40.0, 0.9, 9.81
    checked = 0

    @jax.jit
    def constraint_parts(q, pos, v, owners, scenario):
        present = jnp.ones(k, bool)
        if kind == "nearest":
            rows = perception.perceive(0, q, pos, present, scenario, delta, radius, perception.PerceptionSettings(
                hessian="point", neighbor_motion="velocity")).rows
        elif kind == "softmin":
            rows, _ = cb.softmin_rows(0, q, pos, present, scenario, delta, radius, kappa, "point", count=64,
                                      curvature="exact")
        else:
            rows = cb.multi_rows(0, q, pos, present, scenario, delta, radius, 2, "point")
        a0, b0 = barrier_lib.force_cbf_rows(rows, v, owners, mass, gravity, 0.0, 0.0)
        _, b1 = barrier_lib.force_cbf_rows(rows, v, owners, mass, gravity, 0.0, 1.0)
        return rows, a0, b0, b1

    for _ in range(40):
        q, pos, v, vel = moving_robot_zero(rng, positions)  # the robot sits at robot 0's position
        present = jnp.ones(k, bool)
        owners = jnp.asarray(np.concatenate([vel, np.zeros((1, 3))]))
        force = mass * gravity * np.array([0.0, 0.0, 1.0])  # zero acceleration of the robot itself
        rows, a0, b0, b1 = constraint_parts(jnp.asarray(q), jnp.asarray(pos), jnp.asarray(v), owners, scenario)
        second = float(np.asarray(a0)[0] @ force + b0[0])
        first = float(b1[0] - b0[0])
        # multi's first row: the obstacle whose nearest point the row holds
        points, _, obstacle = cloud_by_owner(0, jnp.asarray(pos), present, scenario, radius)
        row_obstacle = obstacle[np.argmin(np.sum((points - np.asarray(q - np.asarray(rows.gradient[0]) / 2)) ** 2,
                                                 axis=1))]
        h = lambda t: moving_barrier(kind, q, v, pos, vel, scenario, radius, delta, kappa, t, row_obstacle)  # noqa
        tau = 1e-4
        values = {t: h(t) for t in (-tau, -tau / 2, 0.0, tau / 2, tau)}
        # a nearest point that switches within +-tau has no second derivative: skip those
        if kind != "softmin" and abs((values[tau] - values[0.0]) / tau - (values[0.0] - values[-tau]) / tau) > 1e-3:
            continue
        # central differences, Richardson-extrapolated (truncation O(tau^4))
        d1 = {t: (values[t] - values[-t]) / (2 * t) for t in (tau, tau / 2)}
        d2 = {t: (values[t] - 2 * values[0.0] + values[-t]) / t**2 for t in (tau, tau / 2)}
        fd_first = (4 * d1[tau / 2] - d1[tau]) / 3
        fd_second = (4 * d2[tau / 2] - d2[tau]) / 3
        np.testing.assert_allclose(first, fd_first, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(second, fd_second, rtol=2e-4, atol=2e-4)
        checked += 1
    assert checked >= 30


def test_reciprocal_rows_keep_half_the_pair_drift_of_robot_rows_only():
    """cbf.neighbor_motion=reciprocal: a row of another robot's sphere keeps half of the drift
    h''|_{a=0} + alpha1 h' + alpha0 h of ``velocity`` (whose parts are checked against time differences
    above), gravity's term whole; a static sphere's row is velocity's; the normals are the same."""
    rng = np.random.default_rng(5)
    scenario, positions = random_scene(rng, spheres=4, robots=3, budget=800)
    k = positions.shape[0]
    mass, gravity, a0, a1 = 0.9, 9.81, 4.0, 4.0
    seen_robot = seen_static = 0
    for _ in range(30):
        q = jnp.asarray(rng.uniform(-1.5, 1.5, size=3) * np.array([1, 1, 0]))
        v = jnp.asarray(rng.normal(size=3) * np.array([1, 1, 0.2]))
        owners = jnp.asarray(np.concatenate([rng.normal(size=(k, 3)), np.zeros((1, 3))]))
        rows = cb.multi_rows(0, q, positions.at[0].set(q), jnp.ones(k, bool), scenario, 0.1, 0.1, 3, "plane")
        n_v, b_v = barrier_lib.force_cbf_rows(rows, v, owners, mass, gravity, a0, a1)
        n_r, b_r = barrier_lib.force_cbf_rows(rows, v, owners, mass, gravity, a0, a1, reciprocal=True)
        np.testing.assert_array_equal(np.asarray(n_r), np.asarray(n_v))
        weight = gravity * np.asarray(rows.gradient[:, 2])
        owner = np.asarray(rows.owner_gradient).any(axis=2).argmax(axis=1)
        robot = owner < k
        expected = np.where(robot, 0.5 * (np.asarray(b_v) + weight) - weight, np.asarray(b_v))
        np.testing.assert_allclose(np.asarray(b_r), expected, rtol=1e-12, atol=1e-12)
        seen_robot += int(robot.sum())
        seen_static += int((~robot).sum())
    assert seen_robot > 10 and seen_static > 10


def test_margin_rows_grow_delta_by_the_neighbours_approach_over_a_step():
    """cbf.neighbor_motion=margin: a row of robot j's sphere is |q - p|^2 - (delta + m)^2 with
    m = max(0, v_j . (q - p) / |q - p|) control_dt, p its nearest sampled point (brute force over the
    cloud by owner); static rows, gradients and Hessians are unchanged."""
    rng = np.random.default_rng(11)
    scenario, positions = random_scene(rng, spheres=4, robots=3, budget=800)
    k = positions.shape[0]
    delta, radius, dt = 0.1, 0.1, 0.02
    seen_robot = seen_static = approaching = 0
    for _ in range(30):
        q = jnp.asarray(rng.uniform(-1.5, 1.5, size=3) * np.array([1, 1, 0]))
        pos = positions.at[0].set(q)
        velocities = jnp.asarray(rng.normal(size=(k, 3)) * np.array([1, 1, 0]))
        rows = cb.multi_rows(0, q, pos, jnp.ones(k, bool), scenario, delta, radius, 3, "plane")
        grown = barrier_lib.neighbor_margin_rows(rows, velocities, delta, dt)
        for name in ("gradient", "hessian", "owner_gradient", "owner_hessian", "valid"):
            np.testing.assert_array_equal(np.asarray(getattr(grown, name)), np.asarray(getattr(rows, name)))
        points, owner_of_point, _ = cloud_by_owner(0, pos, jnp.ones(k, bool), scenario, radius)
        row_owner = np.asarray(rows.owner_gradient).any(axis=2).argmax(axis=1)
        for row in range(rows.value.shape[0]):
            if not bool(rows.valid[row]):
                continue
            if row_owner[row] < k:  # robot j's sphere: its nearest sampled point, by brute force
                mine = np.asarray(points)[np.asarray(owner_of_point) == row_owner[row]]
                p = mine[np.argmin(np.sum((mine - np.asarray(q)) ** 2, axis=1))]
                n = (np.asarray(q) - p) / np.linalg.norm(np.asarray(q) - p)
                m = max(0.0, float(np.asarray(velocities[row_owner[row]]) @ n)) * dt
                approaching += m > 0
                expected = float(np.sum((np.asarray(q) - p) ** 2)) - (delta + m) ** 2
                np.testing.assert_allclose(float(grown.value[row]), expected, rtol=1e-10, atol=1e-12)
                seen_robot += 1
            else:
                assert float(grown.value[row]) == float(rows.value[row])
                seen_static += 1
    assert seen_robot > 10 and seen_static > 10 and approaching > 5


def test_neighbor_motion_with_resting_neighbours_is_the_fixed_cloud_constraint():
    rng = np.random.default_rng(8)
    scenario, positions = random_scene(rng, spheres=4, robots=2)
    q = positions[0]
    v = jnp.asarray(rng.normal(size=3) * np.array([1, 1, 0]))

    @jax.jit
    def constraints(q, positions, v, scenario):
        seen = perception.perceive(0, q, positions, jnp.ones(2, bool), scenario, 0.1, 0.1,
                                   perception.PerceptionSettings(neighbor_motion="velocity"))
        expected = barrier_lib.force_cbf_constraint(seen.barrier, v, 0.9, 9.81, 4.0, 4.0)
        return expected, [barrier_lib.force_cbf_rows(seen.rows, v, owners, 0.9, 9.81, 4.0, 4.0)
                          for owners in (None, jnp.zeros((3, 3)))]

    expected, found = constraints(q, positions, v, scenario)
    for normals, offsets in found:
        np.testing.assert_allclose(normals[0], expected[0], rtol=1e-14)
        np.testing.assert_allclose(offsets[0], expected[1], rtol=1e-12)


def test_nearest_owner_is_the_same_for_both_searches():
    rng = np.random.default_rng(9)
    program = jax.jit(lambda q, positions, present, scenario, search: perception.perceive(
        1, q, positions, present, scenario, 0.1, 0.1,
        perception.PerceptionSettings(search=search, neighbor_motion="velocity")).rows,
        static_argnums=4)
    for _ in range(4):
        scenario, positions = random_scene(rng, spheres=5, robots=3)
        present = jnp.ones(3, bool)
        points, owner, _ = cloud_by_owner(1, positions, present, scenario, 0.1)
        for _ in range(10):
            q = jnp.asarray(rng.uniform(-1.5, 1.5, size=3) * np.array([1, 1, 0]))
            found = [program(q, positions, present, scenario, s) for s in ("direct", "matmul")]
            expected = owner[np.argmin(np.sum((points - np.asarray(q)) ** 2, axis=1))]
            for rows in found:
                assert int(np.asarray(rows.owner_gradient[0]).any(axis=1).argmax()) == expected


# ----- the active-set QP -----


def proxsuite_qp(k, a, b):
    """proxsuite dense on min 1/2 |x|^2 - k.x s.t. a x + b >= 0, rows scaled to unit length (its
    stopping test is on the constraint value), tolerances tightened until it is exact to 1e-10."""
    norm = np.linalg.norm(a, axis=1)
    norm = np.where(norm > 0, norm, 1.0)
    a, b = a / norm[:, None], b / norm
    qp = proxsuite.proxqp.dense.QP(k.size, 0, a.shape[0])
    qp.settings.eps_abs = 1e-14
    qp.settings.eps_rel = 0.0
    qp.settings.max_iter = 10_000
    qp.settings.mu_min_in = 1e-14
    qp.settings.mu_min_eq = 1e-14
    qp.init(np.eye(k.size), -k, None, None, a, -b, np.full(a.shape[0], 1e20))
    qp.solve()
    return qp


def lp_feasible(a, b):
    """Whether some x has a x + b >= 0 (scipy's HiGHS LP, independent of both QP solvers)."""
    result = scipy.optimize.linprog(np.zeros(a.shape[1]), A_ub=-a, b_ub=b, bounds=[(None, None)] * a.shape[1],
                                    method="highs")
    return result.status == 0


def random_qps(rng, count, m, n=3):
    """Random problems with degenerate ones mixed in: duplicate rows, parallel rows with other offsets,
    zero rows (b of either sign), opposite rows; about a third infeasible."""
    k = rng.normal(size=(count, n)) * rng.choice([0.1, 1.0, 10.0], size=(count, 1))
    a = rng.normal(size=(count, m, n)) * rng.choice([0.01, 1.0, 100.0], size=(count, m, 1))
    b = rng.normal(size=(count, m)) * np.linalg.norm(a, axis=2)
    kind = rng.integers(0, 5, size=count)
    for i in range(count):
        if kind[i] == 1:
            a[i, 1], b[i, 1] = a[i, 0], b[i, 0]
        elif kind[i] == 2:
            a[i, 1], b[i, 1] = 2.5 * a[i, 0], rng.normal() * np.linalg.norm(a[i, 0])
        elif kind[i] == 3:
            a[i, 0] = 0.0
            b[i, 0] = abs(b[i, 0]) * rng.choice([-1.0, 1.0])
        elif kind[i] == 4:
            a[i, 1] = -a[i, 0]
    return k, a, b, kind


@pytest.mark.parametrize("m", [2, 3, 4])
def test_active_set_qp_matches_proxsuite(m):
    rng = np.random.default_rng(10 + m)
    k, a, b, kind = random_qps(rng, 150, m)
    ours = jax.jit(jax.vmap(solve_active_set_qp))(jnp.asarray(k), jnp.asarray(a), jnp.asarray(b))
    solution, feasible = np.asarray(ours.solution), np.asarray(ours.feasible)
    multiplier = np.asarray(ours.multiplier)
    worst, infeasible, compared = 0.0, 0, 0
    for i in range(len(k)):
        expected = lp_feasible(a[i], b[i])
        assert bool(feasible[i]) == expected, (i, kind[i])
        if not expected:
            infeasible += 1
            continue
        qp = proxsuite_qp(k[i], a[i], b[i])
        # proxsuite does not always reach 1e-14 (multipliers ~1e4 on rows 1e4 apart in length): those
        # are checked by the KKT conditions below only
        if qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED:
            worst = max(worst, np.abs(qp.results.x - solution[i]).max() / max(1.0, np.abs(k[i]).max()))
            compared += 1
        # KKT with the reported multipliers: lam >= 0, u - k = A^T lam, complementary
        scale = max(1.0, np.abs(k[i]).max())
        assert multiplier[i].min() >= -1e-9 * scale
        np.testing.assert_allclose(solution[i] - k[i], a[i].T @ multiplier[i], atol=1e-9 * scale)
        slack = a[i] @ solution[i] + b[i]
        assert slack.min() >= -1e-9 * scale * max(1.0, np.abs(a[i]).max())
    assert worst <= 1e-8, worst
    assert compared >= 0.95 * (len(k) - infeasible)
    assert 10 <= infeasible <= 100
    assert set(kind[feasible]) == {0, 1, 2, 3, 4}  # degenerate feasible problems were solved


def test_active_set_qp_infeasible_fallback_is_the_least_violating_candidate():
    # a zero row with b < 0 cannot hold: the rest is still honoured
    k = jnp.array([0.0, 0.0, 0.0])
    a = jnp.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    b = jnp.array([-1.0, -2.0])
    solve = jax.jit(solve_active_set_qp)
    out = solve(k, a, b)
    assert not bool(out.feasible)
    np.testing.assert_allclose(out.solution, [2.0, 0.0, 0.0], atol=1e-12)
    # opposite rows x >= 1 and x <= -1: the candidate on either violates the other by 2; the first wins
    out = solve(k, jnp.array([[1.0, 0, 0], [-1.0, 0, 0]]), jnp.array([-1.0, -1.0]))
    assert not bool(out.feasible) and abs(float(out.solution[0])) == pytest.approx(1.0)


def test_active_set_qp_with_one_row_is_the_closed_form():
    rng = np.random.default_rng(11)
    k = rng.normal(size=(500, 3))
    a = rng.normal(size=(500, 1, 3)) * rng.choice([0.01, 1.0, 100.0], size=(500, 1, 1))
    b = rng.normal(size=(500, 1)) * 3
    ours = jax.jit(jax.vmap(solve_active_set_qp))(jnp.asarray(k), jnp.asarray(a), jnp.asarray(b))
    closed = jax.jit(jax.vmap(solve_halfspace_qp))(jnp.asarray(k), jnp.asarray(a[:, 0]), jnp.asarray(b[:, 0]))
    np.testing.assert_allclose(ours.solution, closed.solution, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ours.multiplier[:, 0], closed.multiplier, rtol=1e-10, atol=1e-12)
    assert np.array_equal(np.asarray(ours.active), np.asarray(closed.active))


def test_active_set_qp_gradient_matches_finite_differences_and_is_finite_when_degenerate():
    rng = np.random.default_rng(12)
    k, a, b, kind = random_qps(rng, 60, 3)
    weights = rng.normal(size=3)

    @jax.jit
    def loss(k_, a_, b_):
        return solve_active_set_qp(k_, a_, b_).solution @ weights

    grad = jax.jit(jax.grad(loss, argnums=(0, 1, 2)))
    checked = 0
    for i in range(len(k)):
        g = grad(jnp.asarray(k[i]), jnp.asarray(a[i]), jnp.asarray(b[i]))
        assert all(np.all(np.isfinite(np.asarray(x))) for x in g)
        if kind[i] != 0:
            continue
        # central differences in k (away from a change of active set: the two one-sided slopes agree)
        step = 1e-6
        fd = []
        for e in np.eye(3):
            up, mid, down = (float(loss(jnp.asarray(k[i] + s * e), jnp.asarray(a[i]), jnp.asarray(b[i])))
                             for s in (step, 0.0, -step))
            if abs((up - mid) - (mid - down)) > 1e-9:
                break
            fd.append((up - down) / (2 * step))
        else:
            np.testing.assert_allclose(g[0], fd, rtol=1e-5, atol=1e-7)
            checked += 1
    assert checked >= 5


def test_active_set_qp_float32_is_close_to_float64():
    rng = np.random.default_rng(13)
    k, a, b, kind = random_qps(rng, 200, 3)
    keep = kind == 0
    f = jax.jit(jax.vmap(solve_active_set_qp))
    ours64 = f(jnp.asarray(k[keep]), jnp.asarray(a[keep]), jnp.asarray(b[keep]))
    ours32 = f(*(jnp.asarray(x[keep], jnp.float32) for x in (k, a, b)))
    same = np.asarray(ours64.feasible) & np.asarray(ours32.feasible)
    assert same.sum() >= 0.9 * np.asarray(ours64.feasible).sum()
    scale = np.maximum(1.0, np.abs(k[keep][same]).max(axis=1))
    error = np.abs(np.asarray(ours32.solution)[same] - np.asarray(ours64.solution)[same]).max(axis=1) / scale
    assert np.median(error) < 1e-5


def test_subsets_are_every_independent_candidate():
    rows, mask = subsets(4, 3)
    assert len(rows) == 15 and mask.sum(axis=1).max() == 3  # 2^4 less the 4-row set (rank <= 3)
    assert len({tuple(r[m]) for r, m in zip(rows, mask)}) == 15


@pytest.mark.parametrize("barrier", ["nearest", "multi"])
def test_in_plane_constraint_leaves_the_vertical_force_nominal(barrier):
    """cbf.in_plane=true: the rows' derivatives are h's on z = 0 -- its x, y gradient (against central
    differences of h(x, y, 0) for the nearest point held) and no z part -- so the CBF-QP corrects the
    nominal force in the plane only; without it the doorway's off-equator sphere grid (G = 37) makes
    the QP push vertically, the escape the planar clamp undoes."""
    from lpjax.controllers import livepoint
    from lpjax.controllers.base import Plan, RobotView
    from lpjax.dynamics.plant import rest_state

    _, scenario, sim, params = simulation_inputs("scenario=doorway", "sim.dtype=float64")
    k = scenario.starts.shape[0]
    forces = {}
    for in_plane in (False, True):
        config = replaced(sim, {"cbf.barrier": barrier, "cbf.multi_count": 3, "cbf.in_plane": in_plane})
        position = jnp.array([0.1 + 0.5 * 0.5, 2.0 - 0.25 - 0.1 - 0.02, 0.0])  # 2 cm outside the gap's edge
        state = rest_state(position)._replace(velocity=jnp.array([0.3, 0.8, 0.0]))
        positions = jnp.stack([position, jnp.array([0.75, 0.0, 0.0])])
        seen = perception.perceive(0, position, positions, jnp.ones(k, bool), scenario, params.cbf.delta,
                                   params.sensor.robot_radius,
                                   perception.PerceptionSettings(hessian=config.fidelity.hessian, barrier=barrier,
                                                                 multi_count=3))
        data = livepoint.no_liveness(k, position.dtype)
        view = RobotView(jnp.asarray(0), state, positions, jnp.zeros_like(positions), jnp.ones(k, bool),
                         jnp.asarray(2.0), position)
        command = livepoint.command(view, seen, Plan(data, jnp.asarray(False)), (), scenario, params, config)
        nominal = livepoint.nominal_force_command(0, state, 1.0, jnp.asarray(2.0), position, scenario, params, config)
        assert bool(command.constraint_active)
        forces[in_plane] = (np.asarray(command.force), np.asarray(nominal))
    (free, nominal_free), (plane, nominal_plane) = forces[False], forces[True]
    assert abs(free[2] - nominal_free[2]) > 1e-3  # the 3-D constraint pushes vertically
    assert abs(plane[2] - nominal_plane[2]) < 1e-12
    # the in-plane gradient is the derivative of h(x, y, 0) (nearest point held)
    q = jnp.array([0.2, 1.6, 0.0])
    info = perception.perceive(0, q, positions, jnp.ones(k, bool), scenario, params.cbf.delta,
                               params.sensor.robot_radius).barrier
    flat = barrier_lib.barrier_in_plane(info)
    point = np.asarray(info.nearest_point)
    h = lambda x: float(np.sum((x - point) ** 2) - float(params.cbf.delta) ** 2)  # noqa: E731
    eps = 1e-6
    fd = [(h(np.asarray(q) + eps * e) - h(np.asarray(q) - eps * e)) / (2 * eps) for e in np.eye(3)[:2]]
    np.testing.assert_allclose(np.asarray(flat.gradient), [*fd, 0.0], rtol=1e-7, atol=1e-9)
    assert abs(float(info.gradient[2])) > 1e-3 and np.all(np.asarray(flat.hessian)[2] == 0)


# ----- the configuration -----


def test_config_keys_reach_the_simulator():
    cfg = compose_config("scenario=doorway", "cbf.barrier=multi", "cbf.multi_count=3", "cbf.neighbor_motion=velocity",
                         "cbf.softmin_kappa=250", "cbf.softmin_hessian=exact", "cbf.multi_order=urgency")
    sim = config_lib.sim_config_from_config(cfg)
    assert sim.cbf.multi_order == "urgency"
    params = config_lib.sim_params_from_config(cfg)
    assert (sim.cbf.barrier, sim.cbf.multi_count, sim.cbf.neighbor_motion, sim.cbf.softmin_hessian) == \
        ("multi", 3, "velocity", "exact")
    assert float(params.cbf.softmin_kappa) == 250.0
    assert "cbf.softmin_kappa" in schema.DYNAMIC_KEYS and "cbf.barrier" not in schema.DYNAMIC_KEYS
    default = config_lib.sim_config_from_config(compose_config())
    assert (default.cbf.barrier, default.cbf.neighbor_motion, default.cbf.softmin_hessian) == ("nearest", "none", "obstacle")


@pytest.mark.parametrize("override, message", [
    ("cbf.barrier=softmn", r"^cbf.barrier='softmn': must be one of \[nearest, softmin, multi, body, braking\] \(did you mean softmin\?\)$"),
    ("cbf.multi_count=9", r"^cbf.multi_count=9: must be an integer in \[2, 8\]$"),
    ("cbf.softmin_kappa=0", r"^cbf.softmin_kappa=0: must be a finite number > 0$"),
    ("cbf.neighbor_motion=relative", r"^cbf.neighbor_motion='relative': must be one of \[none, velocity, reciprocal, margin, reciprocal_braking\]"),
    ("cbf.softmin_hessian=plane", r"^cbf.softmin_hessian='plane': must be one of \[obstacle, exact\]"),
    ("cbf.multi_order=nearest", r"^cbf.multi_order='nearest': must be one of \[distance, urgency\]"),
    ("cbf.sampling_margin=exact", r"^cbf.sampling_margin='exact': must be one of \[none, cover\]"),
])
def test_bad_values_are_one_line_errors(override, message):
    key, value = override.split("=")
    with pytest.raises(schema.ConfigError, match=message):
        schema.check_override(key, [int(value) if value.isdigit() else value])


def test_row_choices_need_the_multi_barrier():
    with pytest.raises(schema.ConfigError, match=r"^cbf.in_plane=true: must be false with fidelity.planar_clamp=false"):
        compose_config("cbf.in_plane=true", "fidelity.planar_clamp=false")
    with pytest.raises(schema.ConfigError, match=r"^cbf.neighbor_motion='reciprocal': must be none or velocity with "
                                                 r"cbf.barrier=softmin"):
        compose_config("cbf.barrier=softmin", "cbf.neighbor_motion=reciprocal")
    with pytest.raises(schema.ConfigError, match=r"^cbf.neighbor_motion='margin': must be none or velocity with "
                                                 r"cbf.barrier=softmin"):
        compose_config("cbf.barrier=softmin", "cbf.neighbor_motion=margin")
    for override in ("cbf.multi_order=urgency", "cbf.sampling_margin=cover"):
        key, value = override.split("=")
        with pytest.raises(schema.ConfigError, match=rf"^{key}='{value}': must be \w+ with cbf.barrier=nearest"):
            compose_config(override)
    compose_config("cbf.barrier=multi", "cbf.multi_order=urgency", "cbf.sampling_margin=cover")


def test_composite_barriers_need_analytic_derivatives():
    with pytest.raises(schema.ConfigError, match=r"^cbf.barrier='softmin': must be nearest with "
                                                 r"fidelity.derivatives=quadratic_fit"):
        compose_config("fidelity=reference", "cbf.barrier=softmin")
    with pytest.raises(ValueError, match="needs fidelity.derivatives=analytic"):
        replaced(config_lib.sim_config_from_config(compose_config()), {"cbf.barrier": "multi",
                                                                        "fidelity.derivatives": "quadratic_fit"})


# ----- the safety properties, for each barrier (the forest, float64; cf. tests/test_safety_properties.py) -----

SETTINGS = settings(max_examples=25, deadline=None)
REST_STEPS = 50


@pytest.fixture(scope="module")
def forest():
    cfg, scenario, sim, params = simulation_inputs("scenario=forest", "sim.dtype=float64")
    programs = {}

    def program(barrier, steps):
        if (barrier, steps) not in programs:
            config = replaced(sim, {"cbf.barrier": barrier})

            def control_step(state, goal):
                sc = scenario._replace(goals=goal[None])
                thrust, moment, _ = robot_command(0, state, state.position[None], jnp.ones((1,), bool), 1.0, 0.0,
                                                  state.position, sc, params, config)
                final, sub = advance(state, thrust, moment, params.plant, config.sim.substeps,
                                     config.fidelity.planar_clamp, record_substeps=True)
                h = jax.vmap(lambda q: barrier_value(q, scenario.static_cloud, params.cbf.delta))(sub.position)
                own = jax.vmap(lambda q: own_barrier(barrier, q))(sub.position)
                return final, (h, own)

            programs[barrier, steps] = jax.jit(
                lambda s, g: jax.lax.scan(lambda c, _: control_step(c, g), s, None, length=steps))
        return programs[barrier, steps]

    def own_barrier(barrier, q):
        """The barrier the constraint keeps (the soft-min's own value; else the nearest point's)."""
        if barrier != "softmin":
            return barrier_value(q, scenario.static_cloud, params.cbf.delta)
        rows, _ = cb.softmin_rows(0, q, q[None], jnp.ones((1,), bool), scenario, params.cbf.delta,
                                  params.sensor.robot_radius, params.cbf.softmin_kappa)
        return rows.value[0]

    centers = np.asarray(cfg.scenario.obstacles.centers, float)
    clearance = jax.jit(lambda q: jnp.sqrt(jnp.min(jnp.sum((scenario.static_cloud.points - q) ** 2, axis=-1))))
    return {"centers": np.concatenate([centers, np.zeros((len(centers), 1))], axis=1),
            "radii": np.full(len(centers), float(cfg.scenario.obstacles.radii)), "program": program,
            "own": jax.jit(own_barrier, static_argnums=0), "clearance": clearance, "delta": float(params.cbf.delta),
            "dt": float(params.sim.control_dt)}


def near_sphere(forest, index, bearing, gap):
    """A point at clearance delta + ``gap`` from sphere ``index``'s sampled surface (assumed outside
    every sphere) and its clearance margin beyond delta."""
    center, radius = forest["centers"][index], forest["radii"][index]
    position = center + (radius + forest["delta"] + gap) * np.array([math.cos(bearing), math.sin(bearing), 0.0])
    inside = np.linalg.norm(forest["centers"] - position, axis=1) <= forest["radii"]
    assume(not inside.any())
    return jnp.asarray(position), float(forest["clearance"](jnp.asarray(position))) - forest["delta"]


def pinned_start(forest):
    """The pinned counterexample's start: from rest 1 mm beyond delta outside sphere 4, bearing 4 rad."""
    center, radius = forest["centers"][4], forest["radii"][4]
    return jnp.asarray(center + (radius + forest["delta"] + 1e-3) * np.array([math.cos(4.0), math.sin(4.0), 0.0]))


def own_gap(forest, barrier, position):
    """The clearance margin the barrier itself grants at ``position`` [m]: sqrt(h + delta^2) - delta."""
    h = float(forest["own"](barrier, position))
    return math.sqrt(max(h + forest["delta"] ** 2, 0.0)) - forest["delta"]


angle = st.floats(0.0, 2 * math.pi)
goal = st.tuples(st.floats(-1.3, 1.6), st.floats(0.0, 4.5))


@pytest.mark.parametrize("barrier", ["softmin", "multi"])
@SETTINGS
@given(index=st.integers(0, 7), bearing=angle, extra=st.floats(0.0, 0.3), speed=st.floats(0.0, 1.0), heading=angle,
       target=goal)
def test_h_stays_nonnegative_over_a_step_with_a_speed_margin(forest, barrier, index, bearing, extra, speed, heading,
                                                             target):
    """From a start whose margin (in the barrier's own terms: the soft-min is below the nearest-point
    h) covers one step at its speed, the nearest-point h stays >= 0 at every RK4 sub-step of the step,
    and so does the barrier's own h for multi (the soft-min's own h does not:
    test_the_softmin_own_margin_is_not_a_distance)."""
    position, h, own, gap = one_step_from_margin(forest, barrier, index, bearing, extra, speed, heading, target)
    assert float(jnp.min(h)) >= 0.0, (float(jnp.min(h)), gap)
    if barrier == "multi":
        assert float(jnp.min(own)) >= 0.0, (float(jnp.min(own)), gap)


def one_step_from_margin(forest, barrier, index, bearing, extra, speed, heading, target):
    """One control step from near sphere ``index`` with a margin of one step at ``speed`` (assumed, in
    the barrier's own terms): (start, nearest-point h, own h over the sub-steps, the clearance margin)."""
    margin = speed * forest["dt"] + 1e-3
    position, gap = near_sphere(forest, index, bearing, margin + extra + 0.03 * (barrier == "softmin"))
    assume(min(gap, own_gap(forest, barrier, position)) >= margin)
    velocity = speed * jnp.array([math.cos(heading), math.sin(heading), 0.0])
    _, (h, own) = forest["program"](barrier, 1)(rest_state(position)._replace(velocity=velocity),
                                                jnp.array([*target, 0.0]))
    return position, h, own, gap


@pytest.mark.xfail(strict=True, reason=(
    "measured (hypothesis, 2026-12-22): between spheres 0 and 1, heading to sphere 1 at 0.5 m/s, 24 mm beyond "
    "delta from the nearest sample and 11.4 mm in the soft-min's own terms (a step at 0.5 m/s: 10 mm, +1 mm), "
    "the soft-min's own h reaches -6.6e-6 m^2 within the step while the nearest-point h stays at 0.0031 m^2. sqrt(h_softmin + delta^2) is not a "
    "distance: between two spheres of near-equal weight its gradient exceeds 1, so a margin in its terms "
    "does not cover a step at the robot's speed. The soft-min's guarantee is on the nearest-point h only."))
def test_the_softmin_own_margin_is_not_a_distance(forest):
    _, h, own, _ = one_step_from_margin(forest, "softmin", 0, 0.0, 0.23534849905713498, 0.5, 0.0, (0.0, 0.0))
    assert float(jnp.min(h)) >= 0.0
    assert float(jnp.min(own)) >= 0.0


def test_multi_passes_the_pinned_nearest_point_switch_counterexample(forest):
    """tests/test_safety_properties.py's pinned counterexample (from rest 1 mm outside sphere 4, goal
    (0, 0): the nearest-point barrier reaches h = -0.0031 after 0.98 s): with one row per obstacle
    the sphere ahead is a row from the start, and h stays >= 0 for the whole second."""
    position = pinned_start(forest)
    _, (h, _) = forest["program"]("multi", REST_STEPS)(rest_state(position), jnp.array([0.0, 0.0, 0.0]))
    assert float(jnp.min(h)) >= 0.0


@pytest.mark.xfail(strict=True, reason=(
    "measured: the soft-min does not pass the pinned counterexample (h = -0.0031 m^2 at 0.98 s, as the nearest "
    "point). (1) Its start lies outside the soft-min's own safe set: 1 mm beyond delta, h_softmin = -0.0028 m^2 "
    "at kappa = 500 (the bias log(n)/kappa of the densely sampled sphere exceeds the margin; "
    "test_the_pinned_start_is_outside_the_softmin_safe_set). (2) The sphere ahead enters the weights only once "
    "its h_j is within a few 1/kappa (0.002 m^2) of the nearest one's, about when the nearest point switches: "
    "from inside its own safe set (14 mm further out), with the QP force applied exactly to a double "
    "integrator, h still reaches -0.0073 m^2 (-0.0098 with cbf.softmin_hessian=exact). A kappa small enough "
    "to weigh the sphere ahead from the start (about 10 1/m^2: its h_j is 0.25 m^2 above) puts the soft-min "
    "at -0.58 m^2 there, far outside its own safe set. cbf.barrier=multi passes it."))
def test_softmin_passes_the_pinned_counterexample(forest):
    position = pinned_start(forest)
    _, (h, _) = forest["program"]("softmin", REST_STEPS)(rest_state(position), jnp.array([0.0, 0.0, 0.0]))
    assert float(jnp.min(h)) >= 0.0


def test_the_pinned_start_is_outside_the_softmin_safe_set(forest):
    assert float(forest["own"]("softmin", pinned_start(forest))) < -0.002
    assert float(forest["own"]("nearest", pinned_start(forest))) > 0.0


@pytest.mark.slow
@settings(max_examples=40, deadline=None)
@given(index=st.integers(0, 7), bearing=angle, extra=st.floats(0.0, 0.3), target=goal)
@example(index=4, bearing=4.0, extra=0.0, target=(0.0, 0.0))
def test_multi_keeps_h_nonnegative_from_rest_for_a_second(forest, index, bearing, extra, target):
    """The from-rest property that the nearest-point barrier fails (xfail in tests/test_safety_properties.py),
    with one row per obstacle (slow: 40 one-second runs; the pinned case above is its fast equivalent)."""
    position, gap = near_sphere(forest, index, bearing, 1e-3 + extra)
    assume(gap >= 1e-3)
    _, (h, _) = forest["program"]("multi", REST_STEPS)(rest_state(position), jnp.array([*target, 0.0]))
    assert float(jnp.min(h)) >= 0.0, float(jnp.min(h))


# ----- one row per obstacle on the known body (cbf.barrier=body) -----


@pytest.mark.parametrize("count", [2, 3, 6])
def test_body_rows_are_the_nearest_spheres_themselves(count):
    """Each row is |q - c|^2 - (r + delta)^2 of one sphere (static r = 0.25, robots r = 0.1), the rows the
    ``count`` of least clearance |q - c| - r, gradient 2 (q - c), Hessian 2 I -- checked against a brute
    force over the spheres."""
    rng = np.random.default_rng(10 + count)
    radius, delta = 0.1, 0.12
    program = jax.jit(lambda q, positions, present, scenario: cb.multi_rows(
        0, q, positions, present, scenario, delta, jnp.asarray(radius), count, "plane", surface="body"))
    for _ in range(5):
        scenario, positions = random_scene(rng, spheres=5, robots=4)
        k = positions.shape[0]
        present = jnp.asarray(rng.random(k) < 0.7).at[0].set(True)
        centres = np.concatenate([np.asarray(scenario.static_sphere_centers), np.asarray(positions)[1:]])
        radii = np.concatenate([np.full(5, 0.25), np.full(k - 1, radius)])
        owners = np.concatenate([np.full(5, k), np.arange(1, k)])
        keep = np.concatenate([np.ones(5, bool), np.asarray(present)[1:]])
        centres, radii, owners = centres[keep], radii[keep], owners[keep]
        for _ in range(5):
            q = rng.uniform(-1.5, 1.5, size=3) * np.array([1, 1, 0])
            distance = np.linalg.norm(centres - q, axis=1)
            order = np.argsort(distance - radii)[:count]
            rows = program(jnp.asarray(q), positions, present, scenario)
            valid = np.asarray(rows.valid)
            assert valid.sum() == min(count, len(centres))
            np.testing.assert_allclose(np.asarray(rows.value)[valid], distance[order] ** 2 - (radii[order] + delta) ** 2,
                                       rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(np.asarray(rows.gradient)[valid], 2.0 * (q - centres[order]), atol=1e-12)
            np.testing.assert_allclose(np.asarray(rows.hessian)[valid], np.broadcast_to(2.0 * np.eye(3),
                                                                                        (valid.sum(), 3, 3)))
            assert np.array_equal(np.asarray(rows.owner_gradient).any(axis=2).argmax(axis=1)[valid], owners[order])


def test_inside_a_breached_body_the_body_row_pushes_out_where_the_sample_row_pulls_in():
    """The geometric cause of deep contacts on the samples (docs/barriers.md): 30 mm inside another robot's
    sphere (centre distance 0.07 m < r = 0.1 m), the nearest sample lies on the near side, so the sample
    row's gradient 2 (q - p*) points towards the other centre and its h is above -delta^2 -- the body
    row's gradient points away and its h reads the overlap."""
    scenario = make_scenario([[0.0, 0.0], [0.07, 0.0]], [[1.0, 0.0], [-1.0, 0.0]], [], 0.25, dtype=jnp.float64)
    positions = jnp.asarray([[0.0, 0.0, 0.0], [0.07, 0.0, 0.0]], jnp.float64)
    present = jnp.ones(2, bool)
    q = positions[0]
    away = np.asarray(q - positions[1])
    samples = cb.multi_rows(0, q, positions, present, scenario, 0.1, 0.1, 2, "plane")
    body = cb.multi_rows(0, q, positions, present, scenario, 0.1, 0.1, 2, "plane", surface="body")
    assert float(np.asarray(samples.gradient)[0] @ away) < 0  # towards the other centre
    assert float(np.asarray(body.gradient)[0] @ away) > 0  # away from it
    assert float(samples.value[0]) > -0.1**2 - 1e-12  # bounded below by -delta^2
    np.testing.assert_allclose(float(body.value[0]), 0.07**2 - 0.2**2, atol=1e-12)


def test_body_barrier_is_refused_with_a_ray_sensor():
    with pytest.raises(schema.ConfigError, match="cbf.barrier='body'"):
        compose_config("controller=livepoint", "cbf.barrier=body", "sensor=lidar")
    compose_config("controller=livepoint", "cbf.barrier=body", "cbf.multi_order=urgency", "cbf.multi_count=6")


@pytest.mark.parametrize("surface", ["samples", "body"])
def test_robot_rows_give_the_robots_their_own_rows(surface):
    """cbf.robot_rows=R: the first multi_count rows are the static obstacles' (as if no robot were there),
    the next R the R other robots of least clearance -- however near the walls are."""
    rng = np.random.default_rng(7)
    radius, delta, count, robots_rows = 0.1, 0.12, 3, 2
    program = jax.jit(lambda q, positions, present, scenario, statics_only: cb.multi_rows(
        0, q, positions, present, scenario, delta, jnp.asarray(radius), count, "plane", surface=surface,
        robot_rows=0 if statics_only else robots_rows), static_argnums=4)
    for _ in range(4):
        scenario, positions = random_scene(rng, spheres=6, robots=5)
        present = jnp.ones(5, bool)
        for _ in range(4):
            q = rng.uniform(-1.5, 1.5, size=3) * np.array([1, 1, 0])
            rows = program(jnp.asarray(q), positions, present, scenario, False)
            assert np.asarray(rows.valid).shape == (count + robots_rows,)
            alone = program(jnp.asarray(q), positions[:1], present[:1], scenario, True)
            np.testing.assert_allclose(np.asarray(rows.value)[:count], np.asarray(alone.value), atol=1e-12)
            owners = np.asarray(rows.owner_gradient).any(axis=2).argmax(axis=1)
            assert np.all(owners[:count] == 5)  # the static owner
            others = np.asarray(positions)[1:]
            clearance = np.linalg.norm(others - q, axis=1) - radius
            nearest = 1 + np.argsort(clearance)[:robots_rows]
            assert owners[count:].tolist() == nearest.tolist()


# ----- the stopping-segment barrier (cbf.barrier=braking) -----


def test_braking_satisfies_every_braking_row_whenever_every_h_is_nonnegative():
    """The barrier's design property (lpjax.barriers.braking): a = -beta v meets every row at once, so the
    decentralised QP is feasible while every h >= 0 -- over random planar crowds with a static sphere."""
    from lpjax.barriers import braking

    rng = np.random.default_rng(0)
    m, g, beta, alpha, delta = 0.92, 9.81, 2.0, 4.0, 0.12
    checked = 0
    for _ in range(200):
        k = 6
        pos = rng.uniform(-1, 1, size=(k, 3)) * np.array([1, 1, 0])
        vel = rng.normal(size=(k, 3)) * np.array([1, 1, 0])
        scenario = make_scenario(pos[:, :2].tolist(), pos[:, :2].tolist(), [[0.5, 0.5]], 0.25, point_budget=500,
                                 dtype=jnp.float64)
        rows = braking.braking_rows(0, jnp.asarray(pos[0]), jnp.asarray(vel[0]), jnp.asarray(pos), jnp.asarray(vel),
                                    jnp.ones(k, bool), scenario, delta, 0.1, beta, alpha, m, g, 2, 4)
        valid = np.asarray(rows.valid)
        if np.any(np.asarray(rows.value)[valid] < 0):
            continue
        checked += 1
        force = np.asarray(braking.braking_force(jnp.asarray(vel[0]), beta, m, g))
        slack = np.asarray(rows.normals) @ force + np.asarray(rows.offsets)
        assert np.all(slack[valid] >= -1e-9 * (1 + np.abs(np.asarray(rows.offsets)[valid])))
    assert checked > 50


def test_stopping_segment_barrier_against_a_dense_sampling_of_the_segment():
    """h is the squared distance from the origin to the segment dp + s dv / beta, s in [0, 1], minus D^2."""
    from lpjax.barriers import braking

    rng = np.random.default_rng(1)
    dp, dv = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    b = braking.segment_barrier(jnp.asarray(dp), jnp.asarray(dv), jnp.full(50, 0.2), 2.0)
    s = np.linspace(0, 1, 20001)
    dense = np.min(np.sum((dp[:, None] + s[None, :, None] * dv[:, None] / 2.0) ** 2, axis=-1), axis=1) - 0.04
    np.testing.assert_allclose(np.asarray(b.value), dense, atol=1e-6)


@pytest.mark.parametrize("surface", ["samples", "body"])
def test_braking_split_rows_are_met_by_braking_and_add_up_to_the_pair_condition(surface):
    """cbf.neighbor_motion=reciprocal_braking: (1) with every h >= 0, braking at alpha1 (F = m (-alpha1 v + g e3))
    meets every row, robots' and static; (2) for two robots on each other's bodies the two rows add up to the
    pair's condition on the relative acceleration, grad h . (a_i - a_j) + u^T H u + alpha1 h' + alpha0 h >= 0,
    exactly as the half split's rows do (so the split changes who does what, not what the pair keeps)."""
    rng = np.random.default_rng(21)
    mass, gravity, a0, a1 = 0.9, 9.81, 4.0, 4.0
    e3 = np.array([0.0, 0.0, 1.0])
    checked = 0
    for _ in range(40):
        scenario, positions = random_scene(rng, spheres=4, robots=3, budget=800)
        k = positions.shape[0]
        velocities = jnp.asarray(rng.normal(size=(k, 3)) * np.array([1, 1, 0]))
        owners = jnp.concatenate([velocities, jnp.zeros((1, 3))])
        rows = cb.multi_rows(0, positions[0], positions, jnp.ones(k, bool), scenario, 0.1, 0.1, 4, "plane",
                             surface=surface)
        valid = np.asarray(rows.valid)
        normals, offsets = barrier_lib.force_cbf_rows(rows, velocities[0], owners, mass, gravity, a0, a1,
                                                      braking_split=True)
        if np.all(np.asarray(rows.value)[valid] >= 0):
            checked += 1
            braking = mass * (-a1 * np.asarray(velocities[0]) + gravity * e3)
            slack = (np.asarray(normals) @ braking + np.asarray(offsets))[valid]
            assert np.all(slack >= -1e-9 * (1 + np.abs(np.asarray(offsets)[valid])))
    assert checked > 10
    # (2): two robots alone, on each other's bodies
    scenario = make_scenario([[0.0, 0.0], [0.5, 0.1]], [[1.0, 0.0], [-1.0, 0.0]], [], 0.25, dtype=jnp.float64)
    for _ in range(20):
        positions = jnp.asarray(np.concatenate([rng.uniform(-0.5, 0.5, (2, 2)), np.zeros((2, 1))], axis=1))
        velocities = jnp.asarray(rng.normal(size=(2, 3)) * np.array([1, 1, 0]))
        owners = jnp.concatenate([velocities, jnp.zeros((1, 3))])
        accelerations = rng.normal(size=(2, 3)) * np.array([1, 1, 0])
        total = {}
        for split in ("reciprocal", "braking_split"):
            total[split] = 0.0
            for i in (0, 1):
                rows = cb.multi_rows(i, positions[i], positions, jnp.ones(2, bool), scenario, 0.1, 0.1, 2, "plane",
                                     surface="body")
                n, b = barrier_lib.force_cbf_rows(rows, velocities[i], owners, mass, gravity, a0, a1,
                                                  reciprocal=split == "reciprocal",
                                                  braking_split=split == "braking_split")
                force = mass * (accelerations[i] + gravity * e3)
                total[split] += float(np.asarray(n)[0] @ force + np.asarray(b)[0])
        dp, dv = np.asarray(positions[0] - positions[1]), np.asarray(velocities[0] - velocities[1])
        pair = (2 * dp @ (accelerations[0] - accelerations[1]) + 2 * dv @ dv + a1 * 2 * dp @ dv
                + a0 * (dp @ dp - 0.2**2))
        np.testing.assert_allclose(total["reciprocal"], pair, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(total["braking_split"], pair, rtol=1e-10, atol=1e-10)


def test_a_squeezed_robot_falls_back_on_the_braking_split():
    """A robot between two neighbours closing from opposite sides: the half split's two rows ask for
    acceleration both ways (the QP is infeasible), the braking split's are met (cbf.infeasible=braking_split)."""
    from lpjax.solvers.active_set import solve_active_set_qp as solve

    mass, gravity, a0, a1 = 0.92, 9.81, 4.0, 4.0
    scenario = make_scenario([[0.0, 0.0], [0.3, 0.0], [-0.3, 0.0]], [[0.0, 1.0], [-1.0, 0.0], [1.0, 0.0]], [], 0.25,
                             dtype=jnp.float64)
    positions = jnp.asarray([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [-0.3, 0.0, 0.0]])
    velocities = jnp.asarray([[0.0, 0.0, 0.0], [-0.8, 0.0, 0.0], [0.8, 0.0, 0.0]])
    owners = jnp.concatenate([velocities, jnp.zeros((1, 3))])
    rows = cb.multi_rows(0, positions[0], positions, jnp.ones(3, bool), scenario, 0.12, 0.1, 2, "plane",
                         surface="body")
    assert np.all(np.asarray(rows.value) > 0)
    nominal = jnp.asarray([0.0, 0.3, mass * gravity])
    half = solve(nominal, *barrier_lib.force_cbf_rows(rows, velocities[0], owners, mass, gravity, a0, a1,
                                                      reciprocal=True))
    split = solve(nominal, *barrier_lib.force_cbf_rows(rows, velocities[0], owners, mass, gravity, a0, a1,
                                                       braking_split=True))
    assert not bool(half.feasible)
    assert bool(split.feasible)
