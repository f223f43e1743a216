"""Many-robot metrics (lpjax.sim.metrics.update_robot_metrics, lpjax.sweep.results.robot_rows / agent_summary):
hand-computed trajectories, then the rollout's own accumulation against its recorded positions."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from helpers import simulation_inputs
from lpjax.sim import metrics as metrics_lib
from lpjax.sim import rollout
from lpjax.sweep.results import agent_rate, agent_summary, robot_rows, run_rows, summarize
from lpjax.scenarios.scene import make_scenario

DT = 0.1


def scripted(paths, goals, lower, upper, arrival_radius=1e-9, collided=None):
    """RunMetrics (batch of one) of robots that follow ``paths`` (k, T + 1, 3), position t at the end of
    step t - 1, scored step by step as the rollout scores them; ``collided`` (T, k) bool or None."""
    paths, goals = np.asarray(paths, float), np.asarray(goals, float)
    k, steps = paths.shape[0], paths.shape[1] - 1
    m = metrics_lib.initial_metrics(k, jnp.float64, straight_distance=np.linalg.norm(goals - paths[:, 0], axis=1))
    arrived = np.zeros(k, bool)
    arrival = np.full(k, -1)
    for t in range(steps):
        moving = ~arrived
        now, before = paths[:, t + 1], paths[:, t]
        distance = np.linalg.norm(now - goals, axis=1)
        new = moving & (distance <= arrival_radius)
        arrival = np.where(new, t, arrival)
        hit = np.zeros(k, bool) if collided is None else np.asarray(collided[t])
        m = metrics_lib.update_robot_metrics(m, jnp.asarray(t), jnp.linalg.norm(now - before, axis=1), moving,
                                             metrics_lib.in_box(now, np.asarray(lower), np.asarray(upper)), new,
                                             distance, hit & moving)
        arrived |= new
    status = metrics_lib.SUCCESS if arrived.all() else metrics_lib.DEADLOCK
    m = m._replace(arrival_step=jnp.asarray(arrival, jnp.int32), status=jnp.asarray(status, jnp.int32))
    return jax.tree.map(lambda x: np.asarray(x)[None], m)


def straight(start, goal, steps):
    return np.linspace(start, goal, steps + 1)


def test_straight_line_ratio_one_detour_makespan_and_throughput():
    """Robot 0 flies straight (0,0) -> (4,0) in 8 steps, robot 1 the 3-4-5 detour (0,1) -> (3,5) ->
    (6,1) in 10 steps; the region is the box 1 <= x <= 2 (all y)."""
    r0 = np.concatenate([straight([0, 0, 0], [4, 0, 0], 8), np.repeat([[4.0, 0, 0]], 2, axis=0)])
    r1 = np.concatenate([straight([0, 1, 0], [3, 5, 0], 5), straight([3, 5, 0], [6, 1, 0], 5)[1:]])
    m = scripted([r0, r1], [[4, 0, 0], [6, 1, 0]], [1, -10, -10], [2, 10, 10])
    rows = robot_rows(m, np.array([DT]))
    assert rows["path_length_0"][0] == pytest.approx(4.0)
    assert rows["path_ratio_0"][0] == pytest.approx(1.0)
    assert rows["path_length_1"][0] == pytest.approx(10.0)
    assert rows["path_ratio_1"][0] == pytest.approx(10.0 / 6.0)
    # arrivals at the ends of steps 7 and 9: the makespan is the last one
    assert rows["makespan"][0] == pytest.approx(10 * DT)
    # in the box: robot 0 at x = 1, 1.5, 2 (ends of steps 1..3), robot 1 at x = 1.2, 1.8 (ends of steps 1, 2)
    assert rows["region_entry_time_0"][0] == pytest.approx(2 * DT)
    assert rows["region_exit_time_0"][0] == pytest.approx(4 * DT)
    assert rows["region_entry_time_1"][0] == pytest.approx(2 * DT)
    assert rows["region_exit_time_1"][0] == pytest.approx(3 * DT)
    assert rows["region_crossings"][0] == 2
    # two crossings over steps 1..3 (0.3 s)
    assert rows["throughput"][0] == pytest.approx(2 / (3 * DT))
    assert rows["agents_arrived"][0] == 2 and rows["agents_succeeded"][0] == 2 and rows["agents_collided"][0] == 0


def test_arrival_radius_completes_the_path_to_the_goal():
    """A robot declared arrived 0.1 m short of its goal: flown 3.9 m, ratio (3.9 + 0.1) / 4 = 1."""
    path = straight([0, 0, 0], [3.9, 0, 0], 13)
    m = scripted([path], [[4, 0, 0]], [-np.inf] * 3, [np.inf] * 3, arrival_radius=0.1 + 1e-9)
    rows = robot_rows(m, np.array([DT]))
    assert rows["path_length_0"][0] == pytest.approx(3.9)
    assert rows["path_ratio_0"][0] == pytest.approx(1.0)


def test_only_robots_that_pass_through_to_their_goal_count_as_crossings():
    """Robot 0 enters the region and turns back (never arrives), robot 1 never enters it, robot 2 ends
    its flight at its goal inside the region: no crossing, no throughput; an unfinished run has no makespan."""
    back = np.concatenate([straight([0, 0, 0], [1.5, 0, 0], 3), straight([1.5, 0, 0], [0, 0, 0], 3)[1:]])
    beside = straight([0, 5, 0], [3, 5, 0], 6)
    inside = straight([0, -5, 0], [1.5, -5, 0], 6)
    m = scripted([back, beside, inside], [[3, 0, 0], [3, 5, 0], [1.5, -5, 0]], [1, -6, -1], [2, 1, 1])
    rows = robot_rows(m, np.array([DT]))
    assert rows["region_crossings"][0] == 0 and math.isnan(rows["throughput"][0])
    assert math.isnan(rows["makespan"][0]) and math.isnan(rows["path_ratio_0"][0])
    assert rows["agents_arrived"][0] == 2
    assert not math.isnan(rows["region_entry_time_0"][0]) and math.isnan(rows["region_entry_time_1"][0])


def test_per_agent_rates_follow_gcbf_plus():
    """GCBF+'s rates over every robot of every run: a robot succeeds when it arrived and never collided.
    Two runs of three robots: run 0 all arrive, robot 0 collided once; run 1 robot 2 never arrives."""
    frame = pd.DataFrame({"agents": [3, 3], "agents_arrived": [3, 2], "agents_collided": [1, 0],
                          "agents_succeeded": [2, 2], "makespan": [1.0, np.nan], "region_crossings": [3, 2],
                          "throughput": [2.0, 1.0], "path_ratio_0": [1.0, 1.2], "path_ratio_1": [1.1, np.nan]})
    row = agent_summary(frame, ["path_ratio_0", "path_ratio_1"])
    assert row["agent_arrival_pct"] == pytest.approx(100 * 5 / 6)
    assert row["agent_collision_pct"] == pytest.approx(100 * 1 / 6)
    assert row["agent_success_pct"] == pytest.approx(100 * 4 / 6)
    assert row["mean_makespan"] == 1.0 and row["region_crossings"] == 5 and row["mean_throughput"] == 1.5
    assert row["mean_path_ratio"] == pytest.approx((1.0 + 1.2 + 1.1) / 3)
    # the interval treats runs as the unit: equal fractions in every run give a zero-width interval,
    # and the centre is the pooled rate
    pct, low, high = agent_rate(np.array([2, 2, 2]), np.array([4, 4, 4]))
    assert (pct, low, high) == (50.0, 50.0, 50.0)
    pct, low, high = agent_rate(np.array([0, 4]), np.array([4, 4]))
    # fractions 0 and 1 over two runs: se = sqrt(((0 - 2)^2 + (4 - 2)^2) / 2) / 4 = 0.5
    assert pct == 50.0 and low == 0.0 and high == 100.0
    assert math.isnan(agent_rate(np.array([1]), np.array([2]))[1])


def test_rollout_scores_collisions_paths_and_crossings():
    """One rollout of three robots, run on after the first collision (stop_at_collision=false): robots
    0 and 1 start 0.15 m apart (collided at step 0; the collision distance is 0.2 m), robot 2 flies
    alone through the region. Each metric against its recorded positions."""
    cfg, _, sim, params = simulation_inputs("scenario=crowd", "controller=lol", "sim.steps=180", "sim.substeps=5",
                                            "fidelity.stop_at_collision=false")
    starts, goals = [[0.0, 0.0], [0.15, 0.0], [0.0, 3.0]], [[0.0, -2.0], [0.15, 2.0], [2.0, 3.0]]
    scenario = make_scenario(starts, goals, [], 0.25, region_lower=[0.8, 2.5, -1.0], region_upper=[1.2, 3.5, 1.0])
    sim = sim.__class__(**{**sim.__dict__, "num_robots": 3, "record": True})
    m, _, records = jax.jit(lambda p: rollout.rollout(p, scenario, params, sim))(scenario.starts)
    m, position = jax.tree.map(np.asarray, m), np.asarray(records.position)
    assert list(m.robot_collided) == [True, True, False]
    assert m.status == metrics_lib.COLLISION
    rows = run_rows(jax.tree.map(lambda x: x[None], m), np.array([float(cfg.sim.control_dt)]))
    assert rows.agents_collided[0] == 2 and rows.agents_arrived[0] >= 1
    # robot 2: its flown length from the recorded positions (each step's chord), ratio >= 1 and ~1
    arrival = int(m.arrival_step[2])
    assert arrival >= 0
    track = np.concatenate([np.asarray(scenario.starts)[2:3], position[: arrival + 1, 2]])
    flown = np.sum(np.linalg.norm(np.diff(track, axis=0), axis=1))
    assert rows.path_length_2[0] == pytest.approx(flown, rel=1e-5)
    assert 1.0 - 1e-5 <= rows.path_ratio_2[0] < 1.01
    # the region's steps from the recorded positions
    inside = np.flatnonzero(np.all((position[:, 2] >= [0.8, 2.5, -1.0]) & (position[:, 2] <= [1.2, 3.5, 1.0]), axis=1))
    assert m.region_entry_step[2] == inside[0] and m.region_last_step[2] == inside[-1]
    dt = float(cfg.sim.control_dt)
    assert rows.region_crossings[0] == 1
    assert rows.throughput[0] == pytest.approx(1 / ((inside[-1] - inside[0] + 1) * dt))
    # not a success: no makespan, and summarize gives the pooled per-agent rates
    assert math.isnan(rows.makespan[0])
    summary = summarize(rows.assign(nominal=True), [], 3, None)
    assert summary.agent_collision_pct[0] == pytest.approx(100 * 2 / 3)


def test_table_adds_the_per_agent_columns_only_for_many_robots():
    """lpjax.table: a cell of more than two robots gets the per-agent success, makespan, throughput and
    path ratio (from its runs); the two-robot games' table keeps the paper's columns only."""
    from lpjax.paper.table import build_table, display_columns

    def runs(scenario, agents):
        frame = pd.DataFrame({"scenario": [scenario] * 2, "controller": ["livepoint"] * 2,
                              "status": ["success", "deadlock"], "nominal": [True, False],
                              "agents": [agents] * 2, "agents_arrived": [agents, agents - 1],
                              "agents_collided": [0, 0], "agents_succeeded": [agents, agents - 1],
                              "makespan": [4.0, np.nan], "region_crossings": [agents, agents - 1],
                              "throughput": [2.0, 1.0], "path_ratio_0": [1.0, 1.5], "path_ratio_1": [1.25, np.nan]})
        for i in range(2):
            frame[f"arrival_clock_{i}"] = [1.0, np.nan]
            frame[f"region_speed_{i}"] = [0.5, 0.5]
            frame[f"region_dspeed_{i}"] = [0.1, 0.1]
        return frame

    many = build_table(runs("circle_swap", 8), ["scenario", "controller"], {"circle_swap": ["R1", "R2"]}, [])
    row = many.iloc[0]
    assert row.agent_success_pct == pytest.approx(100 * 15 / 16) and row.makespan == 4.0
    assert row.throughput == 1.5 and row.path_ratio == pytest.approx((1.0 + 1.5 + 1.25) / 3)
    assert "agent_success_pct" in display_columns(many)
    two = build_table(runs("doorway", 2), ["scenario", "controller"], {"doorway": ["R2", "R1"]}, [])
    assert "agent_success_pct" not in two.columns and "makespan" not in display_columns(two)
