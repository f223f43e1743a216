"""Single (the paper's single-agent Depth-CBF): robot ``controller.replayed_robot`` is a
pre-programmed moving sphere that replays its own trajectory from the same run under LoL
(simulated on after a collision); the other robot flies LoL's controller.

The rollout treats the replayed robot as scripted (``SimConfig.replayed_robot``): it is not
controlled, not scored for arrival or speed, and its state after each step is the recording's.
This module only fills the recording in (:func:`prepare`) and requires a replayed robot
(:func:`validate`).
"""

from __future__ import annotations

import dataclasses

from lpjax.config.schema import ConfigError, error_line
from lpjax.controllers import lol
from lpjax.sim.types import RunInputs, SimConfig, replaced


def replay_source(config: SimConfig) -> SimConfig:
    """The run whose trajectory the replayed robot follows: the same run under LoL, simulated on
    after a collision, trajectories kept."""
    return replaced(config, {"method": "lol", "controller.liveness": False, "replayed_robot": -1, "record": True,
                             "fidelity.stop_at_collision": False})


def prepare(positions, scenario, params, config: SimConfig, inputs: RunInputs, rollout) -> RunInputs:
    """Simulate the run's LoL rollout (``rollout``: :func:`lpjax.sim.rollout.rollout`) and keep its
    positions and velocities (T, k, 3) as the replay."""
    _, _, source = rollout(positions, scenario, params, replay_source(config), inputs)
    return inputs._replace(replay_position=source.position, replay_velocity=source.velocity)


def validate(data: dict) -> None:
    """Single needs a replayed robot (``controller.replayed_robot`` >= 0)."""
    replayed, robots = data["controller"]["replayed_robot"], len(data["scenario"]["starts"])
    if replayed < 0:
        raise ConfigError(error_line("controller.replayed_robot", replayed,
                                     f"a robot index in [0, {robots}) with controller.method=single"))


# LoL's controller and flags, with the replay; liveness_step "none", not LoL's "removed": the
# report's note on LoL's ablation (a robot-robot contact without the liveness step) is not about
# Single, where one robot of the pair is scripted.
CONTROLLER = dataclasses.replace(lol.CONTROLLER, name="single", prepare=prepare, validate=validate,
                                 replays_robot=True, liveness_step="none",
                                 doc="one robot replays its LoL trajectory, the other flies LoL (Single)")
