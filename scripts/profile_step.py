"""Where a control step's time goes: ``python scripts/profile_step.py [--chunk C] [--steps S] [overrides...]``.

Times, for a vmapped chunk of C runs of the composed config (default: the doorway game), a
``lax.scan`` of S iterations of: the whole control step; each robot's perception + command
(distance pass, barrier, nominal, QP, tracking); the distance pass alone (squared distances to
the perceived cloud and the nearest point); and the plant's sub-stepped RK4 alone. Each figure is
the minimum of ``--repeat`` timed calls after a compile call (the machine may be shared).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chunk", type=int, default=256)
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()

    from lpjax import controllers
    from lpjax.barriers import point_cloud as barrier
    from lpjax.engine import batching
    from lpjax.sensing import perception
    from lpjax.sim import rollout
    from lpjax.sweep import executor as sweep
    from lpjax.controllers.base import RobotView, StepView
    from lpjax.sim.from_config import scenario_from_config, sim_config_from_config, sim_params_from_config
    from lpjax.dynamics.plant import advance
    from lpjax.scenarios.scene import initial_positions, run_seed

    (cfg, _), = sweep.compose_points([sweep.GridPoint(list(args.overrides), {})])
    scenario = scenario_from_config(cfg)
    config = sim_config_from_config(cfg)
    params = batching.stack_params([sim_params_from_config(cfg)], [args.chunk])
    seeds = jnp.asarray([run_seed(0, i) for i in range(args.chunk)], jnp.uint32)
    k = config.num_robots
    # states after a few control steps, so the robots are moving
    positions = jax.vmap(lambda s: initial_positions(scenario.starts, s, jnp.asarray(0.02, scenario.starts.dtype),
                                                     jnp.asarray(False)))(seeds)

    def warm(pos, p):
        carry = rollout.initial_carry(pos, config)
        carry, _ = jax.lax.scan(lambda c, _: rollout.control_step(c, scenario, p, config), carry, None, length=5)
        return carry

    carries = jax.jit(jax.vmap(warm))(positions, params)
    present = jnp.ones((k,), bool)
    ones = jnp.ones((k,), scenario.starts.dtype)

    def full(carry, p):
        return rollout.control_step(carry, scenario, p, config)[0].states

    def commands(carry, p):
        # the controller's joint plan of the step, then each robot's perceive + command + track
        step = StepView(carry.states, present, present, jnp.asarray(True), carry.step)
        plan = controllers.get(config.method).joint(step, scenario, p, config)

        def one(r):
            state = jax.tree.map(lambda x: x[r], carry.states)
            view = RobotView(jnp.asarray(r), state, carry.states.position, carry.states.velocity, present,
                             jnp.zeros((), ones.dtype), state.position)
            robot_carry = jax.tree.map(lambda x: x[r], carry.controller)
            return rollout.robot_command(view, plan, robot_carry, scenario, p, config)[:2]

        return [one(r) for r in range(k)]

    def distances_direct(carry, p):
        out = []
        for r in range(k):
            cloud = perception.perceived_cloud(r, carry.states.position, present, scenario, p.sensor.robot_radius)
            d2 = barrier.squared_distances(carry.states.position[r], cloud)
            out.append(barrier.nearest_point(carry.states.position[r], cloud, d2))
        return out

    def distances_matmul(carry, p):
        return [perception.perceived_nearest(r, carry.states.position[r], carry.states.position, present, scenario,
                                          p.sensor.robot_radius, "matmul")
                for r in range(k)]

    def plant(carry, p):
        thrust = p.plant.mass * p.plant.gravity
        return [advance(jax.tree.map(lambda x: x[r], carry.states), thrust, jnp.zeros(3, thrust.dtype), p.plant,
                        config.sim.substeps, config.fidelity.planar_clamp) for r in range(k)]

    def timed(part):
        def loop(carry, p):
            def body(c, _):
                out = part(c, p)
                # feed a dependency back so nothing is hoisted out of the loop
                eps = sum(jnp.sum(x) for x in jax.tree.leaves(out)) * 0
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

    parts = {"control step (all)": full, "perception + command (k robots)": commands,
             "nearest point, direct (k robots)": distances_direct,
             "nearest point, matmul (k robots)": distances_matmul,
             f"plant: {config.sim.substeps} RK4 sub-steps (k robots)": plant}
    total = None
    print(f"chunk={args.chunk} robots={k} cloud={scenario.static_cloud.points.shape[0]}+"
          f"{(k - 1) * scenario.robot_sphere_unit.shape[0]} points  jax {jax.__version__} {jax.devices()[0]}")
    for name, part in parts.items():
        per_step = timed(part)
        total = per_step if total is None else total
        print(f"{name:45s} {per_step * 1e3:9.3f} ms per chunk step  {100 * per_step / total:5.1f} %"
              f"  {per_step / args.chunk * 1e6:8.2f} us per run step")


if __name__ == "__main__":
    main()
