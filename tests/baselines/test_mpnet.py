"""MPNet baseline: expert data, training, planning with the committed weights, path reference.

Every path is judged by :func:`segment_hits_disc`, an exact check written independently of the
package's (roots of |a + t (b - a) - c|^2 = R^2 on [0, 1] instead of a clamped projection); the
rollout's padded plans also by dense sampling against the composed scenario's 3-D spheres.
"""

import itertools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import compose_config

from lpjax.baselines.mpnet import networks
from lpjax.baselines.mpnet import planner as planner_module
from lpjax.baselines.mpnet.data import expert_data, make_maps_and_problems, training_pairs
from lpjax.baselines.mpnet.maps import (
    CLOUD_POINTS,
    MAX_DISCS,
    ROBOT_RADIUS,
    WORKSPACE_LOWER,
    WORKSPACE_UPPER,
    boundary_cloud,
    generate_map,
    make_map,
    map_rng,
    scenario_map,
)
from lpjax.baselines.mpnet.planner import PlannerConfig, default_weights_path, load_weights, plan, plan_for_robot
from lpjax.baselines.mpnet.reference import pad_path, path_velocity_reference
from lpjax.baselines.mpnet.rrt_star import RRTStarConfig, lazy_states_contraction
from lpjax.baselines.mpnet.run_plans import disc_map_from_spheres, plan_runs, start_positions
from lpjax.baselines.mpnet.train import main as train_main
from lpjax.baselines.mpnet.train import train_autoencoder, train_planner
from lpjax.sim.from_config import scenario_from_config
from lpjax.scenarios.scene import obstacle_spheres, run_seed


def segment_hits_disc(a, b, center, radius) -> bool:
    """Exact: does the open disc (center, radius) meet the closed segment [a, b]?"""
    a, b, center = (np.asarray(v, np.float64) for v in (a, b, center))
    if np.sum((a - center) ** 2) < radius**2 or np.sum((b - center) ** 2) < radius**2:
        return True
    d = b - a
    qa = d @ d
    if qa == 0:
        return False
    qb = 2 * d @ (a - center)
    qc = (a - center) @ (a - center) - radius**2
    disc = qb * qb - 4 * qa * qc
    if disc <= 0:
        return False
    root = np.sqrt(disc)
    t1, t2 = (-qb - root) / (2 * qa), (-qb + root) / (2 * qa)
    return t1 < 1 and t2 > 0  # both ends are outside, so the chord lies inside [0, 1] or misses


def path_collides(path, disc_map, robot_radius=ROBOT_RADIUS) -> bool:
    for center, radius in zip(disc_map.centers[disc_map.mask], disc_map.radii[disc_map.mask]):
        for a, b in zip(path[:-1], path[1:]):
            if segment_hits_disc(a, b, center, radius + robot_radius):
                return True
    return bool(np.any(path < WORKSPACE_LOWER) or np.any(path > WORKSPACE_UPPER))


def test_independent_check_agrees_on_known_cases():
    assert segment_hits_disc([-1, 0.1], [1, 0.1], [0, 0], 0.35)
    assert not segment_hits_disc([-1, 0.4], [1, 0.4], [0, 0], 0.35)
    assert not segment_hits_disc([0.5, 0], [1, 0], [0, 0], 0.35)  # disc behind the segment
    assert segment_hits_disc([0.3, 0], [1, 0], [0, 0], 0.35)  # starts inside


@pytest.fixture(scope="module")
def small_expert():
    return expert_data(seed=3, maps=6, paths_per_map=2, config=RRTStarConfig(iterations=400))


def test_maps_and_clouds_are_seeded_and_fixed_size():
    first = generate_map(map_rng(5, 7))
    again = generate_map(map_rng(5, 7))
    np.testing.assert_array_equal(first.centers, again.centers)
    cloud = boundary_cloud(first)
    assert cloud.shape == (CLOUD_POINTS, 2) and first.centers.shape == (MAX_DISCS, 2)
    # every cloud point lies on the boundary of one of the discs
    real_centers, real_radii = first.centers[first.mask], first.radii[first.mask]
    gaps = np.abs(np.linalg.norm(cloud[:, None] - real_centers[None], axis=-1) - real_radii[None])
    assert np.all(gaps.min(axis=1) < 1e-9)
    # the cloud does not depend on the order the discs are listed in
    shuffled = make_map(real_centers[::-1], real_radii[::-1])
    np.testing.assert_array_equal(boundary_cloud(shuffled), cloud)


