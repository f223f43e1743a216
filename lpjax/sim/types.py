"""The simulator's three inputs besides the scenario: static configuration (:class:`SimConfig`,
hashable: each distinct value compiles its own program), dynamic parameters (:class:`SimParams`,
traced arrays: a sweep over them never recompiles) and per-run inputs computed before a rollout
(:class:`RunInputs`).

Both hold the settings of every stage (perception, the controllers, tracking, the plant, metrics):
one flat table that :mod:`lpjax.sim.from_config` fills from the composed Hydra config, so a stage
reads only its own fields. ``SimConfig.method`` names the controller (:mod:`lpjax.controllers`);
a method's own settings are its subtrees in the generic slots ``SimConfig.method_config``,
``SimParams.method_params`` and ``RunInputs.method``, which only the method reads (nothing here
names one).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax.numpy as jnp
from jax import Array

from lpjax.config import choices
from lpjax.config.choices import (  # noqa: F401 (re-exported: the choices of sim.order and fidelity.*)
    DERIVATIVES, ORDERS, PERTURBATIONS, REFERENCE_TRAJECTORIES, YIELDING_ROBOTS,
)
from lpjax.dynamics.nominal import NominalGains
from lpjax.dynamics.plant import PlantParams
from lpjax.sensing.sensors import SensorConfig, SensorParams
from lpjax.dynamics.tracking import TrackingGains

#: SimConfig's fields with declared choices -> (the config key they come from, its choices in
#: :mod:`lpjax.config.choices`). The schema refuses a bad value of the key on the command line;
#: this table lets a SimConfig built or replaced directly (tests, scripts, the gradient mode) refuse
#: one too, from the same declarations. ``nearest`` also takes the gradient mode's ``indexed``.
CHOICE_FIELDS = {
    "order": ("sim.order", choices.ORDERS),
    "nearest": ("sim.nearest", choices.SEARCHES),
    "derivatives": ("fidelity.derivatives", choices.DERIVATIVES),
    "hessian": ("fidelity.hessian", choices.HESSIANS),
    "reference_trajectory": ("fidelity.reference_trajectory", choices.REFERENCE_TRAJECTORIES),
    "perturbation": ("fidelity.perturbation", choices.PERTURBATIONS),
    "yielding_robot": ("fidelity.yielding_robot", choices.YIELDING_ROBOTS),
    "liveness_hold": ("liveness.hold", choices.HOLDS),
    "liveness_rule": ("liveness.rule", choices.RULES),
    "barrier": ("cbf.barrier", choices.BARRIERS),
    "neighbor_motion": ("cbf.neighbor_motion", choices.NEIGHBOR_MOTIONS),
    "softmin_hessian": ("cbf.softmin_hessian", choices.SOFTMIN_CURVATURES),
    "multi_count": ("cbf.multi_count", choices.MULTI_COUNTS),
    "multi_order": ("cbf.multi_order", choices.MULTI_ORDERS),
    "sampling_margin": ("cbf.sampling_margin", choices.SAMPLING_MARGINS),
}


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Static settings: each distinct value compiles its own program.

    By stage: the run (num_robots, steps, substeps, order, stale_neighbors, early_exit, record,
    stop_at_collision); the plant (planar); perception (derivatives, hessian, nearest); the method
    (``method``, a name in :data:`lpjax.controllers.METHODS`, and its settings: barrier,
    neighbor_motion, multi_count and softmin_hessian of the CBF (``cbf.*``, read by perception and
    LivePoint's command); liveness and its flags, liveness_hold, reference_trajectory, perturbation,
    yielding_robot for LivePoint; ``method_config``: the method's own static subtree
    (``Controller.static_config``, hashable; ``()`` for a method without one); replayed_robot, a
    robot that replays a recorded trajectory, read by the rollout as a scripted robot); force tracking
    (normalize_y); ``sensor``: the sensor model and its static settings
    (:class:`lpjax.sensing.sensors.SensorConfig`); ``relax`` (``sensitivity.relax``): the gradient mode's smooth liveness threshold,
    arrival and run end (:mod:`lpjax.sim.relax`; off: the simulator as it is).
    """

    num_robots: int
    steps: int = 400
    substeps: int = 20
    planar: bool = True
    order: str = "sequential"
    derivatives: str = "analytic"
    hessian: str = "plane"
    liveness: bool = True
    liveness_fold: bool = True
    liveness_approaching_only: bool = True
    liveness_hold: str = "none"
    liveness_rule: str = "pairwise"
    normalize_y: bool = True
    record: bool = False
    reference_trajectory: str = "goal_velocity"
    stale_neighbors: bool = False
    perturbation: str = "speed_reference"
    yielding_robot: str = "slower"
    stop_at_collision: bool = True
    nearest: str = "matmul"
    early_exit: bool = True
    method: str = "livepoint"
    method_config: Any = ()
    replayed_robot: int = -1
    barrier: str = "nearest"
    neighbor_motion: str = "none"
    multi_count: int = 2
    multi_order: str = "distance"
    sampling_margin: str = "none"
    in_plane: bool = False
    softmin_hessian: str = "obstacle"
    relax: bool = False
    sensor: SensorConfig = SensorConfig()

    def __post_init__(self):
        for name, (key, allowed) in CHOICE_FIELDS.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{key}: {getattr(self, name)!r} is not one of {allowed}")
        if self.liveness_rule == "set":  # the set rule's projection acts through the reference speed, per step
            for key, value, needed in (("liveness.hold", self.liveness_hold, "none"),
                                       ("fidelity.perturbation", self.perturbation, "speed_reference"),
                                       ("sensitivity.relax", self.relax, False)):
                if value != needed:
                    raise ValueError(f"liveness.rule=set: needs {key}={needed} (got {value!r})")
        if self.barrier != "nearest" and self.derivatives != "analytic":
            raise ValueError(f"cbf.barrier={self.barrier}: needs fidelity.derivatives=analytic (the quadratic fit "
                             "is the nearest-point barrier's)")
        try:  # the whole SimConfig is a static argument: the method's subtree must hash like the rest
            hash(self.method_config)
        except TypeError:
            raise ValueError(f"SimConfig.method_config of {self.method!r}: {self.method_config!r} is not hashable "
                             "(a frozen dataclass of Python values, or ())") from None
        if not -1 <= self.replayed_robot < self.num_robots:
            raise ValueError(f"controller.replayed_robot: {self.replayed_robot!r} is not -1 or a robot index "
                             f"in [0, {self.num_robots})")


