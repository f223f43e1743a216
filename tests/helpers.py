"""Shared test helpers: composing the packaged Hydra config."""

from hydra import compose, initialize_config_module

from lpjax.sim import from_config as config_lib


def compose_config(*overrides: str):
    with initialize_config_module("lpjax.conf", version_base=None):
        cfg = compose("config", overrides=list(overrides))
    config_lib.validate(cfg)
    return cfg


def simulation_inputs(*overrides: str):
    """The composed config and what the simulator takes from it: (cfg, Scenario, SimConfig, SimParams)."""
    cfg = compose_config(*overrides)
    return (cfg, config_lib.scenario_from_config(cfg), config_lib.sim_config_from_config(cfg),
            config_lib.sim_params_from_config(cfg))


def robot_command(robot, state, view_positions, present, speed_factor, reference_time, stale_start, scenario, params,
                  config, velocity_command=None):
    """Thrust, moment and diagnostics of one robot's turn (:func:`lpjax.sim.rollout.robot_command`: perceive,
    command, track) with the joint plan the step would hand it: LivePoint's liveness ``speed_factor``
    on its reference speed, or ORCA's ``velocity_command`` (2,) for it. ``reference_time`` [s]: the
    shared clock at its turn; ``stale_start`` (3,): its position one step earlier."""
    import jax.numpy as jnp

    from lpjax.sim import rollout
    from lpjax.controllers import livepoint
    from lpjax.controllers.base import Plan, RobotView

    k, dtype = view_positions.shape[0], state.position.dtype
    if config.method == "orca":
        data = jnp.zeros((k, 2), dtype).at[robot].set(velocity_command)
    else:
        data = livepoint.no_liveness(k, dtype)._replace(speed_factor=jnp.full((k,), speed_factor, dtype))
    view = RobotView(jnp.asarray(robot), state, view_positions, jnp.zeros_like(view_positions), present,
                     jnp.asarray(reference_time, dtype), stale_start)
    plant_input, diagnostics, _ = rollout.robot_command(view, Plan(data, jnp.asarray(False)), (), scenario, params,
                                                        config)
    return plant_input.thrust, plant_input.moment, diagnostics