def test_rrt_star_expert_paths_are_collision_free(small_expert):
    assert len(small_expert.paths) >= small_expert.attempted // 2, "RRT* solved fewer than half its problems"
    for map_index, path in small_expert.paths:
        assert not path_collides(path, small_expert.maps[map_index])
        assert np.all(np.linalg.norm(np.diff(path, axis=0), axis=1) <= 0.5 + 1e-9)


def test_short_training_lowers_both_losses(small_expert):
    more = np.stack([boundary_cloud(generate_map(map_rng(4, i))) for i in range(34)])
    clouds = np.concatenate([small_expert.clouds, more])
    autoencoder, encoder_history = train_autoencoder(
        clouds, epochs=4, batch=20, learning_rate=1e-3, key=jax.random.key(0)
    )
    assert encoder_history[-1] < 0.8 * encoder_history[0]
    latents = networks.encode(autoencoder["encoder"], jnp.asarray(small_expert.clouds, jnp.float32))
    pairs = training_pairs(small_expert.paths)
    _, planner_history = train_planner(latents, *pairs, epochs=3, batch=64, learning_rate=1e-3, key=jax.random.key(1))
    assert planner_history[-1] < 0.8 * planner_history[0]


def test_lazy_states_contraction_removes_only_redundant_states():
    empty = make_map(np.zeros((0, 2)), 0.25)
    straight = np.stack([np.linspace(0, 2, 9), np.zeros(9)], axis=1)
    np.testing.assert_array_equal(lazy_states_contraction(straight, np.zeros((0, 2)), np.zeros(0)), straight[[0, -1]])
    wall = make_map([[1.0, 0.0]], 0.25)
    detour = np.array([[0.0, 0.0], [0.5, 0.5], [1.0, 0.6], [1.5, 0.5], [2.0, 0.0]])
    contracted = lazy_states_contraction(detour, wall.centers[wall.mask], wall.radii[wall.mask] + ROBOT_RADIUS)
    assert not path_collides(contracted, wall) and 2 < contracted.shape[0] < detour.shape[0]
    assert empty.mask.sum() == 0


@pytest.fixture(scope="module")
def weights():
    return load_weights()


def test_committed_weights_are_small_npz_with_their_command():
    path = default_weights_path()
    assert path.stat().st_size < 2_000_000
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["command"].startswith("python -m lpjax.baselines.mpnet.train")
    assert meta["planner_mse_per_epoch"][-1] < meta["planner_mse_per_epoch"][0]
    with np.load(path, allow_pickle=False) as arrays:
        assert all(np.all(np.isfinite(arrays[k])) for k in arrays.files)


# Measured with the committed weights: 176 of 200 held-out problems (seed 1) planned, 15 of the
# first 20, which this test replays (seeded, deterministic); the bound is well under that.
HELD_OUT_PROBLEMS = 20
HELD_OUT_MIN_SUCCESS = 12


def test_planner_on_held_out_maps_returns_only_free_paths(weights):
    disc_maps, problems = make_maps_and_problems(seed=1, maps=HELD_OUT_PROBLEMS, problems_per_map=1)
    successes = 0
    for i, problem in enumerate(problems):
        disc_map = disc_maps[problem.map_index]
        result = plan(weights, disc_map, problem.start, problem.goal, jax.random.key(i))
        if result.success:
            successes += 1
            np.testing.assert_array_equal(result.path[0], problem.start)
            np.testing.assert_array_equal(result.path[-1], problem.goal)
            assert not path_collides(result.path, disc_map)
        else:
            assert result.path is None and result.reason
    assert successes >= HELD_OUT_MIN_SUCCESS


# Measured: doorway 40 of 40 (20 seeds x 2 robots), intersection 40 of 40; 3 seeds per robot here.
SCENARIO_MIN_SUCCESS = {"doorway": 4, "intersection": 5}


@pytest.mark.parametrize("name", ["doorway", "intersection"])
def test_planner_on_scenarios_one_robot_other_static(weights, name):
    static_map, starts, goals = scenario_map(name)
    successes = 0
    for robot in range(2):
        other = np.delete(starts, robot, axis=0)
        for trial in range(3):
            result = plan_for_robot(weights, static_map, starts[robot], goals[robot], other, jax.random.key(trial))
            if result.success:
                successes += 1
                assert not path_collides(result.path, static_map)
                # the other robot, a disc of radius 0.1 m, is kept at 0.2 m
                assert not path_collides(result.path, make_map(other, ROBOT_RADIUS))
            else:
                assert result.path is None
    assert successes >= SCENARIO_MIN_SUCCESS[name]


