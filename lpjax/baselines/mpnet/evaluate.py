"""Measure MPNet's planning success on held-out generated maps and on the scenarios.

    python -m lpjax.baselines.mpnet.evaluate --problems 200 --seed 1 --scenario-trials 50

Held-out problems: one start/goal pair (free, >= 1.5 m apart) on each of ``--problems`` maps of
seed ``--seed`` (training used seed 0 by default: different maps). RRT* (the expert, same settings
as training) is run on the same problems to tell solvable from unsolvable ones. A success is a
returned path that passes the exact float64 segment-disc check; "blocked" problems are those whose
straight start-goal segment is not free (the non-trivial ones).

Scenarios (doorway, intersection): each robot plans from its start to its goal with the other robot a
static disc (r = 0.1 m) at its start, ``--scenario-trials`` times with different dropout seeds.

Rollout plans (``--runs N``): runs 1..N of ``--mc-seed`` as a sweep draws them (``run_seed``, starts
jittered by ``initial_positions`` with ``--init-noise``), planned by
:func:`~lpjax.baselines.mpnet.run_plans.plan_runs` in chunks of ``--chunk`` runs after one warm-up
chunk: robots and runs planned, the failure reasons, the longest path, the planning time per plan.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import numpy as np

from lpjax.baselines.mpnet.collision import segments_clearance_np
from lpjax.baselines.mpnet.data import inflated_radii, make_maps_and_problems, solve_with_rrt_star
from lpjax.scenarios.scene import run_seed
from lpjax.baselines.mpnet.maps import scenario_map, with_robot_discs
from lpjax.baselines.mpnet.planner import PlannerConfig, load_weights, plan, plan_for_robot
from lpjax.baselines.mpnet.rrt_star import RRTStarConfig
from lpjax.baselines.mpnet.run_plans import plan_runs, start_positions


def held_out(weights, seed: int, problems: int, config: PlannerConfig, rrt_iterations: int) -> dict:
    disc_maps, cases = make_maps_and_problems(seed, problems, 1)
    rrt = solve_with_rrt_star(seed, disc_maps, cases, RRTStarConfig(iterations=rrt_iterations), margin=0.0)
    rows = []
    began = time.perf_counter()
    for i, (case, expert) in enumerate(zip(cases, rrt)):
        disc_map = disc_maps[case.map_index]
        radii = inflated_radii(disc_map)[disc_map.mask]
        centers = disc_map.centers[disc_map.mask]
        blocked = segments_clearance_np(case.start[None], case.goal[None], centers, radii)[0] < 0
        result = plan(weights, disc_map, case.start, case.goal, jax.random.key(i), config)
        rows.append((result.success, expert is not None, bool(blocked), result.rounds))
    seconds = time.perf_counter() - began
    success, solvable, blocked, rounds = (np.array(c) for c in zip(*rows))
    return {
        "problems": problems,
        "success": int(success.sum()),
        "rrt_star_solved": int(solvable.sum()),
        "success_of_rrt_solved": int((success & solvable).sum()),
        "blocked": int(blocked.sum()),
        "success_of_blocked": int((success & blocked).sum()),
        "mpnet_solved_rrt_failed": int((success & ~solvable).sum()),
        "mean_replanning_rounds_of_successes": float(rounds[success].mean()) if success.any() else float("nan"),
        "seconds_per_plan": seconds / problems,
    }


def scenario_rates(weights, name: str, trials: int, config: PlannerConfig) -> dict:
    static_map, starts, goals = scenario_map(name)
    out = {}
    for robot in range(starts.shape[0]):
        others = np.delete(starts, robot, axis=0)
        keys = [jax.random.key(1000 * robot + t) for t in range(trials)]
        results = [plan_for_robot(weights, static_map, starts[robot], goals[robot], others, k, config) for k in keys]
        disc_map = with_robot_discs(static_map, others)
        for r in results:  # re-check every returned path
            if r.success:
                radii = inflated_radii(disc_map)[disc_map.mask]
                clearance = segments_clearance_np(r.path[:-1], r.path[1:], disc_map.centers[disc_map.mask], radii)
                assert clearance.min() >= 0, "a returned path collides"
        out[f"robot{robot}"] = {"trials": trials, "success": sum(r.success for r in results)}
    return out


def rollout_plan_rates(weights, name: str, runs: int, chunk: int, noise: float, mc_seed: int,
                       config: PlannerConfig) -> dict:
    import jax.numpy as jnp


    static_map, starts, goals = scenario_map(name)
    starts3, goals3 = np.c_[starts, np.zeros(len(starts))], np.c_[goals, np.zeros(len(goals))]
    seeds = np.array([run_seed(mc_seed, r) for r in range(1, runs + 1)], np.uint32)
    positions = start_positions(jnp.asarray(starts3, jnp.float32), seeds, np.full(runs, noise), np.zeros(runs, bool))
    plan_runs(weights, static_map, positions[:chunk], goals3, seeds[:chunk], config)  # warm-up: compile
    seconds, planned, lengths, reasons = 0.0, [], [], set()
    for first in range(0, runs, chunk):
        plans = plan_runs(weights, static_map, positions[first : first + chunk], goals3, seeds[first : first + chunk],
                          config)
        seconds += plans.plan_s
        planned.append(plans.planned)
        lengths.append(plans.mask.sum(-1)[plans.planned])
        reasons |= {reason for row in plans.reasons for reason in row if reason}
    planned = np.concatenate(planned)
    lengths = np.concatenate(lengths)
    return {
        "runs": runs, "chunk": chunk, "init_noise": noise,
        "robots_planned": int(planned.sum()), "robots": int(planned.size),
        "planned_per_robot": planned.sum(0).tolist(), "runs_all_planned": int(planned.all(1).sum()),
        "max_states": int(lengths.max()) if lengths.size else 0, "failure_reasons": sorted(reasons),
        "seconds_per_plan": seconds / planned.size,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m lpjax.baselines.mpnet.evaluate", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--problems", type=int, default=200)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--scenario-trials", type=int, default=50)
    parser.add_argument("--rrt-iterations", type=int, default=1000)
    parser.add_argument("--replan-rounds", type=int, default=PlannerConfig.replan_rounds)
    parser.add_argument("--weights", default=None)
    parser.add_argument("--runs", type=int, default=0, help="rollout plans of runs 1..RUNS (0: skip)")
    parser.add_argument("--chunk", type=int, default=26)
    parser.add_argument("--init-noise", type=float, default=0.02)
    parser.add_argument("--mc-seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.chunk < 1:
        parser.error(f"--chunk: {args.chunk} is not >= 1")
    if args.init_noise < 0:
        parser.error(f"--init-noise: {args.init_noise} is not >= 0")
    for name in ("problems", "scenario_trials", "rrt_iterations", "runs"):
        if getattr(args, name) < 0:
            parser.error(f"--{name.replace('_', '-')}: {getattr(args, name)} is not >= 0")
    weights = load_weights(args.weights)
    config = PlannerConfig(replan_rounds=args.replan_rounds)
    report = {"command": "python -m lpjax.baselines.mpnet.evaluate " + " ".join(sys.argv[1:] if argv is None else argv)}
    if args.problems:
        report["held_out"] = held_out(weights, args.seed, args.problems, config, args.rrt_iterations)
    if args.scenario_trials:
        for name in ("doorway", "intersection"):
            report[name] = scenario_rates(weights, name, args.scenario_trials, config)
    if args.runs:
        for name in ("doorway", "intersection"):
            report[f"{name}_rollout_plans"] = rollout_plan_rates(
                weights, name, args.runs, args.chunk, args.init_noise, args.mc_seed, config
            )
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
