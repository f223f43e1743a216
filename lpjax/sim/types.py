"""The simulator's three inputs besides the scenario: static configuration (:class:`SimConfig`,
hashable: each distinct value compiles its own program), dynamic parameters (:class:`SimParams`,
traced arrays: a sweep over them never recompiles) and per-run inputs computed before a rollout
(:class:`RunInputs`).

Both hold one tree per config section, each field named as its key (``config.cbf.barrier`` is the
key ``cbf.barrier``, ``params.liveness.thresh`` is ``liveness.thresh``): :mod:`lpjax.sim.from_config`
builds each section's tree from the schema's declarations (:data:`CONFIG_SECTIONS`,
:data:`PARAMS_SECTIONS`), so a stage reads its keys by their own names. ``SimConfig.method`` names
the controller (:mod:`lpjax.controllers`);
a method's own settings are its subtrees in the generic slots ``SimConfig.method_config``,
``SimParams.method_params`` and ``RunInputs.method``, which only the method reads (nothing here
names one).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping, NamedTuple

import jax.numpy as jnp
from jax import Array

from lpjax.config import choices, schema
from lpjax.config.choices import (  # noqa: F401 (re-exported: the choices of sim.order and fidelity.*)
    DERIVATIVES, ORDERS, PERTURBATIONS, REFERENCE_TRAJECTORIES, YIELDING_ROBOTS,
)
from lpjax.barriers.point_cloud import check_barrier_derivatives
from lpjax.dynamics.nominal import NominalGains
from lpjax.dynamics.plant import PlantParams
from lpjax.sensing.sensors import SensorConfig, SensorParams
from lpjax.dynamics.tracking import TrackingGains

# --- static: one frozen dataclass per config section, each field the key's own name ---------------


@dataclasses.dataclass(frozen=True)
class SimSettings:
    """``sim.*``'s static keys: steps (control steps per run), substeps (RK4 sub-steps per control
    step), order (:data:`ORDERS`), nearest (the nearest-point search, :data:`lpjax.config.choices.SEARCHES`:
    ``sim.nearest``'s or the gradient mode's ``indexed``), early_exit (stop a batch's loop once its runs
    have ended)."""

    steps: int = 400
    substeps: int = 20
    order: str = "sequential"
    nearest: str = "matmul"
    early_exit: bool = True


@dataclasses.dataclass(frozen=True)
class PlantConfig:
    """``plant.*``'s static key: model (:data:`lpjax.config.choices.PLANTS`), the rigid body with its force
    tracking or the point mass that takes the commanded force."""

    model: str = "quadrotor"


@dataclasses.dataclass(frozen=True)
class FidelityConfig:
    """``fidelity.*``'s static keys (where the paper and its released code differ; the paper's values):
    the reference, the barrier's derivatives and Hessian, force tracking's normalised desired y axis, the
    plant's planar clamp, stale neighbours, the liveness angle's fold and approach test, the liveness
    perturbation, the yielding robot, whether a collision stops the run."""

    reference_trajectory: str = "goal_velocity"
    derivatives: str = "analytic"
    hessian: str = "plane"
    normalize_desired_y: bool = True
    planar_clamp: bool = True
    stale_neighbors: bool = False
    liveness_fold: bool = True
    liveness_approaching_only: bool = True
    perturbation: str = "speed_reference"
    yielding_robot: str = "slower"
    stop_at_collision: bool = True


@dataclasses.dataclass(frozen=True)
class CbfConfig:
    """``cbf.*``'s static keys: what the constraint is built from (barrier) and its variants, read by
    perception and LivePoint's command (:mod:`lpjax.barriers`)."""

    barrier: str = "nearest"
    softmin_hessian: str = "obstacle"
    multi_count: int = 2
    robot_rows: int = 0
    multi_order: str = "distance"
    in_plane: bool = False
    sampling_margin: str = "none"
    infeasible: str = "least_violation"
    neighbor_motion: str = "none"


