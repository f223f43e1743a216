"""MPNet plans for a batch of Monte-Carlo runs: the host-side step before the batched rollout.

For every run and robot, :func:`plan_runs` plans a path from the robot's jittered start (x, y) to its
goal with :func:`lpjax.baselines.mpnet.planner.plan_many`, on the scenario's static discs plus the
other robots as static discs (radius ``robot_radius``) at their start positions (spec: "per robot,
the other robot treated as a static obstacle"). All plans of the batch run in lockstep (the
encoder and the neural growths share fixed-size calls), and the paths come back padded to a fixed
number of states with a mask (:func:`lpjax.baselines.mpnet.reference.pad_path`), ready to stack
into the rollout's pytrees and to be tracked by ``path_velocity_reference``.

Determinism: a plan's dropout samples come from ``fold_in(fold_in(key(seed), PLANNER_STREAM),
robot)``, the run's seed and the robot's index only; the planner's calls have fixed shapes and a
row's result depends only on that row, so a run's plans do not depend on the batch or chunk it is
planned in. (``PLANNER_STREAM`` keeps these keys apart from ``key(seed)``, which
:func:`lpjax.scenarios.scene.initial_positions` draws the start jitter from.)

Failures are not hidden: a robot without a plan has ``planned`` False and its reason, and its
states are its start position (a one-state path, so it hovers); the caller must count such a run
as a planning failure, not fly it as if it had a plan.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from lpjax.baselines.mpnet.maps import ROBOT_RADIUS, DiscMap, make_map, scenario_map, with_robot_discs
from lpjax.baselines.mpnet.planner import MPNetWeights, PlannerConfig, PlanProblem, plan_many
from lpjax.baselines.mpnet.reference import pad_path
from lpjax.scenarios.scene import initial_positions

#: States per padded path. Measured (committed weights, runs 1..256 of seed 0, init_noise 0.02, and
#: runs 1..50 at 0.01): at most 4 states in the doorway, 2 in the intersection (a straight corridor).
DEFAULT_MAX_STATES = 16
#: Folded into the run's key before the robot index (an arbitrary constant, "MPNT").
PLANNER_STREAM = 0x4D504E54


class RunPlans(NamedTuple):
    """Plans of B runs of k robots.

    states (B, k, max_states, 3) [m]: each path padded with its last state, z = the robot's
    altitude; mask (B, k, max_states) bool: the real states (the first ones, at least one);
    planned (B, k) bool; reasons: B lists of k strings ('' where planned); plan_s: wall-clock
    seconds spent planning the batch.
    """

    states: np.ndarray
    mask: np.ndarray
    planned: np.ndarray
    reasons: list[list[str]]
    plan_s: float


def disc_map_from_spheres(centers, radii, altitude: float) -> DiscMap:
    """The planar map of spheres ``centers`` (M, 3), ``radii`` (M,) [m] cut by the plane z = ``altitude``
    (a sphere the plane misses contributes no disc)."""
    centers = np.asarray(centers, np.float64).reshape(-1, 3)
    radii = np.broadcast_to(np.asarray(radii, np.float64), (centers.shape[0],))
    squared = radii**2 - (centers[:, 2] - altitude) ** 2
    cut = squared > 0
    return make_map(centers[cut, :2], np.sqrt(squared[cut]))


@functools.partial(jax.jit, static_argnames=("robots",))
def _plan_key_data(seeds, robots: int):
    def one(seed):
        run_key = jax.random.fold_in(jax.random.key(seed), PLANNER_STREAM)
        return jax.vmap(lambda robot: jax.random.key_data(jax.random.fold_in(run_key, robot)))(jnp.arange(robots))

    return jax.vmap(one)(seeds)


def plan_keys(seeds, robots: int) -> np.ndarray:
    """Raw threefry key data (B, robots, 2) uint32 of the plans of runs with ``seeds`` (B,) uint32."""
    return np.asarray(_plan_key_data(jnp.asarray(np.asarray(seeds, np.uint32)), robots))


@jax.jit
def _start_positions(starts, seeds, noises, nominal):
    return jax.vmap(initial_positions, in_axes=(None, 0, 0, 0))(starts, seeds, noises.astype(starts.dtype), nominal)


def start_positions(starts, seeds, noises, nominal) -> np.ndarray:
    """The runs' start positions (B, k, 3), as the rollout draws them (:func:`lpjax.scenarios.scene.initial_positions`
    per run): ``starts`` (k, 3) (the scenario's, in the simulation dtype), ``seeds`` (B,) uint32,
    ``noises`` (B,) [m], ``nominal`` (B,) bool."""
    return np.asarray(_start_positions(jnp.asarray(starts), jnp.asarray(np.asarray(seeds, np.uint32)),
                                       jnp.asarray(noises), jnp.asarray(nominal, bool)))


def plan_runs(
    weights: MPNetWeights,
    scenario: str | DiscMap,
    positions,
    goals,
    seeds,
    config: PlannerConfig | None = None,
    max_states: int = DEFAULT_MAX_STATES,
    robot_radius: float = ROBOT_RADIUS,
) -> RunPlans:
    """Plan every robot of every run; see the module docstring.

    scenario: a scenario name (its static discs from ``conf/scenario/<name>.yaml``, see
    :func:`~lpjax.baselines.mpnet.maps.scenario_map`) or the static :class:`DiscMap` itself (e.g.
    :func:`disc_map_from_spheres` of the configured spheres); positions (B, k, 3) [m]: the runs'
    start positions (:func:`start_positions`); goals (k, 3) [m]; seeds (B,) uint32: the runs' seeds;
    config: the planner's settings (default ``PlannerConfig()``);
    robot_radius [m]: a robot is a disc of this radius, for the static discs and the other robots
    alike (the planner's clearance margin is shifted by ``robot_radius - ROBOT_RADIUS``).
    The padded states take each robot's start z as altitude; a path ends exactly at (its start and)
    its goal's x, y.

    Raises ValueError on shapes that do not match, and when a returned path has more states than
    ``max_states`` (a path cannot be shortened without changing it: raise ``max_states``).
    """
    began = time.perf_counter()
    static_map = scenario_map(scenario)[0] if isinstance(scenario, str) else scenario
    positions = np.asarray(positions, np.float64)
    goals = np.asarray(goals, np.float64)
    seeds = np.asarray(seeds)
    if positions.ndim != 3 or positions.shape[2] != 3:
        raise ValueError(f"positions: shape {positions.shape} is not (B, k, 3)")
    runs, robots, _ = positions.shape
    if goals.shape != (robots, 3):
        raise ValueError(f"goals: shape {goals.shape} is not (k, 3) = ({robots}, 3) like positions {positions.shape}")
    if seeds.shape != (runs,) or not np.issubdtype(seeds.dtype, np.integer):
        raise ValueError(f"seeds: shape {seeds.shape} dtype {seeds.dtype} is not ({runs},) integer (uint32)")
    if max_states < 2:
        raise ValueError(f"max_states: {max_states} is not >= 2 (a path holds its start and its goal)")
    if not robot_radius > 0:
        raise ValueError(f"robot_radius: {robot_radius} is not > 0")
    config = PlannerConfig() if config is None else config
    config = dataclasses.replace(config, margin=config.margin + (robot_radius - ROBOT_RADIUS))
    problems = []
    for run in range(runs):
        for robot in range(robots):
            others = np.delete(positions[run, :, :2], robot, axis=0)
            disc_map = with_robot_discs(static_map, others, robot_radius)
            problems.append(PlanProblem(disc_map, positions[run, robot, :2], goals[robot, :2], None))
    results = plan_many(weights, problems, config, key_data=plan_keys(seeds, robots).reshape(runs * robots, 2))
    states = np.zeros((runs, robots, max_states, 3))
    mask = np.zeros((runs, robots, max_states), bool)
    planned = np.zeros((runs, robots), bool)
    reasons = [["" for _ in range(robots)] for _ in range(runs)]
    for index, result in enumerate(results):
        run, robot = divmod(index, robots)
        altitude = positions[run, robot, 2]
        if result.success:
            if result.path.shape[0] > max_states:
                raise ValueError(
                    f"max_states: run {run} (seed {int(seeds[run])}) robot {robot}: the plan has "
                    f"{result.path.shape[0]} states, more than max_states={max_states}"
                )
            path = result.path
        else:  # hover at the start; the run must be counted as a planning failure
            path = positions[run, robot, None, :2]
            reasons[run][robot] = result.reason
        states[run, robot], mask[run, robot] = pad_path(path, max_states, dimension=3, altitude=altitude)
        planned[run, robot] = result.success
    return RunPlans(states, mask, planned, reasons, time.perf_counter() - began)
