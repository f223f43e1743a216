"""Scenario families (lpjax.scenarios.families, conf/scenario/*.yaml): each composes and flies a finite
nominal run; the generators' geometry against independent checks; window_3d leaves the plane; bad
family numbers are one line."""

import math
import sys

import jax
import numpy as np
import pytest

from lpjax.engine import batching
from lpjax.sim import rollout
from lpjax import sweep  # the package: the command (main) and the sweep's work (execute, ...)
from lpjax.sim import from_config as config_lib
from lpjax.scenarios import families
from lpjax.config.compose import GridPoint, compose_points

#: The new scenario files (circle_swap_obstacles: circle_swap with spheres in the middle).
SCENARIOS = ("doorway_k", "intersection_4", "circle_swap", "circle_swap_obstacles", "hallway_swap", "random_field",
             "window_3d")
#: [m] a robot's body (0.1 m) and the CBF's delta (0.1 m): what a start needs from an obstacle's surface.
CLEAR = 0.2


def composed(name: str, *overrides: str):
    extra = ["fidelity.planar_clamp=false"] if name == "window_3d" else []
    (cfg, _), = compose_points([GridPoint([f"scenario={name}", *extra, *overrides], {})])
    return cfg


def surface_distance(points, centers, radius):
    """(n, M) distance [m] from each point to each sphere's surface (negative inside)."""
    points, centers = np.asarray(points, float), np.asarray(centers, float)
    if not len(centers):
        return np.full((len(points), 0), np.inf)
    return np.linalg.norm(points[:, None] - centers[None], axis=-1) - radius


def segment_clearance(a, b, centers, radius, samples=400):
    """Smallest surface distance [m] of the straight segment a -> b to the spheres."""
    t = np.linspace(0.0, 1.0, samples)[:, None]
    distances = surface_distance(a + t * (b - a), centers, radius)
    return distances.min() if distances.size else np.inf


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_composes_clear_of_its_spheres(name):
    """The YAML composes and validates; starts and goals are clear of the spheres and of each other."""
    cfg = composed(name)
    scenario = config_lib.scenario_from_config(cfg)
    starts, goals = np.asarray(scenario.starts), np.asarray(scenario.goals)
    centers, radii = config_lib.scenario_spheres(cfg)
    k = len(cfg.scenario.starts)
    assert starts.shape == goals.shape == (k, 3) and k == cfg.scenario.count
    for points in (starts, goals):
        assert surface_distance(points, centers, radii[0] if len(radii) else 0).min(initial=np.inf) >= CLEAR
        gaps = np.linalg.norm(points[:, None] - points[None], axis=-1)[np.triu_indices(k, 1)]
        assert gaps.min(initial=np.inf) >= families.MIN_START_SPACING - 1e-3


#: The nominal run of each scenario compiles its own program (5-10 s each on two cores): the two
#: cheapest run by default (window_3d flies in test_window_3d_trajectories_leave_the_plane), the rest
#: with -m slow.
FAST_NOMINAL = ("hallway_swap", "random_field")


@pytest.mark.parametrize("name", [n if n in FAST_NOMINAL else pytest.param(n, marks=pytest.mark.slow)
                                  for n in SCENARIOS])
def test_nominal_run_is_finite(name):
    """A short nominal run (LivePoint, 25 steps) stays finite, with no collision yet, every robot moving."""
    cfg = composed(name, "sim.steps=25", "sim.substeps=4")
    scenario = config_lib.scenario_from_config(cfg)
    sim, params = config_lib.sim_config_from_config(cfg), config_lib.sim_params_from_config(cfg)
    metrics, states, _ = jax.jit(lambda p: rollout.rollout(p, scenario, params, sim))(scenario.starts)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(states))
    assert int(metrics.status) in (0, 1, 3)  # deadlock here = still on the way after 25 steps (no collision)
    assert np.all(np.isfinite(np.asarray(metrics.path_length))) and np.all(np.asarray(metrics.path_length) > 0)