@dataclasses.dataclass(frozen=True)
class LivenessConfig:
    """``liveness.*``'s static keys: hold (:mod:`lpjax.liveness.hold`) and rule (pairwise or the
    k-robot set, :mod:`lpjax.liveness.robot_set`)."""

    hold: str = "none"
    detour: str = "none"
    rule: str = "pairwise"


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """``controller.*``'s static key read by a stage: liveness (apply LivePoint's liveness step). The
    method and the replayed robot pick what runs, and are :class:`SimConfig`'s own fields."""

    liveness: bool = True


#: SimConfig's section fields -> their dataclass; each field of one is the key ``<section>.<field>``
#: of :mod:`lpjax.config.schema` (tests/sim/test_trees.py checks both ways).
CONFIG_SECTIONS = {"sim": SimSettings, "plant": PlantConfig, "fidelity": FidelityConfig, "cbf": CbfConfig,
                   "liveness": LivenessConfig, "controller": ControllerConfig, "sensor": SensorConfig}

#: Keys whose values a SimConfig built or replaced directly (tests, scripts, the gradient mode) may
#: take beyond the schema's choices: ``sim.nearest`` also takes the gradient mode's ``indexed``.
EXTRA_CHOICES = {"sim.nearest": choices.SEARCHES}


def _check_section(section: str, tree) -> None:
    """Refuse a section value that its key's declaration refuses (:func:`lpjax.config.schema.value_error`:
    type, range, choices), as the schema refuses it on the command line; raises ValueError."""
    for field in dataclasses.fields(tree):
        key, value = f"{section}.{field.name}", getattr(tree, field.name)
        if key in EXTRA_CHOICES:
            problem = None if value in EXTRA_CHOICES[key] else f"one of {EXTRA_CHOICES[key]}"
        else:
            problem = schema.value_error(schema.KEYS[key], value)
        if problem is not None:
            raise ValueError(f"{key}: {value!r} is not {problem}")


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static settings: each distinct value compiles its own program (hashable).

    One tree per config section, each field named as its key (``config.cbf.barrier`` is ``cbf.barrier``):
    ``sim`` (:class:`SimSettings`), ``plant`` (:class:`PlantConfig`), ``fidelity`` (:class:`FidelityConfig`),
    ``cbf`` (:class:`CbfConfig`),
    ``liveness`` (:class:`LivenessConfig`), ``controller`` (:class:`ControllerConfig`), ``sensor`` (the
    sensor model and its static settings, :class:`lpjax.sensing.sensors.SensorConfig`). Besides them,
    what is derived or picks what runs: num_robots (from ``scenario.starts``); record (keep the
    trajectory); ``method`` (``controller.method``, a name in :data:`lpjax.controllers.METHODS`);
    ``method_config``: the method's own static subtree (``Controller.static_config``, hashable; ``()``
    for a method without one); replayed_robot (``controller.replayed_robot``: a robot that replays a
    recorded trajectory, read by the rollout as a scripted robot); relax (``sensitivity.relax``): the
    gradient mode's smooth liveness threshold, arrival and run end (:mod:`lpjax.sim.relax`; off: the
    simulator as it is).
    """

    num_robots: int
    sim: SimSettings = SimSettings()
    plant: PlantConfig = PlantConfig()
    fidelity: FidelityConfig = FidelityConfig()
    cbf: CbfConfig = CbfConfig()
    liveness: LivenessConfig = LivenessConfig()
    controller: ControllerConfig = ControllerConfig()
    sensor: SensorConfig = SensorConfig()
    record: bool = False
    method: str = "livepoint"
    method_config: Any = ()
    replayed_robot: int = -1
    relax: bool = False

    def __post_init__(self):
        for section in CONFIG_SECTIONS:
            if section != "sensor":  # SensorConfig checks itself
                _check_section(section, getattr(self, section))
        if self.liveness.rule == "set":  # the set rule's projection acts through the reference speed, per step
            for key, value, needed in (("liveness.hold", self.liveness.hold, "none"),
                                       ("fidelity.perturbation", self.fidelity.perturbation, "speed_reference"),
                                       ("sensitivity.relax", self.relax, False)):
                if value != needed:
                    raise ValueError(f"liveness.rule=set: needs {key}={needed} (got {value!r})")
        check_barrier_derivatives(self.cbf.barrier, self.fidelity.derivatives)
        try:  # the whole SimConfig is a static argument: the method's subtree must hash like the rest
            hash(self.method_config)
        except TypeError:
            raise ValueError(f"SimConfig.method_config of {self.method!r}: {self.method_config!r} is not hashable "
                             "(a frozen dataclass of Python values, or ())") from None
        if not -1 <= self.replayed_robot < self.num_robots:
            raise ValueError(f"controller.replayed_robot: {self.replayed_robot!r} is not -1 or a robot index "
                             f"in [0, {self.num_robots})")


# --- dynamic: one NamedTuple per config section, each leaf the key's own name ----------------------


class SimStepParams(NamedTuple):
    """``sim.*``'s dynamic key: control_dt [s], the control period (the step clock)."""

    control_dt: Array


