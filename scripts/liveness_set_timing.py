"""What ``liveness.rule=set`` costs per control step: ``python scripts/liveness_set_timing.py
[--chunk C] [--warm W] [--steps S] [--circle K] [overrides...]``.

For a vmapped chunk of C runs of the composed config (default: the crowd), the states after W
control steps of the pairwise rule (robots moving, pairs flagged) are the inputs of a ``lax.scan``
of S iterations of (a) LivePoint's liveness step alone and (b) the whole control step, once with
each rule. Each figure is the minimum of ``--repeat`` timed calls after a compile call (the
machine may be shared). ``--circle K``: K robots evenly on a circle of radius 0.25 K / pi m (about
0.5 m apart), each going to the antipodal point, no obstacles (given as scenario.starts/goals).
Also prints how many pairs were flagged and the projection's active-set iterations at those states.
"""

from __future__ import annotations

import argparse
import math
import time

import jax
import jax.numpy as jnp
import numpy as np


def circle(k: int) -> list[str]:
    radius = 0.25 * k / math.pi
    angles = 2 * math.pi * np.arange(k) / k
    starts = [[round(radius * math.cos(a), 6), round(radius * math.sin(a), 6)] for a in angles]
    goals = [[-x, -y] for x, y in starts]
    return ["scenario=crowd", f"scenario.starts={starts}".replace(" ", ""), f"scenario.goals={goals}".replace(" ", "")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chunk", type=int, default=64)
    parser.add_argument("--warm", type=int, default=40)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--circle", type=int, default=0)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    overrides = (circle(args.circle) if args.circle else ["scenario=crowd"]) + list(args.overrides)

    from lpjax.engine import batching
    from lpjax.liveness import robot_set as liveness_set
    from lpjax.sim import rollout
    from lpjax.sweep import executor as sweep
    from lpjax.sim.from_config import scenario_from_config, sim_config_from_config, sim_params_from_config
    from lpjax.controllers import livepoint
    from lpjax.scenarios.scene import initial_positions, run_seed
    from lpjax.sim.types import replaced

    (cfg, _), = sweep.compose_points([sweep.GridPoint(overrides, {})])
    scenario = scenario_from_config(cfg)
    base = sim_config_from_config(cfg)
    params = batching.stack_params([sim_params_from_config(cfg)], [args.chunk])
    seeds = jnp.asarray([run_seed(0, i) for i in range(args.chunk)], jnp.uint32)
    k = base.num_robots
    positions = jax.vmap(lambda s: initial_positions(scenario.starts, s, jnp.asarray(0.02, scenario.starts.dtype),
                                                     jnp.asarray(False)))(seeds)
    pairwise = replaced(base, {"liveness.rule": "pairwise"})

    def warm(pos, p):
        carry = rollout.initial_carry(pos, pairwise)
        return jax.lax.scan(lambda c, _: rollout.control_step(c, scenario, p, pairwise), carry, None,
                            length=args.warm)[0]

    carries = jax.jit(jax.vmap(warm))(positions, params)
    moving = jnp.ones((k,), bool)

    def stats(carry, p):
        flag = livepoint._flags_and_roles(carry.states, moving, p, pairwise)[0]
        speed = jnp.linalg.norm(carry.states.velocity, axis=-1)
        projection = liveness_set.project(speed, flag, p.liveness.zeta)
        return jnp.sum(flag) // 2, projection.iterations, projection.converged

    pairs, iterations, converged = map(np.asarray, jax.jit(jax.vmap(stats))(carries, params))
    print(f"chunk={args.chunk} robots={k} after {args.warm} steps: flagged pairs per run mean {pairs.mean():.1f} "
          f"max {pairs.max()}; projection iterations mean {iterations.mean():.1f} max {iterations.max()}; "
          f"converged {converged.mean():.0%}  jax {jax.__version__} {jax.devices()[0]}")

    def timed(part):
        def loop(carry, p):
            def body(c, _):
                out = part(c, p)
                eps = sum(jnp.sum(x) for x in jax.tree.leaves(out)) * 0  # keeps the part inside the loop
                return c._replace(states=c.states._replace(position=c.states.position + eps)), None
            return jax.lax.scan(body, carry, None, length=args.steps)[0].states.position

        fn = jax.jit(jax.vmap(loop))
        fn(carries, params).block_until_ready()
        best = np.inf
        for _ in range(args.repeat):
            start = time.perf_counter()
            fn(carries, params).block_until_ready()
            best = min(best, time.perf_counter() - start)
        return best / args.steps

    for rule in liveness_set.RULES:
        config = replaced(base, {"liveness.rule": rule})
        step = timed(lambda c, p: livepoint.liveness_step(c.states, moving, (), p, config)[0].speed_factor)
        whole = timed(lambda c, p: rollout.control_step(c, scenario, p, config)[0].states)
        print(f"rule={rule:8s} liveness step {step * 1e3:9.3f} ms per chunk step ({step / args.chunk * 1e6:8.2f} us "
              f"per run step); whole control step {whole * 1e3:9.3f} ms ({whole / args.chunk * 1e6:8.2f} us per run step)")


if __name__ == "__main__":
    main()