@pytest.mark.parametrize("k", [4, 8, 16, 32])
def test_circle_swap_k_robots_on_the_circle_antipodal_goals(k):
    cfg = composed("circle_swap", f"scenario.count={k}")
    starts, goals = np.asarray(cfg.scenario.starts), np.asarray(cfg.scenario.goals)
    radius = cfg.scenario.extent
    assert starts.shape == (k, 3) and np.allclose(np.linalg.norm(starts, axis=1), radius)
    np.testing.assert_allclose(goals, -starts, atol=1e-12)
    angles = np.sort(np.mod(np.arctan2(starts[:, 1], starts[:, 0]), 2 * np.pi))
    np.testing.assert_allclose(np.diff(angles), 2 * np.pi / k, atol=1e-9)  # evenly spaced
    assert np.all(starts[:, 2] == 0) and cfg.scenario.obstacles.centers == []


@pytest.mark.parametrize("k,m", [(8, 1), (8, 4), (16, 6)])
def test_circle_swap_obstacles_in_the_middle_apart_and_off_every_line(k, m):
    lay = families.layout("circle_swap", k, 2.0, None, m, 0.25)
    assert len(lay.centers) == m
    assert np.all(np.linalg.norm(lay.centers[:, :2], axis=1) <= 2.0 / 3 + 1e-9)  # in the middle
    apart = np.linalg.norm(lay.centers[:, None] - lay.centers[None], axis=-1)[np.triu_indices(m, 1)]
    assert apart.min(initial=np.inf) >= 2 * 0.25
    # no sphere centre lies exactly on a robot's straight line through the middle (a dead-on approach)
    for start in lay.starts:
        direction = start / np.linalg.norm(start)
        offsets = np.abs(lay.centers[:, 0] * direction[1] - lay.centers[:, 1] * direction[0])
        assert m == 1 or offsets.min() > 1e-3


@pytest.mark.parametrize("k", [3, 5, 8])
def test_doorway_k_one_gap_lines_through_the_door(k):
    lay = families.layout("doorway_k", k, 2.5, 0.3, None, 0.25)
    assert np.all(lay.centers[:, 1] == 0)  # the wall along y = 0
    xs = np.sort(lay.centers[:, 0])
    steps = np.diff(xs)
    door = np.argmax(steps)
    assert steps[door] - 2 * 0.25 == pytest.approx(0.3)  # the free gap between the two inner spheres
    assert np.allclose(np.delete(steps, door), 0.5)  # touching spheres elsewhere
    assert (xs[door] + xs[door + 1]) / 2 == pytest.approx(0.0)
    # each straight line runs through the door's centre, starts below the wall and goals above it
    np.testing.assert_allclose((lay.starts + lay.goals) / 2, 0.0, atol=1e-12)
    assert np.all(lay.starts[:, 1] < -0.25) and np.all(lay.goals[:, 1] > 0.25)
    # the wall reaches past every straight line's lateral offset (no way round it)
    assert xs[0] < lay.starts[:, 0].min() - 0.5 and xs[-1] > lay.starts[:, 0].max() + 0.5


def test_intersection_4_corridors_and_lanes():
    lay = families.layout("intersection_4", 4, 1.5, 0.8, None, 0.25)
    # every sphere keeps the corridors free: its surface at least gap/2 from the axis it walls
    free = np.minimum(np.abs(lay.centers[:, 0]), np.abs(lay.centers[:, 1])) - 0.25
    assert free.min() == pytest.approx(0.4)
    direction = lay.goals - lay.starts
    assert np.allclose(np.linalg.norm(direction, axis=1), 3.0)
    # right-hand lanes: each path is 0.2 m to the right of its axis, and clear of every wall
    right = np.stack([direction[:, 1], -direction[:, 0]], axis=1) / 3.0
    mid = (lay.starts + lay.goals)[:, :2] / 2
    np.testing.assert_allclose(np.sum(mid * right, axis=1), 0.2)
    for a, b in zip(lay.starts, lay.goals):
        assert segment_clearance(a, b, lay.centers, 0.25) >= CLEAR - 1e-9
    # the paths cross pairwise inside the central region
    lower, upper = lay.region_lower[:2], lay.region_upper[:2]
    for i in range(4):
        j = (i + 1) % 4  # perpendicular neighbours
        a, b = lay.starts[i, :2], lay.starts[j, :2]
        da, db = direction[i, :2], direction[j, :2]
        t = np.linalg.solve(np.stack([da, -db], axis=1), b - a)
        crossing = a + t[0] * da
        assert np.all(crossing >= lower) and np.all(crossing <= upper)