class CbfParams(NamedTuple):
    """``cbf.*``'s dynamic keys: delta [m], the safety distance; alpha0 [1/s^2] and alpha1 [1/s], the
    CBF gains; braking_rate [1/s], the stopping segment's beta (``cbf.barrier=braking``); softmin_kappa
    [1/m^2], the soft-min barrier's sharpness (``cbf.barrier=softmin``)."""

    delta: Array
    alpha0: Array
    alpha1: Array
    braking_rate: Array
    softmin_kappa: Array


class LivenessParams(NamedTuple):
    """``liveness.*``'s dynamic keys: zeta, the required speed ratio (>= 1); thresh [rad], the flagging
    threshold on the liveness angle; epsilon [m^2/s], the liveness angle's epsilon; speed_floor [m/s]:
    below it a robot's speed is not scaled; release_thresh [rad] and release_distance [m]: the release
    rules of ``liveness.hold`` (``angle``, ``passed``; :mod:`lpjax.liveness.hold`); detour_angle [rad] and
    detour_distance [m]: ``liveness.detour=right``'s (:mod:`lpjax.liveness.detour`)."""

    zeta: Array
    thresh: Array
    epsilon: Array
    speed_floor: Array
    release_thresh: Array
    release_distance: Array
    detour_angle: Array
    detour_distance: Array


class NominalParams(NamedTuple):
    """``nominal.*``'s dynamic keys that reach the step as they are (the LQR weights reach it as
    :class:`~lpjax.dynamics.nominal.NominalGains`): preferred_speed [m/s] and taper_distance [m] of the
    goal-velocity reference; reference_end_time [s] and reference_horizon_divisor of the rebuilt
    cosine reference (Ts = (end - t) / divisor)."""

    preferred_speed: Array
    taper_distance: Array
    reference_end_time: Array
    reference_horizon_divisor: Array


class MetricsParams(NamedTuple):
    """``metrics.*``'s dynamic keys: arrival_radius [m]; collision_distance [m] between robot centres;
    contact_tolerance [m]: a contact counts as a collision only beyond it (centre distance <
    collision_distance - tolerance, obstacle clearance < sensor.robot_radius - tolerance)."""

    arrival_radius: Array
    collision_distance: Array
    contact_tolerance: Array


class SensitivityParams(NamedTuple):
    """``sensitivity.*``'s dynamic keys the rollout reads: liveness_temperature [rad] and fade_time [s],
    the relaxations' (``SimConfig.relax``, :mod:`lpjax.sim.relax`; unused without it). The outcomes'
    own settings are the gradient mode's (:mod:`lpjax.studies.sensitivity`)."""

    liveness_temperature: Array
    fade_time: Array