def test_failure_is_reported_not_hidden(weights):
    ring_angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = make_map(np.stack([np.cos(ring_angles), np.sin(ring_angles)], axis=1) * 0.6 + 1.0, 0.25)
    result = plan(weights, ring, [1.0, 1.0], [3.0, 3.0], jax.random.key(0), PlannerConfig(replan_rounds=2))
    assert not result.success and result.path is None and "replanning" in result.reason
    inside = plan(weights, ring, [1.6, 1.0], [3.0, 3.0], jax.random.key(0))
    assert not inside.success and "start" in inside.reason


def test_path_reference_pure_pursuit():
    states, mask = pad_path(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]), max_states=6)
    reference = path_velocity_reference
    # on the first segment, far from the goal: full speed along the path
    v = reference(jnp.array([0.5, 0.0]), states, mask, 1.0, 0.5, 0.3)
    np.testing.assert_allclose(v, [1.0, 0.0], atol=1e-12)
    # before the corner the carrot is on the second segment: lookahead 0.3 from (1.9, 0) -> (2, 0.2)
    v = reference(jnp.array([1.9, 0.0]), states, mask, 1.0, 0.5, 0.3)
    np.testing.assert_allclose(v, np.array([0.1, 0.2]) / np.hypot(0.1, 0.2), atol=1e-12)
    # off the path, the reference points back to the carrot
    v = reference(jnp.array([1.0, -0.4]), states, mask, 1.0, 0.5, 0.3)
    np.testing.assert_allclose(v, np.array([0.3, 0.4]) / 0.5, atol=1e-12)
    # tapering to zero at the goal, and a batch of robots vmaps
    np.testing.assert_allclose(reference(jnp.array([2.0, 2.0]), states, mask, 1.0, 0.5, 0.3), [0.0, 0.0], atol=1e-12)
    v = reference(jnp.array([2.0, 1.8]), states, mask, 1.0, 0.5, 0.3)
    np.testing.assert_allclose(v, [0.0, 0.4], atol=1e-12)
    batch = jax.jit(jax.vmap(path_velocity_reference, in_axes=(0, None, None, None, None, None)))
    positions = jnp.array([[0.5, 0.0], [1.9, 0.0], [1.0, -0.4], [2.0, 1.8]])
    np.testing.assert_allclose(
        batch(positions, states, mask, 1.0, 0.5, 0.3),
        [[1.0, 0.0], np.array([0.1, 0.2]) / np.hypot(0.1, 0.2), [0.6, 0.8], [0.0, 0.4]],
        atol=1e-12,
    )
    states3, mask3 = pad_path(np.array([[0.0, 0.0], [1.0, 0.0]]), 3, dimension=3, altitude=1.0)
    v = reference(jnp.array([0.0, 0.0, 1.0]), states3, mask3, 1.0, 0.5, 0.3)
    np.testing.assert_allclose(v, [1.0, 0.0, 0.0], atol=1e-12)


def test_train_rejects_bad_input(tmp_path, capsys):
    out = tmp_path / "w.npz"
    with pytest.raises(SystemExit) as exit_info:
        train_main(["--maps", "0", "--out", str(out)])
    assert exit_info.value.code != 0
    assert "--maps" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train_main(["--out", str(tmp_path / "w.pkl")])
    assert not any(tmp_path.iterdir())


# ---- plans for a batch of rollout runs (lpjax.baselines.mpnet.run_plans) ----------------------

PLAN_RUNS = 4  # runs 1..4 of seed 0 (measured: 99 of 100 doorway robots planned over runs 1..50)


@pytest.fixture(scope="module", params=["doorway", "intersection"])
def scenario_runs(request):
    """(name, the composed scenario's spheres (centres (M, 3), radii (M,)), positions (B, k, 3) as the
    rollout draws them, goals (k, 3), seeds (B,))."""
    cfg = compose_config(f"scenario={request.param}")
    scenario = scenario_from_config(cfg)
    seeds = np.array([run_seed(cfg.mc.seed, r) for r in range(1, PLAN_RUNS + 1)], np.uint32)
    noises = np.full(PLAN_RUNS, float(cfg.mc.init_noise))
    positions = start_positions(scenario.starts, seeds, noises, np.zeros(PLAN_RUNS, bool))
    spheres = obstacle_spheres(list(cfg.scenario.obstacles.centers), cfg.scenario.obstacles.radii)
    return request.param, spheres, positions, np.asarray(scenario.goals, np.float64), seeds