def test_hallway_swap_corridor_barely_wider_than_both():
    gap, r = 0.5, 0.25
    lay = families.layout("hallway_swap", 2, 2.0, gap, None, r)
    # the free width along the corridor, from dense samples of the centre line: at least the gap,
    # at most the gap plus the overlapping spheres' ripple on both sides
    x = np.linspace(-2.0, 2.0, 801)
    upper = np.min(np.where(lay.centers[None, :, 1] > 0,
                            lay.centers[None, :, 1] - np.sqrt(np.clip(r * r - (x[:, None] - lay.centers[None, :, 0]) ** 2,
                                                                      0, None)), np.inf), axis=1)
    width = 2 * upper
    assert width.min() == pytest.approx(gap)
    assert width.max() < gap + 2 * r * (1 - math.sqrt(3) / 2) + 1e-9
    # two bodies (0.2 m each) side by side fit, with 0.1 m to spare: barely wider than both
    assert 0.4 < gap <= 0.5
    np.testing.assert_allclose(lay.starts[:, 1:], 0.0)  # head-on on the centre line
    np.testing.assert_allclose(lay.goals, lay.starts[::-1])


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_random_field_non_overlapping_clear_and_reproducible(seed):
    k, m, r = 6, 8, 0.25
    lay = families.layout("random_field", k, 2.5, None, m, r, seed)
    assert lay.centers.shape == (m, 3)
    apart = np.linalg.norm(lay.centers[:, None] - lay.centers[None], axis=-1)[np.triu_indices(m, 1)]
    assert apart.min() >= 2 * r + families.FIELD_PASSAGE
    ends = np.concatenate([lay.starts, lay.goals])
    assert surface_distance(ends, lay.centers, r).min() >= families.FIELD_CLEARANCE
    assert np.all(lay.centers[:, :2] >= lay.region_lower[:2]) and np.all(lay.centers[:, :2] <= lay.region_upper[:2])
    again = families.layout("random_field", k, 2.5, None, m, r, seed)
    np.testing.assert_array_equal(again.centers, lay.centers)
    other = families.layout("random_field", k, 2.5, None, m, r, seed + 100)
    assert not np.allclose(other.centers, lay.centers)
    # counter-flows: alternate robots head north and south
    assert np.all(np.sign(lay.goals[:, 1] - lay.starts[:, 1]) == np.where(np.arange(k) % 2 == 0, 1, -1))


def test_random_field_seed_is_a_config_key():
    first, second = (composed("random_field", f"scenario.layout_seed={s}") for s in (3, 4))
    assert first.scenario.obstacles.centers != second.scenario.obstacles.centers
    assert composed("random_field", "scenario.layout_seed=3").scenario.obstacles.centers == \
        first.scenario.obstacles.centers


@pytest.mark.parametrize("k", [2, 4, 6])
def test_window_3d_geometry(k):
    gap, r, height = 0.6, 0.25, families.WINDOW_HEIGHT
    lay = families.layout("window_3d", k, 2.0, gap, None, r)
    assert np.all(lay.centers[:, 1] == 0)  # the wall is the plane y = 0
    # the window: its square is free of every sphere, and spheres close it in all round: the edge's
    # scallops (overlapping spheres 0.37 m apart) reach less than 0.1 m past the square
    u = np.linspace(-gap / 2, gap / 2, 61)
    square = np.array([(x, 0.0, height + z) for x in u for z in u])
    assert surface_distance(square, lay.centers, r).min() >= -1e-9
    for t in u:
        for edge in ([gap / 2 + 0.1, 0, height + t], [-gap / 2 - 0.1, 0, height + t], [t, 0, height + gap / 2 + 0.1],
                     [t, 0, height - gap / 2 - 0.1]):
            assert surface_distance([edge], lay.centers, r).min() < 0
    # the rest of the wall has no hole a robot fits through: every point of the plane within 1 m of
    # the window's edge but outside the window is within 0.2 m of a sphere's surface
    v = np.linspace(-gap / 2 - 1.0, gap / 2 + 1.0, 81)
    plane = np.array([(x, 0.0, height + z) for x in v for z in v if max(abs(x), abs(z)) > gap / 2 + 0.05])
    assert surface_distance(plane, lay.centers, r).min(axis=1).max() < 0.1
    # starts at different heights, goals off the plane z = 0, every line through the window's centre
    assert len(np.unique(np.round(lay.starts[:, 2], 9))) == k
    assert np.all(lay.goals[:, 2] > 0) and np.ptp(lay.starts[:, 2]) > 0.5
    np.testing.assert_allclose((lay.starts + lay.goals) / 2, [[0.0, 0.0, height]] * k, atol=1e-12)
    for a, b in zip(lay.starts, lay.goals):
        assert segment_clearance(a, b, lay.centers, r) >= 0.0


