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

The method's own data sits in generic slots of the shared pytrees, filled from its hooks by
:mod:`lpjax.sim.from_config` (which names no method):

- ``static_config(cfg) -> hashable`` (a frozen dataclass, or ``()``): ``SimConfig.method_config``,
  what selects code paths or shapes (ORCA's neighbour slots, the MPC's horizon); each distinct value
  compiles its own program;
- ``dynamic_params(cfg, dtype) -> pytree of arrays`` (or ``()``): ``SimParams.method_params``,
  traced, so a sweep over them shares one program (RVO2's agent parameters, the MPC's weights,
  MPNet's lookahead);
- ``scenario_setup(cfg, scenario, centers, radii, dtype) -> pytree`` (or ``()``): ``Scenario.method``,
  the method's own view of the static spheres (ORCA's polygons, the MPC's discs);
- ``host_inputs(cfg, scenario, centers, radii)``: a per-chunk function on the host that computes
  :class:`lpjax.sim.types.RunInputs` (MPNet's plans, in ``RunInputs.method``), and
  ``prepare(positions, scenario, params, config, inputs, rollout)``, which fills a run's inputs
  inside the program (the Single baseline's replayed trajectory, from the same run under LoL).

Validation asks the method too (:func:`lpjax.config.schema.validate` names no method):
``validate(data) -> None`` raises :class:`lpjax.config.schema.ConfigError` (one line) for a
combination of keys the method refuses, and the capability flags (``planar_only``,
``reads_point_cloud``, ``point_cloud_cbf``, ``liveness_step``, ``replays_robot``) drive the shared
rules and what :mod:`lpjax.sweep.report` says about the runs.

Adding a controller touches these files and no other:

1. ``lpjax/controllers/<name>.py``: ``CONTROLLER = Controller(name="<name>", command=..., ...)`` with
   the hooks and flags it needs (its static config and parameter subtrees defined there too);
2. ``lpjax/controllers/__init__.py``: ``"<name>": "<name>"`` in :data:`lpjax.controllers.MODULES`
   (which makes it a valid ``controller.method``), or :func:`lpjax.controllers.register` at run time;
3. ``conf/controller/<name>.yaml``: ``controller.name`` and ``controller.method: <name>``;
4. only if it has configuration keys of its own: their declarations in
   ``lpjax/config/schema.py`` (the table of every key), read by its ``static_config`` /
   ``dynamic_params`` hooks;
5. its row in ``docs/architecture.md``'s table of controllers.

The rollout, the shared types, the schema's rules and the report stay as they are
(tests/controllers/test_new_controller.py defines one in a test).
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


def no_config(cfg) -> tuple:
    """The static config subtree of a method without static settings of its own."""
    return ()


def no_params(cfg, dtype) -> tuple:
    """The dynamic parameter subtree of a method without parameters of its own."""
    return ()


def no_scenario_data(cfg, scenario, centers, radii, dtype) -> tuple:
    """The scenario data of a method that reads the shared scenario only."""
    return ()


def no_rules(data: dict) -> None:
    """The validate hook of a method that refuses no combination of keys."""
    return None


#: ``Controller.liveness_step``'s values (see :class:`Controller`).
LIVENESS_STEPS = ("none", "optional", "removed")


@dataclasses.dataclass(frozen=True)
class Controller:
    """A control method (see the module docstring for when each function is called).

    Hooks: ``command`` (required), ``joint``, ``init(config, dtype)`` (the controller carry of all
    robots, leading axis k), ``joint_init(config, dtype)`` (the joint stage's run-level carry, one
    for the run, not per robot), ``substep_filter``, ``prepare``, ``host_inputs``; and the method's
    data: ``static_config(cfg)`` -> ``SimConfig.method_config`` (hashable), ``dynamic_params(cfg,
    dtype)`` -> ``SimParams.method_params`` (arrays), ``scenario_setup(cfg, scenario, centers (M, 3),
    radii (M,) [m], dtype)`` -> ``Scenario.method``; ``validate(data)``: raises
    :class:`lpjax.config.schema.ConfigError` with one line for a combination the method refuses
    (``data``: the composed config as plain dicts, every key already checked on its own).

    Capabilities (static; read by perception, validation and the report, never by the method name):

    - ``reads_barrier_derivatives``: the command uses the barrier's gradient and Hessian, so
      perception computes them as ``fidelity.derivatives`` says (else only h and the clearance, for
      the metrics, from the nearest point);
    - ``reads_point_cloud``: the command sees the obstacles only through the sensed point cloud, so
      a ray sensor (``sensor=lidar|depth_camera``) can feed it; a method without it plans from the
      true obstacles and flies with ``sensor=exact`` only;
    - ``point_cloud_cbf``: its safety is the point-cloud barrier h = min |q - p|^2 - delta^2
      (``cbf.*``): the report sets contacts against ``cbf.delta``;
    - ``planar_only``: it plans in the plane z = 0 (ORCA, MPC-CBF, MPNet), so a scenario whose
      starts or goals leave it is refused;
    - ``liveness_step``: ``"optional"``: it has LivePoint's liveness step, on while
      ``controller.liveness`` (the only methods where ``controller.liveness``, ``liveness.hold`` and
      ``liveness.rule`` may be set); ``"removed"``: it is LivePoint's controller with the step taken
      out (the paper's LoL ablation; the report says so beside robot-robot contacts); ``"none"``;
    - ``replays_robot``: ``controller.replayed_robot`` may name a robot that replays a recorded
      trajectory (Single; the rollout treats that robot as scripted);
    - ``host_plans`` (from ``host_inputs``): it needs host-side plans before the rollout.
    """

    name: str
    command: Callable[..., Command]
    joint: Callable[..., Plan] = no_plan
    init: Callable[..., Any] = no_carry
    joint_init: Callable[..., Any] = no_carry
    static_config: Callable[[Any], Any] = no_config
    dynamic_params: Callable[[Any, Any], Any] = no_params
    scenario_setup: Callable[..., Any] = no_scenario_data
    validate: Callable[[dict], None] = no_rules
    reads_barrier_derivatives: bool = False
    reads_point_cloud: bool = False
    point_cloud_cbf: bool = False
    planar_only: bool = False
    liveness_step: str = "none"
    replays_robot: bool = False
    substep_filter: Callable[..., Callable[[QuadState], QuadState] | None] | None = None
    prepare: Callable[..., Any] | None = None
    host_inputs: Callable[..., Any] | None = None
    doc: str = ""

    def __post_init__(self):
        if self.liveness_step not in LIVENESS_STEPS:
            raise ValueError(f"Controller {self.name!r}: liveness_step {self.liveness_step!r} is not one of "
                             f"{LIVENESS_STEPS}")

    @property
    def host_plans(self) -> bool:
        """Whether the method needs host-side plans (its ``host_inputs``) before the rollout."""
        return self.host_inputs is not None

    def perception_derivatives(self, config) -> str:
        """How perception differentiates the barrier for this method under ``config``."""
        return config.fidelity.derivatives if self.reads_barrier_derivatives else "analytic"


def constraint_flags(active: Array | bool = False, feasible: Array | bool = True) -> tuple[Array, Array]:
    return jnp.asarray(active), jnp.asarray(feasible)