def sampled_clearance(states, centers, radii) -> float:
    """min over 2001 samples per segment of |sample - centre| - radius (3-D): an independent check."""
    t = np.linspace(0.0, 1.0, 2001)[:, None]
    samples = np.concatenate([a + t * (b - a) for a, b in itertools.pairwise(states)])
    return float((np.linalg.norm(samples[:, None] - centers[None], axis=-1) - radii[None]).min())


def test_scenario_map_matches_the_composed_scenario(scenario_runs):
    name, (centers, radii), positions, _, _ = scenario_runs
    expected = scenario_map(name)[0]
    for altitude in np.unique(positions[..., 2]):
        cut = disc_map_from_spheres(centers, radii, float(altitude))
        for field in ("centers", "radii", "mask"):
            np.testing.assert_array_equal(getattr(cut, field), getattr(expected, field))
    # a sphere cut off-centre gives the smaller disc; one the plane misses gives none
    cut = disc_map_from_spheres([[0.0, 0.0, 0.1], [1.0, 0.0, 1.0]], 0.25, 0.0)
    assert cut.mask.sum() == 1
    np.testing.assert_allclose(cut.radii[0], np.sqrt(0.25**2 - 0.1**2), rtol=1e-15)


def test_plan_runs_paths_are_padded_free_and_end_at_start_and_goal(weights, scenario_runs):
    name, (centers, radii), positions, goals, seeds = scenario_runs
    plans = plan_runs(weights, name, positions, goals, seeds, max_states=12)
    runs, robots = positions.shape[:2]
    assert plans.states.shape == (runs, robots, 12, 3) and plans.mask.shape == (runs, robots, 12)
    assert plans.planned.shape == (runs, robots) and plans.plan_s > 0
    assert len(plans.reasons) == runs and all(len(row) == robots for row in plans.reasons)
    for run in range(runs):
        for robot in range(robots):
            states, mask = plans.states[run, robot], plans.mask[run, robot]
            count = int(mask.sum())
            np.testing.assert_array_equal(mask, np.arange(12) < count)
            np.testing.assert_array_equal(states[count:], np.repeat(states[count - 1 : count], 12 - count, 0))
            np.testing.assert_array_equal(states[:, 2], positions[run, robot, 2])
            np.testing.assert_array_equal(states[0], positions[run, robot])
            if not plans.planned[run, robot]:
                assert count == 1 and plans.reasons[run][robot]
                continue
            assert plans.reasons[run][robot] == "" and count >= 2
            np.testing.assert_array_equal(states[count - 1, :2], goals[robot, :2])
            path = states[:count]
            others = np.delete(positions[run], robot, axis=0)
            # exact (roots) in the plane, and densely sampled against the 3-D spheres
            assert not path_collides(path[:, :2], make_map(centers[:, :2], radii))
            assert not path_collides(path[:, :2], make_map(others[:, :2], ROBOT_RADIUS))
            assert sampled_clearance(path, centers, radii + ROBOT_RADIUS) >= -1e-9
            assert sampled_clearance(path, others, np.full(len(others), 2 * ROBOT_RADIUS)) >= -1e-9
    assert plans.planned.sum() >= runs * robots - 2


def test_plan_runs_a_run_plans_the_same_alone_or_in_any_batch(weights):
    static_map, starts, goals = scenario_map("doorway")
    starts3, goals3 = np.c_[starts, np.zeros(2)], np.c_[goals, np.zeros(2)]
    seeds = np.array([run_seed(0, r) for r in range(1, 6)], np.uint32)
    positions = start_positions(jnp.asarray(starts3, jnp.float32), seeds, np.full(5, 0.02), np.zeros(5, bool))
    batch = plan_runs(weights, static_map, positions, goals3, seeds)
    alone = plan_runs(weights, static_map, positions[2:3], goals3, seeds[2:3])
    reverse = plan_runs(weights, static_map, positions[::-1], goals3, seeds[::-1])
    for other, index in ((alone, [2]), (reverse, [4, 3, 2, 1, 0])):
        np.testing.assert_array_equal(other.states, batch.states[index])
        np.testing.assert_array_equal(other.mask, batch.mask[index])
        np.testing.assert_array_equal(other.planned, batch.planned[index])
        assert other.reasons == [batch.reasons[i] for i in index]
    # the doorway needs neural growth: the plans are not all direct, and differ between seeds
    assert batch.mask.sum(-1).max() > 2
    assert not np.array_equal(batch.states[0], batch.states[1])
    # one compiled growth for every batch size (fixed-size blocks)
    assert planner_module._GROWERS[PlannerConfig().growth_steps]._cache_size() == 1