#: SimParams' section fields -> their NamedTuple; each field of one is the key ``<section>.<field>``
#: of :mod:`lpjax.config.schema` (tests/sim/test_trees.py checks both ways).
PARAMS_SECTIONS = {"sim": SimStepParams, "cbf": CbfParams, "liveness": LivenessParams, "nominal": NominalParams,
                   "metrics": MetricsParams, "sensitivity": SensitivityParams, "sensor": SensorParams}


class SimParams(NamedTuple):
    """Dynamic parameters of one run (all traced arrays; a batch stacks them).

    One tree per config section, each leaf named as its key (``params.cbf.delta`` is ``cbf.delta``, a
    scalar array in ``sim.dtype``): ``sim`` (:class:`SimStepParams`), ``cbf`` (:class:`CbfParams`),
    ``liveness`` (:class:`LivenessParams`), ``nominal`` (:class:`NominalParams`), ``metrics``
    (:class:`MetricsParams`), ``sensitivity`` (:class:`SensitivityParams`), ``sensor`` (the robots'
    sphere radius and the ray sensors' noise, dropout and range,
    :class:`lpjax.sensing.sensors.SensorParams`). Besides them, the trees derived from several keys:
    plant (``plant.*``, ``fidelity.divide_by_mass``, the sub-step), nominal_gains (the LQR gains of
    ``plant.mass``, ``nominal.state_weight``, ``nominal.input_weight``), tracking_gains
    (``tracking.*``), and method_params: the method's own dynamic subtree (``Controller.dynamic_params``,
    traced; ``()`` for a method without one).
    """

    plant: PlantParams
    nominal_gains: NominalGains
    tracking_gains: TrackingGains
    sim: SimStepParams
    cbf: CbfParams
    liveness: LivenessParams
    nominal: NominalParams
    metrics: MetricsParams
    sensitivity: SensitivityParams
    sensor: SensorParams
    method_params: Any = ()


def replaced(tree, changes: Mapping[str, Any]):
    """``tree`` (a SimConfig or SimParams, or one of their sections) with the values at dotted paths
    replaced: ``replaced(config, {"cbf.barrier": "multi"})`` is ``config`` with ``config.cbf.barrier``
    "multi"; the path of a config key is the key itself. NamedTuples by ``_replace``, frozen
    dataclasses by :func:`dataclasses.replace` (which checks them again)."""
    by_head: dict[str, dict] = {}
    for path, value in changes.items():
        head, _, rest = path.partition(".")
        by_head.setdefault(head, {})[rest] = value
    new = {}
    for head, inner in by_head.items():
        new[head] = inner[""] if "" in inner else replaced(getattr(tree, head), inner)
    return tree._replace(**new) if hasattr(tree, "_replace") else dataclasses.replace(tree, **new)


class RunInputs(NamedTuple):
    """Per-run inputs computed before the rollout (a batch stacks them; see :func:`empty_inputs`).

    planned (k,) bool: whether each robot got what its method prepares on the host before the run
    (``Controller.host_inputs``; False: it has none, and the run ends at step 0 as
    ``planning_failure``); replay_position, replay_velocity (T, k, 3): the recorded trajectory a
    scripted robot follows (``SimConfig.replayed_robot`` >= 0), state after each control step
    (filled by its controller's ``prepare`` hook); method: the method's own per-run pytree
    (``host_inputs``' or ``prepare``'s; ``()`` when it has none).
    """

    planned: Array
    replay_position: Array
    replay_velocity: Array
    method: Any = ()


def empty_inputs(positions: Array) -> RunInputs:
    """Inputs of a run that needs none: every robot planned, no replay, no method inputs."""
    k = positions.shape[0]
    return RunInputs(jnp.ones((k,), bool), jnp.zeros((1, k, 3), positions.dtype),
                     jnp.zeros((1, k, 3), positions.dtype))
