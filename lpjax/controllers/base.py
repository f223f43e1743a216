"""The controller interface: what the rollout asks of a control method, and what it gets back.

A method is a :class:`Controller`: a frozen bundle of pure functions, registered by name in
:mod:`lpjax.controllers` (``controller.method`` in the config). Each control step the rollout

1. calls ``joint(step, scenario, params, config) -> Plan`` once, from the step-start states of all
   robots: the part a method computes for every robot at once (LivePoint's liveness step, ORCA's
   velocities from RVO2's simultaneous update); the default plans nothing. The joint stage has its
   own run-level carry: ``joint_init(config, dtype)`` makes it at the start of a run, ``joint``
   reads it as ``step.carry`` and returns the next one as ``Plan.carry`` (LivePoint's held
   liveness pairs with ``liveness.hold``; ``()`` by default, and then nothing is carried);
2. then, for each robot at its turn (the configured order), builds its :class:`RobotView` and its
   :class:`lpjax.sensing.perception.Perception` and calls
   ``command(view, seen, plan, carry, scenario, params, config, inputs) -> Command``: the force
   (3,) [N] the robot should produce, whether a constraint shaped it, and the robot's next
   controller carry (the MPC's warm start; ``()`` for stateless methods);
3. tracks the force (:func:`lpjax.dynamics.tracking.force_tracking`) and integrates the plant, applying
   ``substep_filter`` after every sub-step where a method asks for one (the released code's
   velocity-state liveness perturbation).

Host-side hooks run before anything is traced: ``scenario_setup(cfg, scenario)`` adds the method's
own view of the scenario (ORCA's polygons, the MPC's discs), ``host_inputs(cfg, scenario)`` returns
a per-chunk function that computes :class:`lpjax.sim.types.RunInputs` (MPNet's plans), and
``prepare(positions, scenario, params, config, inputs, rollout)`` fills a run's inputs inside the
program (the Single baseline's replayed trajectory, from the same run under LoL).

The rollout never asks which method it runs: a new method is a new module with one
:class:`Controller`, a line in the registry and a YAML file in ``conf/controller/``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax.numpy as jnp
from jax import Array

from lpjax.dynamics.plant import QuadState


class StepView(NamedTuple):
    """The step-start view of one run (k robots) that ``joint`` reads.

    states: every robot's state (leading axis k); moving (k,) bool: present (not arrived) and the
    run still running; controlled (k,) bool: moving and flown by the method (a replayed robot is
    not); running () bool; step () int: the control step index; carry: the joint stage's carry
    from the previous step (``Controller.joint_init`` at the first; ``()`` if the method keeps none);
    presence (k,) in (0, 1]: with ``SimConfig.relax`` how far each robot has faded after its arrival
    (:func:`lpjax.sim.relax.presence`), else None.
    """

    states: QuadState
    moving: Array
    controlled: Array
    running: Array
    step: Array
    carry: Any = ()
    presence: Any = None


class RobotView(NamedTuple):
    """What robot ``robot`` knows at its turn of a control step.

    robot () int; state: its own state; positions (k, 3) [m]: where it sees every robot (stale or
    fresh, ``fidelity.stale_neighbors``); velocities (k, 3) [m/s]: the robots' current velocities
    (in sequential order, those before it have moved); present (k,) bool: robots not arrived;
    clock () [s]: the paper's shared clock at its turn; previous_position (3,) [m]: its position at
    the start of the previous step.
    """

    robot: Array
    state: QuadState
    positions: Array
    velocities: Array
    present: Array
    clock: Array
    previous_position: Array


class Plan(NamedTuple):
    """``joint``'s output for one step: ``data`` (the method's own pytree, leading axis k where it is
    per robot) and ``activated`` () bool, whether the method intervened this step (LivePoint: a pair
    was flagged by the liveness step), counted in the ``liveness_activations`` metric; ``carry``:
    the joint stage's next carry (same structure as ``StepView.carry``; ``()`` if none)."""

    data: Any
    activated: Array
    carry: Any = ()


class Command(NamedTuple):
    """``command``'s output for one robot: ``force`` (3,) [N] in the world frame, to be tracked;
    ``constraint_active`` () bool (a safety constraint shaped it); ``constraint_feasible`` () bool
    (false: the method had to relax or could not meet its constraint); ``carry``: the robot's next
    controller carry."""

    force: Array
    constraint_active: Array
    constraint_feasible: Array
    carry: Any


def no_plan(step: StepView, scenario, params, config) -> Plan:
    """The joint stage of a method that plans nothing for all robots at once."""
    return Plan((), jnp.asarray(False))


def no_carry(config, dtype) -> Any:
    """The controller carry of a stateless method."""
    return ()


@dataclasses.dataclass(frozen=True)
class Controller:
    """A control method (see the module docstring for when each function is called).

    ``reads_barrier_derivatives``: the method's command uses the barrier's gradient and Hessian, so
    perception computes them as ``fidelity.derivatives`` says (else only h and the clearance, for
    the metrics, from the nearest point). ``init(config, dtype)``: the controller carry of all robots
    (leading axis k). ``joint_init(config, dtype)``: the joint stage's run-level carry (one for the
    run, not per robot).
    """

    name: str
    command: Callable[..., Command]
    joint: Callable[..., Plan] = no_plan
    init: Callable[..., Any] = no_carry
    joint_init: Callable[..., Any] = no_carry
    reads_barrier_derivatives: bool = False
    substep_filter: Callable[..., Callable[[QuadState], QuadState] | None] | None = None
    prepare: Callable[..., Any] | None = None
    scenario_setup: Callable[..., Any] | None = None
    host_inputs: Callable[..., Any] | None = None
    doc: str = ""

    def perception_derivatives(self, config) -> str:
        """How perception differentiates the barrier for this method under ``config``."""
        return config.derivatives if self.reads_barrier_derivatives else "analytic"


def constraint_flags(active: Array | bool = False, feasible: Array | bool = True) -> tuple[Array, Array]:
    return jnp.asarray(active), jnp.asarray(feasible)
