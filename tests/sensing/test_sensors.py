"""The sensors (lpjax.sensing.sensors, lpjax.sensing.raycast, lpjax.barriers.sensed): ray casts against independent
references (closed-form distances, sphere tracing), occlusion, range and field of view, the noise and
dropout statistics, the delay's history, the barriers on a sensed cloud against the reference soft-min
and a brute-force per-obstacle search, short rollouts, one compile for the dynamic keys, one-line errors."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from lpjax.engine import batching
from lpjax.barriers import composite as composite_barrier
from lpjax.sensing import perception
from lpjax.sensing import raycast
from lpjax.config import schema
from lpjax.barriers import sensed as sensed_barrier
from lpjax.sensing import sensors
from lpjax import sweep  # the package: the command (main) and the sweep's work (execute, ...)
from lpjax.sensing.cloud import PointCloud

F64 = jnp.float64


def _params(noise=0.0, dropout=0.0, range_=math.inf, dtype=F64):
    # the ray sensor's own parameters (robot_radius is perception's, passed to sense() apart)
    return sensors.SensorParams(robot_radius=jnp.asarray(0.1, dtype), range=jnp.asarray(range_, dtype),
                                noise=jnp.asarray(noise, dtype), dropout=jnp.asarray(dropout, dtype))


def _sense(config, origin, positions, static_centers, static_radii, params=None, key=0, velocity=(0.0, 0.0, 0.0),
           goal=(1.0, 0.0, 0.0), robot=0, present=None):
    positions = jnp.asarray(positions, F64)
    present = jnp.ones(positions.shape[0], bool) if present is None else jnp.asarray(present)
    return sensors.sense(config, jnp.asarray(robot), jnp.asarray(origin, F64), jnp.asarray(velocity, F64),
                         jnp.asarray(goal, F64), positions, present, jnp.asarray(static_centers, F64).reshape(-1, 3),
                         jnp.asarray(static_radii, F64), jnp.asarray(0.1, F64), params or _params(),
                         jax.random.key(key))


def _sphere_trace(origin, directions, centers, radii, t_max=50.0, iterations=4000, tol=1e-13):
    """Independent reference: march each ray by the scene's signed distance until it touches a surface."""
    t = np.zeros(len(directions))
    done = np.zeros(len(directions), bool)
    for _ in range(iterations):
        points = origin + t[:, None] * directions
        sdf = np.min(np.linalg.norm(points[:, None, :] - centers[None], axis=-1) - radii[None], axis=1)
        done |= sdf < tol
        t = np.where(done | (t > t_max), t, t + sdf)
    return np.where(done, t, np.inf), done


def test_ray_distances_equal_analytic_sphere_distances():
    """Beams at each centre hit at |c - o| - r; random beams agree with sphere tracing; hits lie on the sphere."""
    rng = np.random.default_rng(0)
    centers = np.array([[2.0, 0.3, 0.0], [-1.5, 1.0, 0.4], [0.2, -2.5, -0.3], [3.0, 3.0, 0.0]])
    radii = np.array([0.4, 0.3, 0.6, 0.5])
    origin = np.array([0.1, -0.2, 0.05])
    toward = (centers - origin) / np.linalg.norm(centers - origin, axis=1, keepdims=True)
    hits = raycast.first_hits(jnp.asarray(origin), jnp.asarray(toward), jnp.asarray(centers), jnp.asarray(radii),
                              jnp.ones(4, bool))
    np.testing.assert_allclose(hits.distance, np.linalg.norm(centers - origin, axis=1) - radii, rtol=0, atol=1e-12)
    assert hits.sphere.tolist() == [0, 1, 2, 3]
    # random beams aimed at random points inside random spheres (no grazing rays), plus random ones
    target = centers[rng.integers(0, 4, 200)] + 0.5 * radii.min() * rng.uniform(-1, 1, (200, 3)) / math.sqrt(3)
    directions = np.concatenate([target - origin, rng.normal(size=(200, 3))])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    hits = raycast.first_hits(jnp.asarray(origin), jnp.asarray(directions), jnp.asarray(centers), jnp.asarray(radii),
                              jnp.ones(4, bool))
    traced, converged = _sphere_trace(origin, directions, centers, radii)
    assert converged[:200].all() and np.isfinite(hits.distance[:200]).all()
    agree = converged | ~np.isfinite(np.asarray(hits.distance))  # a grazing random ray may not converge
    assert agree.mean() > 0.95
    np.testing.assert_allclose(np.asarray(hits.distance)[agree & converged], traced[agree & converged], atol=1e-9)
    hit = np.isfinite(np.asarray(hits.distance))
    points = origin + np.asarray(hits.distance)[hit, None] * directions[hit]
    on = np.linalg.norm(points - centers[np.asarray(hits.sphere)[hit]], axis=1)
    np.testing.assert_allclose(on, radii[np.asarray(hits.sphere)[hit]], atol=1e-12)


