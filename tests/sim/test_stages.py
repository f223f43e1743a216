"""The control step as named stages (lpjax.sim.stages) and the one loop driver (lpjax.sim.rollout.drive)."""

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import simulation_inputs
from lpjax.sensing import perception
from lpjax.sim import rollout, stages
from lpjax.studies import sensitivity

#: The stages' named scopes, in the order a control step runs them (lpjax.sim.stages' docstring).
STAGES = ("plan", "order", "perceive", "command", "track", "integrate", "score")


def two_robot_inputs(*overrides):
    """The intersection game (two robots, no static obstacles: compiles fast), 20 steps."""
    return simulation_inputs("scenario=intersection", "sim.steps=20", *overrides)


def op_name_segments(hlo_text: str) -> set[str]:
    """Every path segment of the ops' names (``metadata={op_name="jit(f)/plan/..."}``; a scope under
    vmap reads ``vmap(perceive)``)."""
    return {re.sub(r"^vmap\((.*)\)$", r"\1", segment)
            for name in re.findall(r'op_name="([^"]*)"', hlo_text) for segment in name.split("/")}


@pytest.mark.parametrize("order", ["sequential", "simultaneous"])
def test_compiled_step_names_its_stages(order):
    """A jitted control step's HLO names every stage in its ops' names (jax.named_scope: what a profile
    shows)."""
    _, scenario, config, params = two_robot_inputs(f"sim.order={order}")
    carry = rollout.initial_carry(scenario.starts, config, 0, scenario.goals)
    lowered = jax.jit(lambda c: rollout.control_step(c, scenario, params, config)).lower(carry)
    segments = op_name_segments(lowered.as_text(dialect="hlo", debug_info=True))
    missing = [stage for stage in STAGES if stage not in segments]
    assert not missing, missing


def test_traced_rollout_and_rollout_end_in_the_same_states():
    """The gradient mode's loop (the scan, each step under jax.checkpoint, a per-step trace) and the
    rollout's (the early-exit while_loop) drive the same control step: the same final states, bit for
    bit, and the trace's last row is the final state."""
    _, scenario, config, params = two_robot_inputs("mc.init_noise=0.05")
    assert config.sim.early_exit and not config.relax
    positions = scenario.starts + jnp.asarray([[0.03, -0.02, 0.0], [-0.01, 0.04, 0.0]], scenario.starts.dtype)

    def both(positions):
        _, states, _ = rollout.rollout(positions, scenario, params, config)
        return states, sensitivity.traced_rollout(positions, scenario, params, config)

    states, trace = jax.jit(both)(positions)
    assert trace.position.shape == (config.sim.steps, 2, 3)
    np.testing.assert_array_equal(trace.position[-1], states.position)
    np.testing.assert_array_equal(trace.velocity[-1], states.velocity)
    assert float(jnp.max(jnp.abs(trace.position[-1] - positions))) > 0.02  # the robots moved (from rest)


def test_drive_keeps_the_record_or_the_per_step_output():
    """drive: the records with config.record, the per-step output when given, nothing from the early-exit loop."""
    _, scenario, config, params = two_robot_inputs("sim.steps=6")
    recording = dataclasses.replace(config, record=True)
    carry = rollout.initial_carry(scenario.starts, config, 0, scenario.goals)

    def step(c, cfg=config):
        return rollout.control_step(c, scenario, params, cfg)

    end, records = jax.jit(lambda c: rollout.drive(c, lambda x: step(x, recording), recording))(carry)
    assert records.position.shape == (6, 2, 3) and int(end.step) == 6
    np.testing.assert_array_equal(records.position[-1], end.states.position)
    per_step = jax.jit(lambda c: rollout.drive(c, step, config, per_step=lambda before, after: before.step))(carry)[1]
    np.testing.assert_array_equal(per_step, np.arange(6))
    early_end, nothing = jax.jit(lambda c: rollout.drive(c, step, config))(carry)
    assert nothing is None
    np.testing.assert_array_equal(early_end.states.position, end.states.position)


def test_perception_settings_follow_the_method():
    """Perception reads the constraint's rows only for a method that builds its constraint from them."""
    _, _, config, _ = two_robot_inputs("cbf.barrier=multi", "cbf.neighbor_motion=velocity")
    settings = stages.perception_settings(config)
    assert (settings.barrier, settings.neighbor_motion, settings.search) == ("multi", "velocity", config.sim.nearest)
    blind = stages.perception_settings(dataclasses.replace(config, method="orca"))
    assert (blind.barrier, blind.neighbor_motion) == ("nearest", "none")
    hash(settings)  # static: a jit cache key
    with pytest.raises(ValueError, match="needs fidelity.derivatives=analytic"):
        perception.PerceptionSettings(barrier="softmin", derivatives="quadratic_fit")
    with pytest.raises(ValueError, match="cbf.barrier"):
        perception.PerceptionSettings(barrier="nearest_two")