def test_plan_runs_reports_failures_and_keeps_the_robot_at_its_start(weights):
    ring_angles = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = make_map(np.stack([np.cos(ring_angles), np.sin(ring_angles)], axis=1) * 0.6 + 1.0, 0.25)
    goals = np.array([[3.0, 3.0, 0.5], [3.0, 2.0, 0.5]])
    positions = np.array(
        [
            [[1.0, 1.0, 0.5], [3.0, 0.0, 0.5]],  # robot 0 enclosed by the ring: no path
            [[2.6, 2.0, 0.5], [1.6, 1.0, 0.5]],  # robot 1 starts inside a ring disc
        ]
    )
    plans = plan_runs(weights, ring, positions, goals, np.array([7, 8], np.uint32), PlannerConfig(replan_rounds=2))
    np.testing.assert_array_equal(plans.planned, [[False, True], [True, False]])
    assert "replanning" in plans.reasons[0][0] and "start" in plans.reasons[1][1]
    assert plans.reasons[0][1] == plans.reasons[1][0] == ""
    for run, robot in ((0, 0), (1, 1)):
        np.testing.assert_array_equal(plans.states[run, robot], np.repeat(positions[run, robot][None], 16, 0))
        np.testing.assert_array_equal(plans.mask[run, robot], np.arange(16) < 1)
    # run 1 robot 0 must keep 0.2 m from robot 1's start disc, between the ring and the goal
    count = int(plans.mask[1, 0].sum())
    assert not path_collides(plans.states[1, 0, :count, :2], make_map(positions[1, 1:, :2], ROBOT_RADIUS))


def test_plan_runs_robot_radius_inflates_discs_and_other_robots(weights):
    disc = make_map([[1.0, 0.0]], 0.25)
    positions = np.array([[[0.0, 0.37, 0.0], [3.0, -1.0, 0.0]]])
    goals = np.array([[2.0, 0.37, 0.0], [3.0, 1.0, 0.0]])
    seeds = np.array([3], np.uint32)
    thin = plan_runs(weights, disc, positions, goals, seeds)  # 0.37 m from the disc centre >= 0.25 + 0.1
    assert thin.planned.all() and thin.mask[0, 0].sum() == 2
    wide = plan_runs(weights, disc, positions, goals, seeds, robot_radius=0.15)  # < 0.25 + 0.15: detour
    assert wide.planned[0, 0] and wide.mask[0, 0].sum() > 2
    path = wide.states[0, 0, : int(wide.mask[0, 0].sum()), :2]
    assert not path_collides(path, disc, robot_radius=0.15)
    assert path_collides(path[[0, -1]], disc, robot_radius=0.15)
    # the other robot, static at its start on robot 0's straight line, is a disc of robot_radius
    empty = make_map(np.zeros((0, 2)), 0.25)
    positions = np.array([[[0.0, 0.0, 0.0], [1.0, 0.05, 0.0]]])
    goals = np.array([[2.0, 0.0, 0.0], [1.0, 2.0, 0.0]])
    around = plan_runs(weights, empty, positions, goals, seeds, robot_radius=0.12)
    assert around.planned.all() and around.mask[0, 0].sum() > 2
    path = around.states[0, 0, : int(around.mask[0, 0].sum()), :2]
    assert not path_collides(path, make_map(positions[0, 1:, :2], 0.12), robot_radius=0.12)


def test_plan_runs_rejects_bad_input(weights):
    static_map, starts, goals = scenario_map("doorway")
    positions = np.c_[starts, np.zeros(2)][None]
    goals3 = np.c_[goals, np.zeros(2)]
    seeds = np.array([1], np.uint32)
    with pytest.raises(ValueError, match="max_states=2"):  # doorway plans need more than 2 states
        plan_runs(weights, static_map, positions, goals3, seeds, max_states=2)
    with pytest.raises(ValueError, match="positions"):
        plan_runs(weights, static_map, positions[..., :2], goals3, seeds)
    with pytest.raises(ValueError, match="goals"):
        plan_runs(weights, static_map, positions, goals3[:1], seeds)
    with pytest.raises(ValueError, match="seeds"):
        plan_runs(weights, static_map, positions, goals3, np.array([1, 2], np.uint32))