def test_lidar_points_lie_on_the_spheres_and_name_their_obstacle():
    config = sensors.SensorConfig(model="lidar", horizontal_beams=720)
    static = np.array([[1.0, 0.0, 0.0], [0.0, -1.5, 0.0]])
    robots = np.array([[0.0, 0.0, 0.0], [-1.0, 0.5, 0.0]])  # robot 0 senses; robot 1 is an obstacle
    cloud = _sense(config, robots[0], robots, static, np.array([0.25, 0.4]))
    valid = np.asarray(cloud.mask)
    labels = np.asarray(cloud.obstacle)[valid]
    assert set(labels.tolist()) == {1, 2, 3}  # robot 1, static spheres 0 and 1 (k + s); never itself
    centers = np.concatenate([robots, static])
    radii = np.array([0.1, 0.1, 0.25, 0.4])
    np.testing.assert_allclose(np.linalg.norm(np.asarray(cloud.points)[valid] - centers[labels], axis=1),
                               radii[labels], atol=1e-12)
    # beam 0 points along +x at the first static sphere: the hit is (1 - 0.25, 0, 0)
    np.testing.assert_allclose(cloud.points[0], [0.75, 0.0, 0.0], atol=1e-12)
    assert sensors.owners(cloud.obstacle, 2)[0] == 2 and sensors.owners(jnp.asarray(1), 2) == 1