class SimParams(NamedTuple):
    """Dynamic parameters of one run (all traced arrays; a batch stacks them).

    delta [m]: CBF safety distance; alpha0 [1/s^2], alpha1 [1/s]: CBF gains; softmin_kappa [1/m^2]: the
    soft-min barrier's sharpness (``cbf.barrier=softmin``); liveness_threshold
    [rad]; liveness_zeta: required speed ratio (>= 1); liveness_epsilon: the liveness function's
    epsilon; liveness_release_threshold [rad] and liveness_release_distance [m]: the release rules
    of ``SimConfig.liveness_hold`` (``angle``, ``passed``; :mod:`lpjax.liveness.hold`);
    speed_floor [m/s]: below it a robot's speed is not scaled; preferred_speed [m/s] and
    taper_distance [m] of the goal-velocity reference; reference_end_time [s] and
    reference_horizon_divisor of the rebuilt cosine reference (Ts = (end - t) / divisor);
    control_dt [s]; arrival_radius, collision_distance, robot_radius [m]; contact_tolerance [m]: a
    contact counts as a collision only beyond it (centre distance < collision_distance - tolerance,
    obstacle clearance < robot_radius - tolerance);
    liveness_temperature [rad] and fade_time [s]: the relaxations' (``SimConfig.relax``,
    :mod:`lpjax.sim.relax`; unused without it); sensor: the ray sensors' noise, dropout and range
    (:class:`lpjax.sensing.sensors.SensorParams`; unused by the exact sensor); method_params: the
    method's own dynamic subtree (``Controller.dynamic_params``, traced; ``()`` for a method without
    one).
    """

    plant: PlantParams
    nominal_gains: NominalGains
    tracking_gains: TrackingGains
    delta: Array
    alpha0: Array
    alpha1: Array
    softmin_kappa: Array
    liveness_threshold: Array
    liveness_zeta: Array
    liveness_epsilon: Array
    liveness_release_threshold: Array
    liveness_release_distance: Array
    speed_floor: Array
    preferred_speed: Array
    taper_distance: Array
    reference_end_time: Array
    reference_horizon_divisor: Array
    control_dt: Array
    arrival_radius: Array
    collision_distance: Array
    robot_radius: Array
    contact_tolerance: Array
    liveness_temperature: Array
    fade_time: Array
    sensor: SensorParams | None = None
    method_params: Any = ()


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