def test_window_3d_trajectories_leave_the_plane():
    """With the planar clamp off the robots climb or sink toward goals at other heights: recorded z
    moves from each start's height toward its goal's (the clamp would hold z = 0)."""
    cfg = composed("window_3d", "scenario.count=2", "sim.steps=60", "sim.substeps=5", "controller=lol")
    scenario = config_lib.scenario_from_config(cfg)
    sim = config_lib.sim_config_from_config(cfg)
    sim = sim.__class__(**{**sim.__dict__, "record": True})
    params = config_lib.sim_params_from_config(cfg)
    _, _, records = jax.jit(lambda p: rollout.rollout(p, scenario, params, sim))(scenario.starts)
    z = np.asarray(records.position)[:, :, 2]
    start_z, goal_z = np.asarray(scenario.starts)[:, 2], np.asarray(scenario.goals)[:, 2]
    assert np.all(np.isfinite(z)) and np.all(np.abs(z) > 0.1)  # off the plane z = 0 throughout
    moved = z[-1] - start_z
    assert np.all(np.sign(moved) == np.sign(goal_z - start_z)) and np.all(np.abs(moved) > 0.05)


def test_sweeping_count_is_one_group_per_k():
    """scenario.count is static: scenario.count=4,8 is two static groups, robots 4 and 8."""
    _, points = sweep.expand_overrides(["scenario=circle_swap", "scenario.count=4,8"])
    setup = sweep.plan_sweep(points)
    assert len(setup.plans) == 2
    assert [len(cfg.scenario.starts) for cfg, _ in setup.configs] == [4, 8]


def test_existing_scenarios_are_unchanged():
    """The hand-written scenarios compose to the files' own lists (no family)."""
    cfg = composed("doorway")
    assert cfg.scenario.family is None and cfg.scenario.starts == [[0.25, 0.0], [0.75, 0.0]]
    assert cfg.scenario.goals == [[0.5, 3.0], [0.5, 3.0]] and len(cfg.scenario.obstacles.centers) == 6


INVALID = [
    (["scenario=circle_swap", "scenario.count=65"], "scenario.count=65"),
    (["scenario=circle_swap", "scenario.count=32", "scenario.extent=0.5"], "scenario.extent=0.5"),
    (["scenario=doorway_k", "scenario.count=9"], "scenario.count=9"),
    (["scenario=intersection_4", "scenario.count=3"], "scenario.count=3"),
    (["scenario=hallway_swap", "scenario.gap=0"], "scenario.gap=0"),
    (["scenario=doorway_k", "scenario.obstacle_count=3"], "scenario.obstacle_count=3"),
    (["scenario=random_field", "scenario.obstacle_count=400"], "scenario.obstacle_count=400"),
    (["scenario=circle_swap", "scenario.layout_seed=5"], "scenario.layout_seed=5"),
    (["scenario=circle_swap", "scenario.family=maze"], "scenario.family='maze'"),
    (["scenario=doorway", "scenario.count=3"], "scenario.count=3"),
    (["scenario=circle_swap", "scenario.obstacles.radii=[0.1,0.2]"], "scenario.obstacles.radii=[0.1, 0.2]"),
    (["scenario=window_3d"], "fidelity.planar_clamp=true"),
    (["scenario=window_3d", "fidelity.planar_clamp=false", "controller=orca"], "controller.method='orca'"),
]


@pytest.mark.parametrize("argv,shown", INVALID, ids=[" ".join(a) for a, _ in INVALID])
def test_bad_family_numbers_are_one_line(argv, shown, tmp_path, capsys):
    out = tmp_path / "out"
    traces = dict(batching.TRACE_COUNT)
    code = sweep.main([*argv, f"hydra.run.dir={out}"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"lpjax.sweep: error: {shown}: must be "), lines[0]
    assert not out.exists() and batching.TRACE_COUNT == traces
    print(" ".join(argv), "->", lines[0], file=sys.__stdout__)