def test_occluded_sphere_is_absent():
    """A sphere entirely behind another (angular radius 5.7 deg inside 17.5 deg) returns no point; moved
    aside it does. The same for a robot hidden behind a static sphere."""
    config = sensors.SensorConfig(model="lidar", horizontal_beams=360, channels=9, vertical_fov=40.0)
    static = np.array([[1.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    cloud = _sense(config, [0, 0, 0], [[0.0, 0.0, 0.0]], static, np.array([0.3, 0.3]))
    labels = set(np.asarray(cloud.obstacle)[np.asarray(cloud.mask)].tolist())
    assert labels == {1}  # static sphere 0 (k + 0 = 1) only
    moved = _sense(config, [0, 0, 0], [[0.0, 0.0, 0.0]], np.array([[1.0, 0.0, 0.0], [0.0, 3.0, 0.0]]),
                   np.array([0.3, 0.3]))
    assert set(np.asarray(moved.obstacle)[np.asarray(moved.mask)].tolist()) == {1, 2}
    hidden = _sense(config, [0, 0, 0], [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]], static[:1], np.array([0.3]))
    assert 1 not in set(np.asarray(hidden.obstacle)[np.asarray(hidden.mask)].tolist())
    absent = _sense(config, [0, 0, 0], [[0.0, 0.0, 0.0], [0.0, 2.0, 0.0]], static[:1], np.array([0.3]),
                    present=[True, False])  # an arrived robot is not seen
    assert 1 not in set(np.asarray(absent.obstacle)[np.asarray(absent.mask)].tolist())


def test_range_limit_and_field_of_view():
    lidar = sensors.SensorConfig(model="lidar", horizontal_beams=360)
    static = np.array([[1.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    near_only = _sense(lidar, [0, 0, 0], [[0.0, 0.0, 0.0]], static, np.array([0.25, 0.25]), _params(range_=2.0))
    valid = np.asarray(near_only.mask)
    assert set(np.asarray(near_only.obstacle)[valid].tolist()) == {1}
    assert np.linalg.norm(np.asarray(near_only.points)[valid], axis=1).max() <= 2.0
    everything = _sense(lidar, [0, 0, 0], [[0.0, 0.0, 0.0]], static, np.array([0.25, 0.25]))
    assert set(np.asarray(everything.obstacle)[np.asarray(everything.mask)].tolist()) == {1, 2}
    # a camera along +x (90 deg field of view, the axis from the velocity) sees ahead, not to its left
    camera = sensors.SensorConfig(model="depth_camera", width=32, height=8, fov=90.0)
    ahead_left = np.array([[2.0, 0.5, 0.0], [0.0, 2.0, 0.0]])
    seen = _sense(camera, [0, 0, 0], [[0.0, 0.0, 0.0]], ahead_left, np.array([0.25, 0.25]), velocity=(1.0, 0, 0),
                  goal=(0.0, 5.0, 0.0))
    valid = np.asarray(seen.mask)
    assert set(np.asarray(seen.obstacle)[valid].tolist()) == {1}
    points = np.asarray(seen.points)[valid]
    assert np.all(np.abs(np.arctan2(points[:, 1], points[:, 0])) <= math.radians(45.0) + 1e-12)
    # depth (along the axis) is what the range limit bounds: 1.74 m ahead passes a 1.8 m limit
    limited = _sense(camera, [0, 0, 0], [[0.0, 0.0, 0.0]], ahead_left, np.array([0.25, 0.25]), _params(range_=1.8),
                     velocity=(1.0, 0, 0))
    assert np.asarray(limited.points)[np.asarray(limited.mask)][:, 0].max() <= 1.8 + 1e-12
    assert np.asarray(limited.mask).any()
    # at rest the camera looks toward the goal: (0, 5) puts the second sphere ahead
    still = _sense(camera, [0, 0, 0], [[0.0, 0.0, 0.0]], ahead_left, np.array([0.25, 0.25]), goal=(0.0, 5.0, 0.0))
    assert set(np.asarray(still.obstacle)[np.asarray(still.mask)].tolist()) == {2}


def test_camera_rays_are_unit_and_depth_is_along_the_axis():
    pixels = jnp.asarray(raycast.camera_pixels(8, 4, math.radians(60.0)))
    directions, cosine = raycast.camera_directions(jnp.asarray([0.0, 2.0, 0.0]), pixels)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(directions[:, 1], cosine, atol=1e-12)  # the axis is +y
    half = math.atan(math.tan(math.radians(30.0)) * 7 / 8)  # outermost pixel centre
    assert abs(np.degrees(np.max(np.abs(np.arctan2(directions[:, 0], directions[:, 1]))))
               - math.degrees(half)) < 1e-9


def _inside_sphere_readings(params, keys=50):
    """Readings from inside a sphere of radius 5: every beam returns the inner wall at range 5."""
    config = sensors.SensorConfig(model="lidar", horizontal_beams=360)
    clouds = [_sense(config, [0, 0, 0], [[0.0, 0.0, 0.0]], np.zeros((1, 3)), np.array([5.0]), params, key=key)
              for key in range(keys)]
    mask = np.concatenate([np.asarray(c.mask) for c in clouds])
    ranges = np.concatenate([np.linalg.norm(np.asarray(c.points), axis=1) for c in clouds])
    return mask, ranges


def test_dropout_fraction_matches_its_setting():
    """n = 18,000 beams: the dropped fraction is within 5 standard errors sqrt(p (1 - p) / n) of p."""
    for p in (0.0, 0.3, 1.0):
        mask, _ = _inside_sphere_readings(_params(dropout=p))
        n = mask.size
        tolerance = 5.0 * math.sqrt(p * (1 - p) / n)
        assert abs((~mask).mean() - p) <= tolerance, (p, (~mask).mean())


def test_noise_mean_and_std_match_their_setting():
    """n = 18,000 ranges of a wall at 5 m: mean error within 5 sigma / sqrt(n), sample std within
    5 sigma / sqrt(2 n) of sigma; no noise: exactly 5."""
    sigma = 0.02
    mask, ranges = _inside_sphere_readings(_params(noise=sigma))
    errors = ranges[mask] - 5.0
    n = errors.size
    assert n == mask.size  # no return pushed below 0 at 5 m
    assert abs(errors.mean()) <= 5 * sigma / math.sqrt(n)
    assert abs(errors.std(ddof=1) - sigma) <= 5 * sigma / math.sqrt(2 * n)
    _, exact = _inside_sphere_readings(_params(), keys=1)
    np.testing.assert_allclose(exact, 5.0, atol=1e-12)


def test_keys_are_per_run_step_and_robot():
    keys = [sensors.sensor_key(jnp.uint32(s), jnp.int32(t), jnp.int32(i)) for s in (1, 2) for t in (0, 1)
            for i in (0, 1)]
    draws = {float(jax.random.normal(k)) for k in keys}
    assert len(draws) == 8
    same = sensors.sensor_key(jnp.uint32(1), jnp.int32(1), jnp.int32(0))
    assert float(jax.random.normal(same)) == float(jax.random.normal(keys[2]))


def test_delay_history_gives_the_positions_d_steps_old():
    k, d, steps = 3, 4, 11
    track = jnp.arange(steps + 1, dtype=F64)[:, None, None] * jnp.ones((1, k, 3), F64)  # start of step t: t
    carry = sensors.initial_carry(track[0], 7, sensors.SensorConfig(delay=d))
    for t in range(steps):
        seen = sensors.delayed_positions(carry)
        np.testing.assert_array_equal(seen, track[max(t - d, 0)])
        carry = sensors.advance_carry(carry, track[t])


def test_delay_in_a_rollout_sees_the_recorded_positions():
    """With sensor.delay=d the carry's history after T steps holds the starts of steps T-d..T-1, and
    the exact sensor then perceives the others there while the metrics score the true scene."""
    from lpjax.sim import from_config as config_lib
    from lpjax.sim import rollout

    with initialize_config_module("lpjax.conf", version_base=None):
        cfg = compose("config", overrides=["scenario=intersection", "sensor.delay=3", "sim.steps=12"])
    scenario = config_lib.scenario_from_config(cfg)
    params = config_lib.sim_params_from_config(cfg)
    sim = config_lib.sim_config_from_config(cfg, record=True)
    step = jax.jit(lambda c: rollout.control_step(c, scenario, params, sim))
    carry = rollout.initial_carry(scenario.starts, sim, 5)
    starts = []
    for _ in range(sim.sim.steps):
        starts.append(np.asarray(carry.states.position))
        carry, _ = step(carry)
    np.testing.assert_array_equal(carry.sensor.history, np.stack(starts[-3:]))
    delayed = jnp.asarray(starts[-3])
    sensing = perception.Sensing(delayed, None, carry.states.velocity[0], scenario.goals[0])
    seen = perception.sense_and_perceive(sim.sensor, params.sensor, sensing, 0, carry.states.position[0],
                                         carry.states.position, jnp.ones(2, bool), scenario, params.cbf.delta,
                                         params.sensor.robot_radius)
    at_delayed = perception.perceive(0, carry.states.position[0], delayed, jnp.ones(2, bool), scenario,
                                     params.cbf.delta, params.sensor.robot_radius)
    now = perception.perceive(0, carry.states.position[0], carry.states.position, jnp.ones(2, bool), scenario,
                              params.cbf.delta, params.sensor.robot_radius)
    np.testing.assert_array_equal(seen.barrier.value, at_delayed.barrier.value)
    np.testing.assert_array_equal(seen.scored_value, now.barrier.value)


def _scene_cloud(horizontal=720, channels=5):
    config = sensors.SensorConfig(model="lidar", horizontal_beams=horizontal, channels=channels, vertical_fov=30.0)
    positions = np.array([[0.0, 0.0, 0.0], [0.35, 0.2, 0.0]])
    static = np.array([[-0.3, 0.25, 0.0], [0.1, -0.4, 0.0], [2.0, 0.0, 0.0]])
    return _sense(config, positions[0], positions, static, np.array([0.2, 0.2, 0.3])), 2, 5


def test_multi_rows_are_the_nearest_point_of_each_nearest_obstacle():
    """Against a brute force: for each obstacle label the nearest of its returns, the m smallest kept."""
    cloud, k, labels = _scene_cloud()
    q = jnp.asarray([0.01, 0.02, 0.0])
    d2 = np.sum((np.asarray(cloud.points) - np.asarray(q)) ** 2, axis=1)
    per_label = {}
    for slot in np.flatnonzero(np.asarray(cloud.mask)):
        label = int(cloud.obstacle[slot])
        if label not in per_label or d2[slot] < per_label[label]:
            per_label[label] = d2[slot]
    expected = sorted(per_label.items(), key=lambda item: item[1])[:3]
    d2j = jnp.where(cloud.mask, jnp.asarray(d2), 1e10)
    rows = sensed_barrier.multi_rows(q, cloud, d2j, k, labels, jnp.asarray(0.1), 3, "plane")
    np.testing.assert_allclose(rows.value, [v - 0.01 for _, v in expected], rtol=1e-12)
    owners = [min(label, k) for label, _ in expected]
    np.testing.assert_array_equal(np.argmax(np.abs(rows.owner_gradient).sum(-1), axis=1), owners)
    assert rows.valid.all()
    five = sensed_barrier.multi_rows(q, cloud, d2j, k, labels, jnp.asarray(0.1), 4, "plane")
    assert five.valid.tolist() == [True, True, True, True]  # four of the five labels are seen


def test_softmin_rows_equal_the_reference_softmin_over_the_cloud():
    """The exact-curvature row equals composite_barrier.softmin_barrier (no pruning) on the same
    points; the owner parts sum to the gradient."""
    cloud, k, labels = _scene_cloud()
    q = jnp.asarray([0.01, 0.02, 0.0])
    kappa = jnp.asarray(500.0)
    d2 = jnp.where(cloud.mask, jnp.sum((cloud.points - q) ** 2, axis=1), 1e10)
    rows = sensed_barrier.softmin_rows(q, cloud, d2, k, labels, jnp.asarray(0.1), kappa, "exact")
    reference = composite_barrier.softmin_barrier(q, PointCloud(cloud.points, cloud.mask), jnp.asarray(0.1), kappa)
    np.testing.assert_allclose(rows.value[0], reference.value, rtol=1e-10)
    np.testing.assert_allclose(rows.gradient[0], reference.gradient, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(rows.hessian[0], reference.hessian, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(rows.owner_gradient[0].sum(0), rows.gradient[0], atol=1e-12)
    # the robot's own share is from robot 1's returns only
    robot_points = np.asarray(cloud.obstacle) == 1
    w = np.exp(-500.0 * (np.asarray(d2) - np.asarray(d2).min())) * np.asarray(cloud.mask)
    share = (w[robot_points, None] * 2 * (np.asarray(q) - np.asarray(cloud.points)[robot_points])).sum(0) / w.sum()
    np.testing.assert_allclose(rows.owner_gradient[0, 1], share, rtol=1e-9, atol=1e-12)


def test_nearest_row_names_the_owner():
    cloud, k, labels = _scene_cloud()
    q = jnp.asarray([0.2, 0.12, 0.0])  # nearest to robot 1 at (0.35, 0.2)
    info, rows = perception.perceive_sensed(0, q, cloud, k, labels, jnp.asarray(0.1),
                                            perception.PerceptionSettings(neighbor_motion="velocity"))
    d2 = np.where(np.asarray(cloud.mask), np.sum((np.asarray(cloud.points) - np.asarray(q)) ** 2, axis=1), np.inf)
    np.testing.assert_allclose(info.value, d2.min() - 0.01, rtol=1e-12)
    assert int(cloud.obstacle[np.argmin(d2)]) == 1
    assert float(jnp.abs(rows.owner_gradient[0, 1]).sum()) > 0 and float(jnp.abs(rows.owner_gradient[0, 2]).sum()) == 0
    fit, _ = perception.perceive_sensed(0, q, cloud, k, labels, jnp.asarray(0.1),
                                         perception.PerceptionSettings(derivatives="quadratic_fit"))
    assert fit.value == info.value and np.all(np.isfinite(fit.hessian))


def _rows(overrides):
    """The runs' rows, written to a directory of their own (the default outputs/<date>/<time> is
    shared by two sweeps started in the same second, e.g. on two pytest workers)."""
    import tempfile

    with jax.enable_x64(False), tempfile.TemporaryDirectory() as directory:
        return sweep.execute(sweep.expand_overrides(overrides)[1], output_dir=directory, quiet=True)["runs"]


def _finite_and_running(runs):
    assert (runs.status != "numerical_failure").all() and (runs.steps_run > 0).all()
    assert np.isfinite(runs.min_obstacle_clearance).all() and np.isfinite(runs.min_robot_distance).all()


def test_lidar_rollouts_share_one_compile_and_draws_do_not_depend_on_the_batch():
    """LivePoint through the doorway on a noisy, lossy, range-limited lidar: sensor.noise=0,0.02 is one
    program; the noise=0.02 runs alone (other lanes, another batch, the same program) give the same rows."""
    base = ["scenario=doorway", "sensor=lidar", "sensor.dropout=0.1", "sensor.range=3", "sim.steps=60",
            "mc.init_noise=0.05", "mc.chunk=4"]
    batching.simulate_chunk.clear_cache()  # a program another test traced in this process would be reused
    traces = batching.TRACE_COUNT["rollout"]
    swept = _rows([*base, "sensor.noise=0,0.02", "mc.runs=2"])  # chunks: p0 r0-2 + p1 r0, then p1 r1-2
    assert batching.TRACE_COUNT["rollout"] == traces + 1 and len(swept) == 6
    alone = _rows([*base, "sensor.noise=0.02", "mc.runs=2"])  # p r0-2 in one chunk: other lanes
    assert batching.TRACE_COUNT["rollout"] == traces + 1
    _finite_and_running(swept)
    columns = ["status", "min_robot_distance", "min_obstacle_clearance", "h_negative_steps", "steps_run"]
    noisy = swept[swept["sensor.noise"] == 0.02][columns].reset_index(drop=True)
    assert noisy.equals(alone[columns].reset_index(drop=True))
    quiet = swept[swept["sensor.noise"] == 0][columns].reset_index(drop=True)
    assert not quiet.min_robot_distance.equals(noisy.min_robot_distance)  # the noise is drawn and acts


def test_depth_camera_rollout_with_a_delay_and_the_quadratic_fit_runs():
    runs = _rows(["scenario=doorway", "sensor=depth_camera", "sensor.delay=2", "fidelity=reference", "sim.steps=60",
                  "mc.runs=1", "mc.chunk=2"])
    assert len(runs) == 2
    _finite_and_running(runs)


@pytest.mark.slow
def test_lidar_rollout_with_multi_rows_and_neighbor_motion_runs():
    """The forest on a lidar with cbf.barrier=multi and the neighbours' motion (rows unit-tested above)."""
    runs = _rows(["scenario=forest", "sensor=lidar", "cbf.barrier=multi", "cbf.neighbor_motion=velocity",
                  "sim.steps=60", "mc.runs=1", "mc.chunk=2"])
    _finite_and_running(runs)


@pytest.mark.parametrize("choice", ["sensor=exact", "sensor=lidar", "sensor=depth_camera"])
def test_sensor_presets_are_schema_keys_and_validate(choice):
    with initialize_config_module("lpjax.conf", version_base=None):
        cfg = compose("config", overrides=[choice])
    schema.validate(cfg)
    assert cfg.sensor.name == cfg.sensor.model == choice.split("=")[1]
    assert set(OmegaConf.to_container(cfg.sensor)) == {k.split(".")[1] for k in schema.KEYS if k.startswith("sensor.")}
