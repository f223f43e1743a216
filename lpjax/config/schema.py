"""The configuration schema: every key, its type, default, range or choices, in one table.

The dataclasses below are the single source of truth for the config tree: every key's type, default,
range or choices, unit and meaning (``doc``), static or dynamic. They are registered in Hydra's
ConfigStore as ``lpjax_schema`` and are the first entry of ``conf/config.yaml``'s defaults (which
repeats none of these defaults; the presets of ``conf/<group>/`` set what their choice changes), so
composition is type-checked by OmegaConf and a key that is not here cannot be set
without ``+`` (and is then rejected by :func:`validate`). Ranges and choices live in each field's
metadata (:func:`key`); :func:`validate` checks a composed config against them and
:func:`check_override` checks a command-line value (each element of a sweep list on its own)
before anything is composed, so a bad value never reaches a compile.

Nothing here imports JAX (the choices are :mod:`lpjax.config.choices`'s): ``--help`` and validation stay
instant, and the ``-m`` parent process validates with it before Hydra launchers start their jobs.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import sys
from dataclasses import dataclass, field
from typing import Any, Callable, List, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf

# JAX-free, all of them (tests/config/test_layers.py, tests/test_architecture.py): the config layer's own
# modules and the families' numpy geometry
from lpjax.config.choices import (
    BARRIERS, DERIVATIVES, DETOURS, DTYPES, HESSIANS, HOLDS, INFEASIBLE, METHODS, MULTI_COUNTS, MULTI_ORDERS,
    NEAREST_SEARCHES, NEIGHBOR_MOTIONS, ORDERS, PERTURBATIONS, PLANTS, REFERENCE_TRAJECTORIES, ROW_BARRIERS, RULES,
    SAMPLING_MARGINS, SENSORS, SOFTMIN_CURVATURES, YIELDING_ROBOTS,
)
from lpjax.config.derived import HorizonError, horizon_steps, threshold_from_zeta
from lpjax.scenarios.families import FAMILIES, LayoutError, layout, layout_part


class ConfigError(ValueError):
    """A bad configuration value; its message is the one line shown to the user."""


if not OmegaConf.has_resolver("lpjax.thresh_from_zeta"):
    OmegaConf.register_new_resolver("lpjax.thresh_from_zeta", lambda zeta: threshold_from_zeta(float(zeta)))


def _horizon_steps(multiple, preferred_speed, control_dt, *, _root_) -> int:
    """``${lpjax.horizon:multiple,preferred_speed,control_dt}``: sim.steps' default
    (:func:`lpjax.config.derived.horizon_steps`) over the config's scenario.starts and scenario.goals."""
    try:
        starts, goals = (OmegaConf.to_container(_root_.scenario[name], resolve=True) for name in ("starts", "goals"))
        return horizon_steps(starts, goals, float(preferred_speed), float(control_dt), float(multiple))
    except HorizonError as error:
        raise ConfigError(str(error)) from None


if not OmegaConf.has_resolver("lpjax.horizon"):
    OmegaConf.register_new_resolver("lpjax.horizon", _horizon_steps)


@functools.lru_cache(maxsize=64)
def _cached_layout(family, count, extent, gap, obstacle_count, radius, seed):
    return layout(family, count, extent, gap, obstacle_count, radius, seed)


def _scenario_layout(part: str, *, _root_):
    """``${lpjax.layout:<part>}``: that part of the scenario's family geometry (lpjax.scenarios.families),
    from the scenario node's family, count, extent, gap, obstacle_count, obstacles.radii, layout_seed."""
    node = _root_.scenario if "scenario" in _root_ else _root_  # a config, or a scenario YAML on its own
    radii = node.obstacles.radii
    radius = OmegaConf.to_container(radii) if OmegaConf.is_config(radii) else radii
    try:
        if node.get("family") is None:
            raise LayoutError(f"scenario.{part}=${{lpjax.layout:{part}}}: needs scenario.family set (one of "
                              f"[{', '.join(FAMILIES)}])")
        if isinstance(radius, list):
            raise LayoutError(f"scenario.obstacles.radii={radius}: must be one number > 0 with "
                              f"scenario.family={node.family}")
        found = _cached_layout(node.family, node.get("count"), node.get("extent"), node.get("gap"),
                               node.get("obstacle_count"), radius, node.get("layout_seed", 0))
        return OmegaConf.create(layout_part(found, part))
    except LayoutError as error:
        raise ConfigError(str(error)) from None


if not OmegaConf.has_resolver("lpjax.layout"):
    OmegaConf.register_new_resolver("lpjax.layout", _scenario_layout)

#: How OmegaConf introduces an exception raised inside a resolver (stripped from the one-line message).
_RESOLVER_PREFIX = "ConfigError raised while resolving interpolation: "


def error_text(error: Exception) -> str:
    """The one line of an OmegaConf/Hydra error: its first line, without the wrapper OmegaConf adds
    around a :class:`ConfigError` raised by a resolver (``${lpjax.layout:...}``)."""
    text = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
    return text[len(_RESOLVER_PREFIX):] if text.startswith(_RESOLVER_PREFIX) else text

#: Config groups (choices are the yaml files of ``conf/<group>/``).
GROUPS = ("scenario", "controller", "fidelity", "sensor")


def key(default: Any = MISSING, *, ge=None, gt=None, le=None, lt=None, choices=None, dynamic: bool = False,
        infinite: bool = False, check: Callable[[Any], str | None] | None = None, allowed: str | None = None,
        doc: str = "") -> Any:
    """A schema field: ``default`` (a list default becomes a factory), bounds ``ge/gt/le/lt`` on
    numbers (a bound given as ``math.pi`` is printed as ``pi``), ``choices`` for strings,
    ``dynamic`` (only traced arrays change: grid points differing in it share one compile),
    ``infinite`` (numbers may be +-inf), ``check(value) -> error text or None`` for structure,
    ``allowed`` (the description printed instead of the generated one)."""
    metadata = dict(ge=ge, gt=gt, le=le, lt=lt, choices=choices, dynamic=dynamic, infinite=infinite, check=check,
                    allowed=allowed, doc=doc)
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata=metadata)
    return field(default=default, metadata=metadata)


def _points(value, name="points") -> str | None:
    """A list of 2-D or 3-D points ([x, y] or [x, y, z]), all of one length, finite."""
    if not isinstance(value, list) or not value:
        return f"a non-empty list of [x, y] or [x, y, z] {name}"
    widths = set()
    for point in value:
        if not (isinstance(point, list) and len(point) in (2, 3) and all(_is_finite_number(c) for c in point)):
            return f"a non-empty list of [x, y] or [x, y, z] {name} (finite numbers)"
        widths.add(len(point))
    return None if len(widths) == 1 else f"a list of {name} all of the same length"


def _maybe_empty_points(value) -> str | None:
    return None if value == [] else _points(value, "centres")


def _box_corner(value) -> str | None:
    if isinstance(value, list) and len(value) == 3 and all(_is_number(c) and not math.isnan(c) for c in value):
        return None
    return "a list of 3 numbers (+-.inf for an unbounded axis)"


def _radii(value) -> str | None:
    if _is_finite_number(value) and value > 0:
        return None
    if isinstance(value, list) and all(_is_finite_number(r) and r > 0 for r in value):
        return None
    return "a finite number > 0 or a list of them (one per centre)"


def _inertia(value) -> str | None:
    if _is_finite_number(value) and value > 0:
        return None
    if (isinstance(value, list) and len(value) == 3 and all(isinstance(r, list) and len(r) == 3 for r in value)
            and all(_is_finite_number(c) for r in value for c in r)):
        import numpy as np

        matrix = np.asarray(value, float)
        if np.allclose(matrix, matrix.T) and np.all(np.linalg.eigvalsh(matrix) > 0):
            return None
    return "a finite number > 0 (times I3) or a symmetric positive definite 3x3 matrix"


def _shard(value) -> str | None:
    allowed = "null or 'i/n' with integers 0 <= i < n"
    if value is None:
        return None
    if not isinstance(value, str) or value.count("/") != 1:
        return allowed
    i, n = value.split("/")
    if not (i.isdigit() and n.isdigit() and 0 <= int(i) < int(n)):
        return allowed
    return None


def parse_shard(value: str | None) -> tuple[int, int]:
    """``'i/n'`` -> (i, n); null -> (0, 1), the whole sweep."""
    if value is None:
        return 0, 1
    i, n = value.split("/")
    return int(i), int(n)


def _labels(value) -> str | None:
    if value is None or (isinstance(value, list) and all(isinstance(v, str) for v in value)):
        return None
    return "null or a list of strings (one per robot)"


def _run_indices(value) -> str | None:
    if isinstance(value, list) and all(_is_int(r) and r >= 0 for r in value):
        return None
    return "a list of run indices (integers >= 0)"


@dataclass
class Region:
    lower: List[Any] = key([-math.inf] * 3, check=_box_corner, doc="[m] lower corner of the constrained region")
    upper: List[Any] = key([math.inf] * 3, check=_box_corner, doc="[m] upper corner")


@dataclass
class Obstacles:
    centers: List[Any] = key([], check=_maybe_empty_points, allowed="a list of [x, y] or [x, y, z] centres (finite numbers)",
                             doc="[m] sphere centres")
    radii: Any = key(0.25, check=_radii, doc="[m] sphere radius, or one per centre")


@dataclass
class ScenarioSchema:
    name: str = key(MISSING)
    paper_labels: Optional[List[str]] = key(None, check=_labels)
    starts: List[Any] = key(MISSING, check=_points)
    goals: List[Any] = key(MISSING, check=_points)
    obstacles: Obstacles = field(default_factory=Obstacles)
    region: Region = field(default_factory=Region)
    # a scenario family (lpjax.scenarios.families, docs/scenarios.md): starts, goals, obstacles.centers and
    # region are then ${lpjax.layout:...} of these numbers (all static: they change shapes or geometry)
    family: Optional[str] = key(None, choices=tuple(FAMILIES),
                                doc="null: the scenario lists its starts, goals, obstacles; else the family whose "
                                    "geometry they are (lpjax.scenarios.families)")
    count: Optional[int] = key(None, ge=1, doc="scenario.family: robots k (each family's range: docs/scenarios.md)")
    extent: Optional[float] = key(None, gt=0, doc="[m] scenario.family: distance from a start to the scenario's "
                                                  "centre (circle radius, distance from the door/window/crossing)")
    gap: Optional[float] = key(None, gt=0, doc="[m] scenario.family: free width of the door, corridor or window")
    obstacle_count: Optional[int] = key(None, ge=0, doc="scenario.family circle_swap, random_field: static spheres")
    layout_seed: int = key(0, ge=0, le=2**32 - 1, doc="scenario.family=random_field: the seed that places the "
                                                       "spheres (not mc.seed: the field is the same for every run)")


@dataclass
class ControllerSchema:
    name: str = key(MISSING)
    method: str = key("livepoint", choices=METHODS,
                      doc="the control method (lpjax.controllers): livepoint: point-cloud CBF-QP with the "
                          "liveness step; lol: without it; single: one robot replays its LoL trajectory, the other "
                          "flies LoL; orca: RVO2's ORCA velocity planner; mpc_cbf: the DCBF MPC of Zeng et al.; "
                          "mpnet: MPNet paths, pure pursuit")
    liveness: bool = key(True, doc="apply the liveness step (method livepoint only)")
    replayed_robot: int = key(-1, ge=-1, doc="-1, or the robot that replays its trajectory from the same run "
                                             "under LoL (method single; static)")


@dataclass
class Mpc:
    """MPC-CBF's parameters (``controller=mpc_cbf``; lpjax.baselines.mpc_cbf; Zeng et al.'s values)."""

    dt: float = key(0.2, gt=0, dynamic=True, doc="[s] prediction step")
    horizon: int = key(8, ge=1, doc="prediction steps N (static)")
    gamma: float = key(0.4, gt=0, le=1, dynamic=True, doc="DCBF decay rate: h(x_{k+1}) >= (1 - gamma) h(x_k)")
    state_weight: float = key(10.0, ge=0, dynamic=True, doc="Q = state_weight I4")
    terminal_weight: float = key(100.0, ge=0, dynamic=True, doc="P = terminal_weight I4")
    input_weight: float = key(1.0, gt=0, dynamic=True, doc="R = input_weight I2")
    max_acceleration: float = key(1.0, gt=0, dynamic=True, doc="[m/s^2] per axis")
    max_speed: float = key(1.0, gt=0, dynamic=True, doc="[m/s] per axis")
    slack_linear: float = key(1.0e4, gt=0, dynamic=True, doc="exact-penalty weight on the DCBF slacks (s > 0 only "
                                                             "when the hard DCBF is infeasible)")
    slack_quadratic: float = key(1.0e2, gt=0, dynamic=True, doc="quadratic weight on the DCBF slacks")
    sqp_iterations: int = key(3, ge=1, doc="SQP iterations per control step, in lockstep over the batch (static)")
    qp_iterations: int = key(20, ge=1, doc="interior-point iterations per QP (static)")


@dataclass
class Mpnet:
    """MPNet's parameters (``controller=mpnet``; lpjax.baselines.mpnet)."""

    weights: Optional[str] = key(None, doc="trained weights (.npz from python -m lpjax.baselines.mpnet.train); "
                                           "null: the committed ones")
    growth_steps: int = key(80, ge=1, doc="states per bidirectional growth (static)")
    replan_rounds: int = key(10, ge=0, doc="neural replanning rounds (static)")
    margin: float = key(0.0, ge=0, doc="[m] clearance required beyond the collision radius (static)")
    max_states: int = key(16, ge=2, doc="padded path length (the longest plan measured: 4 states; static)")
    lookahead: float = key(0.4, gt=0, dynamic=True, doc="[m] pure-pursuit lookahead along the path (the nominal LQR "
                                                        "pulls toward its closest point)")


@dataclass
class Orca:
    """ORCA's parameters (RVO2 agent parameters; ``controller=orca``)."""

    radius: float = key(0.1, gt=0, dynamic=True, doc="[m] ORCA agent radius (the robot body)")
    max_speed: float = key(1.0, gt=0, dynamic=True, doc="[m/s]")
    neighbor_dist: float = key(10.0, gt=0, dynamic=True, doc="[m]")
    max_neighbors: int = key(10, ge=1, doc="neighbour slots (static)")
    time_horizon: float = key(5.0, gt=0, dynamic=True, doc="[s] agents")
    time_horizon_obst: float = key(5.0, gt=0, dynamic=True, doc="[s] obstacles")
    polygon_sides: int = key(16, ge=3, doc="sides of the circumscribed regular polygon by which each obstacle sphere "
                                           "enters (static)")


@dataclass
class FidelitySchema:
    """Flags where the paper and its released code differ (``conf/fidelity/``; paper values here)."""

    name: str = key("paper", doc="paper | reference | any name of a custom preset")
    divide_by_mass: bool = key(True, dynamic=True, doc="plant v' = (f R e3 - m g e3) / m (code: no 1/m)")
    reference_trajectory: str = key("goal_velocity", choices=REFERENCE_TRAJECTORIES)
    derivatives: str = key("analytic", choices=DERIVATIVES)
    hessian: str = key("plane", choices=HESSIANS)
    normalize_desired_y: bool = key(True)
    planar_clamp: bool = key(True)
    stale_neighbors: bool = key(False)
    liveness_fold: bool = key(True)
    liveness_approaching_only: bool = key(True)
    perturbation: str = key("speed_reference", choices=PERTURBATIONS)
    yielding_robot: str = key("slower", choices=YIELDING_ROBOTS)
    stop_at_collision: bool = key(True)


@dataclass
class Sim:
    steps: int = key("${lpjax.horizon:${sim.horizon_multiple},${nominal.preferred_speed},${sim.control_dt}}", ge=1,
                     doc="control steps per run; unless set, ceil(sim.horizon_multiple T_line / sim.control_dt), "
                         "T_line = max over robots |goal - start| / nominal.preferred_speed (the farthest robot's "
                         "straight-line time)")
    horizon_multiple: float = key(3.0, gt=0, doc="sim.steps' default: this many times the straight-line time at "
                                                 "the preferred speed (static: it sets sim.steps)")
    substeps: int = key(20, ge=1, doc="RK4 sub-steps per control step (sub-step = sim.control_dt / sim.substeps)")
    control_dt: float = key(0.02, gt=0, dynamic=True,
                            doc="[s] control period (sub-step = sim.control_dt / sim.substeps); a traced value: "
                                "the step clock, the plant's sub-step, ORCA's and the MPC's time steps")
    order: str = key("sequential", choices=ORDERS,
                     doc="sequential: the paper's, robot i sees the robots before it already moved this step; "
                         "simultaneous: every robot sees the step-start states")
    dtype: str = key("float32", choices=DTYPES, doc="the float type of every traced array (every number key's "
                                                    "value must fit it)")
    nearest: str = key("matmul", choices=NEAREST_SEARCHES,
                       doc="nearest-point search and quadratic-fit samples: matmul (matrix-product screened and "
                           "pruned) or direct; the same results")
    early_exit: bool = key(True, doc="stop a batch's step loop once all its runs have ended (same results); "
                                     "false: always sim.steps steps (lax.scan)")


@dataclass
class Plant:
    model: str = key("quadrotor", choices=PLANTS,
                     doc="quadrotor (the force tracked through the attitude loop) | point_mass (acceleration = "
                         "commanded force / mass - g: the double integrator the CBF assumes; static)")
    mass: float = key(0.92, gt=0, dynamic=True, doc="[kg]")
    inertia: Any = key(0.0023, check=_inertia, dynamic=True, doc="[kg m^2] a number (times I3) or a 3x3 matrix")
    gravity: float = key(9.81, ge=0, dynamic=True, doc="[m/s^2]")


@dataclass
class Nominal:
    preferred_speed: float = key(1.0, ge=0, dynamic=True, doc="[m/s] speed of the goal-velocity reference")
    taper_distance: float = key(0.5, gt=0, dynamic=True,
                                doc="[m] the reference speed tapers linearly inside this distance of the goal")
    state_weight: float = key(1.0, gt=0, dynamic=True, doc="LQR Q = state_weight I6")
    input_weight: float = key(1.0, gt=0, dynamic=True, doc="LQR R = input_weight I3")
    reference_end_time: float = key(20.0, dynamic=True, doc="[s] rebuilt cosine reference "
                                                           "(fidelity.reference_trajectory=rebuilt_cosine): "
                                                           "horizon Ts = (reference_end_time - t) / "
                                                           "reference_horizon_divisor")
    reference_horizon_divisor: float = key(4.0, gt=0, dynamic=True, doc="the rebuilt cosine reference's divisor of "
                                                                        "the remaining time (above)")


@dataclass
class Tracking:
    attitude_gain: float = key(0.08, ge=0, dynamic=True, doc="[N m / rad] K_R of the force tracking's moment "
                                                            "M = -K_R e_R - K_omega e_omega + omega x I omega")
    rate_gain: float = key(0.02, ge=0, dynamic=True, doc="[N m s / rad] K_omega (above)")


@dataclass
class Cbf:
    delta: float = key(0.1, gt=0, dynamic=True, doc="[m] safety distance in h = min |q - p|^2 - delta^2")
    alpha0: float = key(4.0, ge=0, dynamic=True, doc="[1/s^2] the CBF condition h'' + alpha1 h' + alpha0 h >= 0")
    alpha1: float = key(4.0, ge=0, dynamic=True, doc="[1/s] (above)")
    barrier: str = key("nearest", choices=BARRIERS,
                       doc="what the CBF constraint is built from (lpjax.barriers.composite; static): nearest: "
                           "the nearest point (the paper's); softmin: h = -(1/kappa) log sum_j exp(-kappa h_j) over "
                           "the cloud, one constraint; multi: one row per nearest distinct obstacle (each robot, each "
                           "static sphere) on its sampled points, an exact active-set QP; body: the same rows on the "
                           "known spheres themselves, h = |q - c|^2 - (r + delta)^2 (the exact sensor only); braking: one "
                           "first-order row per obstacle on the pair's stopping segment under a = -beta v, which "
                           "braking always satisfies (lpjax.barriers.braking; the exact sensor only)")
    braking_rate: float = key(2.0, gt=0, dynamic=True,
                              doc="[1/s] cbf.barrier=braking: the rate beta of the braking a = -beta v whose "
                                  "stopping segment the barrier keeps clear (stopping distance |v| / beta)")
    softmin_kappa: float = key(500.0, gt=0, dynamic=True,
                               doc="[1/m^2] cbf.barrier=softmin's sharpness: h is within log(N)/kappa below the "
                                   "nearest-point h (500: the doorway's gap centre keeps about 2/3 of its h)")
    softmin_hessian: str = key("obstacle", choices=SOFTMIN_CURVATURES,
                               doc="cbf.barrier=softmin's Hessian (static): obstacle: each obstacle's own soft-min "
                                   "curvature, without the transfer of weight between obstacles (~kappa where their "
                                   "gradients cancel); exact: the log-sum-exp's own")
    multi_count: int = key(2, ge=min(MULTI_COUNTS), le=max(MULTI_COUNTS),
                           doc="rows of cbf.barrier=multi, body or braking: the m nearest obstacles (static)")
    robot_rows: int = key(0, ge=0, le=15,
                          doc="cbf.barrier=multi or body (static): 0: the other robots share the multi_count rows "
                              "with the static obstacles; R > 0: multi_count rows for the static obstacles and R "
                              "more, one per other robot of least clearance (the exact sensor only)")
    multi_order: str = key("distance", choices=MULTI_ORDERS,
                           doc="which obstacles get cbf.barrier=multi's or body's rows (static): distance: the m nearest; "
                               "urgency: the m of smallest h' + (alpha1/2) h among the m + 2 nearest (an obstacle "
                               "approached fast enters before it is among the nearest)")
    in_plane: bool = key(False, doc="with fidelity.planar_clamp (static): true: the constraint uses the derivatives "
                                    "of h restricted to z = 0 (no vertical escape that the clamp undoes); false: "
                                    "the 3-D ones (the paper's)")
    sampling_margin: str = key("none", choices=SAMPLING_MARGINS,
                               doc="cbf.barrier=multi (static): none: delta from the sampled points (the paper's); "
                                   "cover: each sphere's row keeps delta from the sphere between its samples, "
                                   "delta_s^2 = delta^2 + 2 R (R + delta) (1 - c) (lpjax.barriers.composite.cover_delta)")
    infeasible: str = key("least_violation", choices=INFEASIBLE,
                          doc="when no force meets the rows (static): least_violation: the QP's least-violating "
                              "candidate; braking_split: with cbf.neighbor_motion=reciprocal, the rows again with "
                              "reciprocal_braking's split (met by braking while every h >= 0), else braking")
    neighbor_motion: str = key("none", choices=NEIGHBOR_MOTIONS,
                               doc="none: the other robots' points fixed over the step (the paper's); velocity: "
                                   "they move at their robot's velocity, h' = 2 (q - p).(v_i - v_j); reciprocal: "
                                   "that, each robot of a pair keeping half the pair's condition; margin: fixed, "
                                   "delta grown by max(0, v_j.n) control_dt, the other robot's approach over a "
                                   "step; reciprocal_braking: reciprocal, each robot keeping the damping of its "
                                   "own velocity and half the rest, so braking at alpha1 meets every row (static)")


@dataclass
class Liveness:
    zeta: float = key(2.0, ge=1, dynamic=True, doc="required speed ratio of a flagged pair, fast / slow")
    thresh: float = key("${lpjax.thresh_from_zeta:${liveness.zeta}}", ge=0, le=math.pi, dynamic=True,
                        doc="[rad] a pair is flagged when its liveness angle ell <= thresh; unless set, the "
                            "paper's pi/4 - atan(1/zeta)")
    epsilon: float = key(1.0e-8, gt=0, dynamic=True,
                         doc="[m^2/s] the liveness angle's epsilon: cos theta = <dp, dv> / (|dp| |dv| + epsilon)")
    speed_floor: float = key(1.0e-3, ge=0, dynamic=True, doc="[m/s] below this speed a robot's speed is not "
                                                            "scaled")
    hold: str = key("none", choices=HOLDS,
                    doc="keep a flagged pair yielding, roles fixed, until released (lpjax.liveness.hold; "
                        "controller livepoint with controller.liveness; static): none: the paper's per-step "
                        "flag; angle: released when the detection with release_thresh no longer flags the "
                        "pair; passed: released once the pair separates (<dp, dv> > 0) or is farther than "
                        "release_distance")
    release_thresh: float = key(math.pi / 4, ge=0, le=math.pi, dynamic=True,
                                doc="[rad] liveness.hold=angle releases above it (>= liveness.thresh); pi/4: "
                                    "the supremum of the paper's pi/4 - atan(1/zeta), so no speed ratio alone "
                                    "releases a perpendicular symmetric approach")
    release_distance: float = key(math.inf, gt=0, infinite=True, dynamic=True,
                                  doc="[m] liveness.hold=passed also releases beyond it (.inf: never by "
                                      "distance)")
    detour: str = key("none", choices=DETOURS,
                      doc="none: the nominal's reference velocity (the paper's); right: turned clockwise by up "
                          "to liveness.detour_angle as a robot ahead comes within liveness.detour_distance, the "
                          "same way for every robot (lpjax.liveness.detour; static)")
    detour_angle: float = key(0.8, ge=0, le=math.pi / 2, dynamic=True,
                              doc="[rad] liveness.detour=right: the largest turn, with a robot ahead and touching")
    detour_distance: float = key(1.0, gt=0, dynamic=True,
                                 doc="[m] liveness.detour=right: robots farther than this do not turn the reference")
    rule: str = key("pairwise", choices=RULES,
                    doc="how the flagged pairs' speeds change (static; docs/liveness.md): pairwise: each "
                        "flagged pair projected on its two-cone set, each robot the smallest factor of its "
                        "pairs (the paper's step); set: the joint speed of all robots projected exactly on "
                        "the k-robot liveness set's cone of one ordering, faster robot first "
                        "(lpjax.liveness.robot_set; needs liveness.hold=none, fidelity.perturbation=speed_reference, "
                        "sensitivity.relax=false)")


@dataclass
class Sensor:
    """How a robot sees (``conf/sensor/``; lpjax.sensing.sensors, docs/sensors.md)."""

    name: str = key("exact", doc="exact | lidar | depth_camera | any name of a custom preset")
    model: str = key("exact", choices=SENSORS,
                     doc="the sensor model (static): exact: every sphere sampled on a grid, seen through walls "
                         "(the paper's); lidar: a ray-cast scanner; depth_camera: a ray-cast pinhole camera along "
                         "the direction of motion")
    point_budget: int = key(10000, ge=1, doc="points shared among the spheres one robot sees (released code: "
                                             "10000)")
    robot_radius: float = key(0.1, gt=0, dynamic=True,
                              doc="[m] radius of the sphere by which robots see each other, and of the body in the "
                                  "obstacle-contact test")
    horizontal_beams: int = key(360, ge=1, doc="lidar: beams per turn (static)")
    channels: int = key(1, ge=1, doc="lidar: vertical channels (static; 1: the horizontal plane)")
    vertical_fov: float = key(30.0, ge=0, le=180, doc="[deg] lidar: the channels' elevations span it (static)")
    width: int = key(64, ge=1, doc="[pixels] depth_camera: image width (static)")
    height: int = key(16, ge=1, doc="[pixels] depth_camera: image height, square pixels (static)")
    fov: float = key(90.0, gt=0, lt=180, doc="[deg] depth_camera: horizontal field of view (static)")
    range: float = key(math.inf, gt=0, infinite=True, dynamic=True,
                       doc="[m] lidar, depth_camera: the longest range (depth) that returns (.inf: unlimited)")
    noise: float = key(0.0, ge=0, dynamic=True, doc="[m] lidar, depth_camera: std of the Gaussian range (depth) error")
    dropout: float = key(0.0, ge=0, le=1, dynamic=True,
                         doc="lidar, depth_camera: probability that a return is lost")
    delay: int = key(0, ge=0, doc="control steps by which the other robots are seen late (static; every sensor)")


@dataclass
class Metrics:
    arrival_radius: float = key(0.1, gt=0, dynamic=True, doc="[m] a robot this close to its goal has arrived and is "
                                                            "removed")
    collision_distance: float = key(0.2, ge=0, dynamic=True, doc="[m] centre distance below which two robots "
                                                                 "collide")
    contact_tolerance: float = key(0.0, ge=0, dynamic=True,
                                   doc="[m] a contact counts as a collision only this far inside (robot-robot and "
                                       "robot-obstacle); 0: the released code's strict test")


@dataclass
class Mc:
    runs: int = key(255, ge=1, doc="perturbed runs per grid point; run 0, the nominal, is added: "
                                   "mc.runs=N runs N + 1")
    seed: int = key(0, ge=0, le=2**32 - 1, dynamic=True,
                    doc="the sweep's seed: run i's start jitter (and a ray sensor's noise) from (seed, i)")
    init_noise: float = key(0.02, ge=0, dynamic=True, doc="[m] std of the start jitter (x, y)")
    chunk: int = key(256, ge=1, doc="runs per compiled batch")
    shard: Optional[str] = key(None, check=_shard, allowed="null or 'i/n' with integers 0 <= i < n",
                               doc="run only the runs with index % n == i of every grid point (merge: python -m "
                                   "lpjax.merge)")
    devices: int = key(0, ge=0, doc="JAX devices to shard a chunk over (0: all local devices)")
    compile_cache: Optional[str] = key("${oc.env:LPJAX_COMPILE_CACHE,'~/.cache/lpjax/jax-cache'}",
                                       doc="JAX persistent compilation cache: $LPJAX_COMPILE_CACHE if set, else "
                                           "~/.cache/lpjax/jax-cache (null: off)")


@dataclass
class Sensitivity:
    """The gradient mode's settings (lpjax.sensitivity, docs/sensitivity.md)."""

    relax: bool = key(False, doc="the smooth liveness threshold, arrival and run end of lpjax.sim.relax (static; "
                                 "lpjax.sensitivity turns it on unless set false)")
    liveness_temperature: float = key(0.02, gt=0, dynamic=True,
                                      doc="[rad] relax: a pair acts with weight sigmoid((thresh - ell) / T)")
    fade_time: float = key(0.1, gt=0, dynamic=True,
                           doc="[s] relax: an arrived robot fades from the others' view over about this time")
    distance_temperature: float = key(0.01, gt=0, dynamic=True,
                                      doc="[m] soft minimum over time of the distance outcomes (log-sum-exp)")
    region_temperature: float = key(0.02, gt=0, dynamic=True,
                                    doc="[m] width of the smooth edge of the constrained region's weight")


@dataclass
class ConfigSchema:
    scenario: ScenarioSchema = field(default_factory=ScenarioSchema)
    controller: ControllerSchema = field(default_factory=ControllerSchema)
    orca: Orca = field(default_factory=Orca)
    mpc: Mpc = field(default_factory=Mpc)
    mpnet: Mpnet = field(default_factory=Mpnet)
    fidelity: FidelitySchema = field(default_factory=FidelitySchema)
    sim: Sim = field(default_factory=Sim)
    plant: Plant = field(default_factory=Plant)
    nominal: Nominal = field(default_factory=Nominal)
    tracking: Tracking = field(default_factory=Tracking)
    cbf: Cbf = field(default_factory=Cbf)
    liveness: Liveness = field(default_factory=Liveness)
    sensor: Sensor = field(default_factory=Sensor)
    metrics: Metrics = field(default_factory=Metrics)
    mc: Mc = field(default_factory=Mc)
    sensitivity: Sensitivity = field(default_factory=Sensitivity)
    record: List[int] = key([], check=_run_indices, doc="run indices whose trajectories are kept and plotted")
    plots: bool = key(False, doc="write the figures (lpjax.figures.plots, docs/figures.md) beside the results at the end")


ConfigStore.instance().store(name="lpjax_schema", node=ConfigSchema)


@dataclass(frozen=True)
class KeySpec:
    """One leaf of the schema: dotted key, annotation, optional (null allowed), metadata."""

    key: str
    annotation: Any
    optional: bool
    meta: dict

    @property
    def kind(self) -> str:
        base = self.annotation
        if base in (int, "int"):
            return "int"
        if base in (float, "float"):
            return "float"
        if base in (bool, "bool"):
            return "bool"
        if base in (str, "str"):
            return "str"
        return "any"

    def allowed(self) -> str:
        m = self.meta
        if m.get("allowed"):
            return m["allowed"]
        if m.get("check") is not None:
            return m["check"](object()) or "valid"
        kind = self.kind
        if kind == "bool":
            text = "true or false"
        elif kind == "str":
            text = f"one of [{', '.join(m['choices'])}]" if m.get("choices") else "a string"
        else:
            text = "an integer" if kind == "int" else ("a number" if m.get("infinite") else "a finite number")
            bounds = _bounds_text(m)
            if bounds:
                text += " " + bounds
        return ("null or " + text) if self.optional else text


def _fmt_bound(value) -> str:
    if value == math.pi:
        return "pi"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _bounds_text(m: dict) -> str:
    low = ("[", m["ge"]) if m.get("ge") is not None else (("(", m["gt"]) if m.get("gt") is not None else None)
    high = ("]", m["le"]) if m.get("le") is not None else ((")", m["lt"]) if m.get("lt") is not None else None)
    if low and high:
        return f"in {low[0]}{_fmt_bound(low[1])}, {_fmt_bound(high[1])}{high[0]}"
    if low:
        return (">= " if low[0] == "[" else "> ") + _fmt_bound(low[1])
    if high:
        return ("<= " if high[0] == "]" else "< ") + _fmt_bound(high[1])
    return ""


def _unwrap(annotation) -> tuple[Any, bool]:
    """(base annotation, optional) of an annotation string/type from ``from __future__ annotations``."""
    if isinstance(annotation, str):
        if annotation.startswith("Optional[") and annotation.endswith("]"):
            return annotation[len("Optional["):-1], True
        return annotation, False
    return annotation, False


def _schema_classes():
    return {cls.__name__: cls for cls in (Region, Obstacles, ScenarioSchema, ControllerSchema, Orca, Mpc, Mpnet, FidelitySchema, Sim,
                                          Plant, Nominal, Tracking, Cbf, Liveness, Sensor, Metrics, Mc, Sensitivity,
                                          ConfigSchema)}


def _walk(cls, prefix: str, leaves: dict, nodes: dict) -> None:
    classes = _schema_classes()
    nodes[prefix] = cls
    for f in dataclasses.fields(cls):
        name = f"{prefix}.{f.name}" if prefix else f.name
        base, optional = _unwrap(f.type)
        if isinstance(base, str) and base in classes:
            _walk(classes[base], name, leaves, nodes)
        else:
            leaves[name] = KeySpec(name, base, optional, dict(f.metadata))


#: Every leaf key (dotted) -> its :class:`KeySpec`; ``NODES``: every dict node -> its dataclass.
KEYS: dict[str, KeySpec] = {}
NODES: dict[str, type] = {}
_walk(ConfigSchema, "", KEYS, NODES)

#: Keys that only change traced arrays (initial conditions or SimParams): sweeping them shares a compile.
DYNAMIC_KEYS = frozenset(k for k, spec in KEYS.items() if spec.meta.get("dynamic"))


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_finite_number(value) -> bool:
    return _is_number(value) and math.isfinite(value)


def value_error(spec: KeySpec, value) -> str | None:
    """Why ``value`` is not allowed for ``spec`` (None when it is)."""
    m = spec.meta
    if value is None:
        return None if spec.optional else spec.allowed()
    if m.get("check") is not None:
        return m["check"](value)
    kind = spec.kind
    if kind == "bool":
        ok = isinstance(value, bool)
    elif kind == "str":
        ok = isinstance(value, str) and (not m.get("choices") or value in m["choices"])
    elif kind in ("int", "float"):
        ok = _is_int(value) if kind == "int" else _is_number(value)
        if ok and isinstance(value, float):
            ok = not math.isnan(value) and (m.get("infinite") or math.isfinite(value))
        if ok:
            ok = ((m.get("ge") is None or value >= m["ge"]) and (m.get("gt") is None or value > m["gt"])
                  and (m.get("le") is None or value <= m["le"]) and (m.get("lt") is None or value < m["lt"]))
    else:
        ok = True
    return None if ok else spec.allowed()


def _show(value) -> str:
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    return str(value)


def error_line(key_name: str, value, allowed: str) -> str:
    """The one-line message: ``key=value: must be <allowed>``."""
    return f"{key_name}={_show(value)}: must be {allowed}"


def suggestion(value, options) -> str:
    """`` (did you mean X?)`` for the option closest to a mistyped string ``value`` (else "")."""
    if not isinstance(value, str):
        return ""
    close = difflib.get_close_matches(value, [str(o) for o in options], n=1)
    return f" (did you mean {close[0]}?)" if close else ""


def _choice_error(key_name: str, value, spec: KeySpec, problem: str) -> str:
    """The error line of a bad value, with the closest choice of a string key with choices."""
    line = error_line(key_name, value, problem)
    if spec.kind == "str" and spec.meta.get("choices"):
        line += suggestion(value, spec.meta["choices"])
    return line


def unknown_key_line(key_name: str, value, shown: str | None = None) -> str:
    """``key=value: unknown key`` with the keys allowed at the first unknown level and the closest match."""
    parts = key_name.split(".")
    depth = next((i for i in range(1, len(parts) + 1) if ".".join(parts[:i]) not in KEYS and ".".join(parts[:i])
                  not in NODES), len(parts))
    parent = ".".join(parts[:depth - 1])
    unknown = ".".join(parts[:depth])
    siblings = sorted(k.rpartition(".")[2] for k in list(KEYS) + list(NODES) if k and k.rpartition(".")[0] == parent)
    text = f"{shown or f'{key_name}={_show(value)}'}: unknown key {unknown}; {parent or 'the top level'} has " \
           f"{', '.join(siblings)}"
    candidates = [k for k in list(KEYS) + list(NODES) if k and k.rpartition(".")[0] == parent]
    close = difflib.get_close_matches(unknown, candidates, n=1)
    if close:
        text += f" (did you mean {close[0]}?)"
    return text


def check_box(bounds, allowed, label: str, refusal: Callable[[str], str]) -> dict:
    """A box of key values (key -> (low, high)) checked for a study over ``allowed`` keys: a non-empty
    mapping, each key in ``allowed`` (else ``refusal(key)``, the one-line reason), low < high, both
    finite and allowed values of the key. Returns a plain dict of float pairs, in the given order.
    Raises :class:`ConfigError` with one line, ``label: ...``, naming the key, the value and what is allowed."""
    from collections.abc import Mapping

    if not isinstance(bounds, Mapping) or not bounds:
        raise ConfigError(f"bounds: {bounds!r}; must be a non-empty mapping key -> (low, high)")
    out = {}
    for key, pair in bounds.items():
        if key not in allowed:
            raise ConfigError(f"{label}: {refusal(key)}")
        try:
            low, high = (float(v) for v in pair)
        except (TypeError, ValueError):
            raise ConfigError(f"{label}: {key}={pair!r}; must be a pair (low, high) of numbers") from None
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ConfigError(f"{label}: {key}=({low:g}, {high:g}); must be finite with low < high")
        for value in (low, high):
            problem = value_error(KEYS[key], value)
            if problem is not None:
                raise ConfigError(f"{label}: " + error_line(key, value, problem))
        out[key] = (low, high)
    return out


def check_override(key_name: str, values: list, group_options: dict[str, list[str]] | None = None) -> None:
    """Check one command-line override (every element of a sweep) before anything is composed.

    ``key_name`` is the dotted key (or a group name); ``values`` the parsed values. Raises
    :class:`ConfigError`. Hydra's own keys (``hydra.*``, ``hydra/...``) are left to Hydra.
    """
    if key_name == "hydra" or key_name.startswith(("hydra.", "hydra/")):
        return
    if key_name in GROUPS:
        options = (group_options or {}).get(key_name)
        for value in values:
            if options is not None and value not in options:
                raise ConfigError(error_line(key_name, value, f"one of [{', '.join(options)}]")
                                  + suggestion(value, options))
        return
    spec = KEYS.get(key_name)
    if spec is None:
        if key_name in NODES:
            for value in values:  # a whole node (e.g. scenario.region={...}): its keys are checked once composed
                if not isinstance(value, dict):
                    keys = sorted(k.rpartition(".")[2] for k in list(KEYS) + list(NODES)
                                  if k and k.rpartition(".")[0] == key_name)
                    raise ConfigError(error_line(key_name, value, f"a mapping of {', '.join(keys)}"))
            return
        raise ConfigError(unknown_key_line(key_name, values[0] if values else None))
    for value in values:
        if isinstance(value, str) and "${" in value:
            continue  # an interpolation: checked once resolved
        problem = value_error(spec, value)
        if problem is not None:
            raise ConfigError(_choice_error(key_name, value, spec, problem))


def check_delete(key_name: str) -> None:
    """``~key``: a schema key or group cannot be deleted (every key is read); Hydra's own may be."""
    if key_name == "hydra" or key_name.startswith(("hydra.", "hydra/")):
        return
    if key_name in KEYS or key_name in NODES or key_name in GROUPS:
        raise ConfigError(f"~{key_name}: a key of the lpjax config cannot be deleted; set it to an allowed value "
                          "(lpjax/schema.py)")
    raise ConfigError(unknown_key_line(key_name, None, shown=f"~{key_name}"))


def validate(cfg) -> None:
    """Check a composed config (DictConfig or dict, without ``hydra``) against the schema.

    Unknown keys, wrong types, out-of-range values and inconsistent structure (goals vs starts,
    radii vs centres, ``record`` vs ``mc.runs``) raise :class:`ConfigError` with one line: first every
    key on its own, then the rules across keys (:func:`check_rules`).
    """
    if OmegaConf.is_config(cfg):
        try:
            data = OmegaConf.to_container(cfg, resolve=True)
        except Exception as error:  # an interpolation that does not resolve
            raise ConfigError(error_text(error)) from None
    else:
        data = cfg
    data = {k: v for k, v in data.items() if k != "hydra"}
    _check_node(data, "")
    check_dtype_range(data)
    check_rules(data)


def check_rules(data: dict) -> None:
    """The rules across keys of a composed config (plain dicts, every key already checked on its own by
    :func:`validate`): structure, the control method's combinations, the barrier's, the liveness
    step's and the sensor's. The method is asked, never named: its capability flags and its own
    ``validate`` hook (:class:`lpjax.controllers.base.Controller`). Raises :class:`ConfigError`."""
    # lpjax.controllers' modules import JAX: asked here, when a config is validated, so that the
    # config layer itself stays light (--help, the -m parent process)
    from lpjax import controllers

    # structure across keys
    starts, goals = data["scenario"]["starts"], data["scenario"]["goals"]
    if len(goals) != len(starts) or len(goals[0]) != len(starts[0]):
        raise ConfigError(error_line("scenario.goals", goals, f"one goal per start, like scenario.starts={starts}"))
    _check_family(data)
    centers, radii = data["scenario"]["obstacles"]["centers"], data["scenario"]["obstacles"]["radii"]
    if isinstance(radii, list) and len(radii) != len(centers):
        raise ConfigError(error_line("scenario.obstacles.radii", radii, f"one radius per centre ({len(centers)})"))
    replayed, method = data["controller"]["replayed_robot"], data["controller"]["method"]
    controller = controllers.get(method)
    if replayed >= len(starts):
        raise ConfigError(error_line("controller.replayed_robot", replayed,
                                     f"-1 or a robot index in [0, {len(starts)}) (scenario.starts)"))
    if replayed >= 0 and len(starts) < 2:
        raise ConfigError(error_line("controller.replayed_robot", replayed,
                                     "-1 with one robot (a replay needs another robot to control)"))
    if replayed >= 0 and not controller.replays_robot:
        raise ConfigError(error_line("controller.replayed_robot", replayed, f"-1 with controller.method={method} "
                                     f"(a replay needs method {_methods_where(lambda c: c.replays_robot)})"))
    controller.validate(data)  # the method's own rules
    # the liveness step, and its keys, only where a method has that step and it is switched on
    has_step = controller.liveness_step == "optional"
    step_on = has_step and data["controller"]["liveness"]
    if data["controller"]["liveness"] and not has_step:
        raise ConfigError(error_line("controller.liveness", True, f"false with controller.method={method} "
                                     f"(only {_methods_with_liveness_step()} has a liveness step)"))
    off_plane = [name for name in ("starts", "goals") if any(len(p) == 3 and p[2] != 0 for p in data["scenario"][name])]
    if off_plane and data["fidelity"]["planar_clamp"]:
        raise ConfigError(error_line("fidelity.planar_clamp", True, f"false with scenario={data['scenario']['name']} "
                                     f"(its scenario.{off_plane[0]} leave the plane z = 0 the clamp holds)"))
    if off_plane and controller.planar_only:
        plane_free = _methods_where(lambda c: not c.planar_only)
        raise ConfigError(error_line("controller.method", method, f"one of [{plane_free}] with "
                                     f"scenario={data['scenario']['name']} (its scenario.{off_plane[0]} leave the "
                                     f"plane z = 0; {method} plans in that plane)"))
    cbf = data["cbf"]
    if cbf["barrier"] != "nearest" and data["fidelity"]["derivatives"] != "analytic":
        raise ConfigError(error_line("cbf.barrier", cbf["barrier"],
                                     f"nearest with fidelity.derivatives={data['fidelity']['derivatives']} (the "
                                     "quadratic fit is the nearest-point barrier's; softmin and multi are analytic)"))
    if cbf["in_plane"] and not data["fidelity"]["planar_clamp"]:
        raise ConfigError(error_line("cbf.in_plane", True, "false with fidelity.planar_clamp=false (the plane is the "
                                     "clamp's)"))
    if cbf["infeasible"] != "least_violation" and cbf["neighbor_motion"] != "reciprocal":
        raise ConfigError(error_line("cbf.infeasible", cbf["infeasible"], "least_violation with "
                                     f"cbf.neighbor_motion={cbf['neighbor_motion']} (the braking split re-splits "
                                     "reciprocal rows)"))
    if cbf["barrier"] == "braking" and cbf["neighbor_motion"] != "reciprocal":
        raise ConfigError(error_line("cbf.neighbor_motion", cbf["neighbor_motion"], "reciprocal with "
                                     "cbf.barrier=braking (its robot rows split each pair's condition in halves)"))
    if cbf["neighbor_motion"] in ("reciprocal", "margin", "reciprocal_braking") and cbf["barrier"] == "softmin":
        raise ConfigError(error_line("cbf.neighbor_motion", cbf["neighbor_motion"], "none or velocity with "
                                     "cbf.barrier=softmin (a soft-min row mixes owners; reciprocal and margin act on "
                                     "one robot's row)"))
    for name, default, allowed in (("multi_order", "distance", ROW_BARRIERS), ("sampling_margin", "none", ("multi",)),
                                   ("robot_rows", 0, ROW_BARRIERS + ("braking",))):
        if cbf[name] != default and cbf["barrier"] not in allowed:
            raise ConfigError(error_line(f"cbf.{name}", cbf[name],
                                         f"{default} with cbf.barrier={cbf['barrier']} (a choice of the rows of "
                                         f"cbf.barrier={' or '.join(allowed)})"))
    liveness = data["liveness"]
    without = f"controller.method={method}" if not has_step else "controller.liveness=false"
    if liveness["hold"] != "none" and not step_on:
        raise ConfigError(error_line("liveness.hold", liveness["hold"], f"none with {without} (only "
                                     f"{_methods_with_liveness_step()}'s liveness step holds a yield)"))
    if liveness["rule"] != "pairwise":
        if not step_on:
            raise ConfigError(error_line("liveness.rule", liveness["rule"], f"pairwise with {without} (only "
                                         f"{_methods_with_liveness_step()} has a liveness step)"))
        for other, value, needed, why in (
                ("liveness.hold", liveness["hold"], "none", "the set rule projects afresh each step"),
                ("fidelity.perturbation", data["fidelity"]["perturbation"], "speed_reference",
                 "the set rule's speeds act through the reference speed"),
                ("sensitivity.relax", data["sensitivity"]["relax"], False,
                 "the relaxed threshold blends pairwise factors")):
            if value != needed:
                shown = _show(value) if isinstance(value, bool) else value
                raise ConfigError(error_line("liveness.rule", liveness["rule"],
                                             f"pairwise with {other}={shown} ({why})"))
    if liveness["hold"] == "angle" and liveness["release_thresh"] < liveness["thresh"]:
        raise ConfigError(error_line("liveness.release_thresh", liveness["release_thresh"],
                                     f">= liveness.thresh={liveness['thresh']:g} with liveness.hold=angle "
                                     "(the release is the detection's hysteresis)"))
    _check_sensor(data, controller)
    runs = data["mc"]["runs"]
    if any(r > runs for r in data["record"]):
        raise ConfigError(error_line("record", data["record"], f"a list of run indices in [0, mc.runs={runs}]"))


#: ``sim.dtype`` -> (its smallest normal, its largest finite) magnitude: a number beyond the largest
#: overflows to inf in the run, a nonzero one below the smallest normal is a subnormal that XLA's CPU
#: code flushes to 0 (a key > 0 would be 0).
FLOAT_RANGES = {"float32": (2.0 ** -126, (2.0 - 2.0 ** -23) * 2.0 ** 127),
                "float64": (sys.float_info.min, sys.float_info.max)}

#: The structure checks of the keys whose numbers become arrays of ``sim.dtype`` besides the float keys:
#: points, radii, the inertia, the region's corners.
_ARRAY_CHECKS = (_points, _maybe_empty_points, _radii, _inertia, _box_corner)


def _numbers(value):
    """Every number in ``value`` (a number or nested lists), bools excluded."""
    if isinstance(value, list):
        for item in value:
            yield from _numbers(item)
    elif _is_number(value):
        yield value


def check_dtype_range(data: dict) -> None:
    """Every number that reaches a traced array fits ``sim.dtype``: 0, +-inf where the key allows it
    (``infinite=True``, the region's corners; :func:`value_error` decided that), or a magnitude in
    :data:`FLOAT_RANGES` (``liveness.zeta=1e308`` is a valid ratio but inf in float32). ``data``: a
    composed config (plain dict) whose keys :func:`value_error` has checked. Raises
    :class:`ConfigError` with one line naming the key, the value and what is allowed."""
    dtype = data["sim"]["dtype"]
    smallest, largest = FLOAT_RANGES[dtype]
    for name, spec in KEYS.items():
        if spec.kind != "float" and spec.meta.get("check") not in _ARRAY_CHECKS:
            continue  # strings, bools, counts and indices: no float array
        value = data
        for part in name.split("."):
            value = value[part]
        for number in _numbers(value):
            if number == 0 or (isinstance(number, float) and math.isinf(number)):
                continue
            if not smallest <= abs(number) <= largest:
                infinite = ", +-inf" if spec.meta.get("infinite") or spec.meta.get("check") is _box_corner else ""
                held = f"|x| in [{smallest:.6g}, {largest:.6g}], 0{infinite}"
                raise ConfigError(error_line(name, value, f"{spec.allowed()} that {dtype} holds (sim.dtype={dtype}: "
                                                          f"{held})"))


def _methods_where(capable: Callable[[Any], bool]) -> str:
    """The registered methods whose controller is ``capable`` (a predicate on it), comma-separated, in
    the registry's order: what a rule's message offers instead of the method it refused."""
    from lpjax import controllers  # imports JAX: only when a rule refuses a config (see check_rules)

    return ", ".join(name for name in controllers.names() if capable(controllers.get(name)))


def _methods_with_liveness_step() -> str:
    return _methods_where(lambda c: c.liveness_step == "optional")


def _check_sensor(data, controller) -> None:
    """The sensor's combinations (lpjax.sensing.sensors): imperfections only on the ray sensors, a controller
    that reads the point cloud for them (``controller``: the config's method), no sphere-grid margin, no
    gradient mode."""
    sensor, method = data["sensor"], data["controller"]["method"]
    model = sensor["model"]
    if model == "exact":
        for name, default, shown in (("noise", 0.0, "0"), ("dropout", 0.0, "0"), ("range", math.inf, ".inf")):
            if sensor[name] != default:
                raise ConfigError(error_line(f"sensor.{name}", sensor[name],
                                             f"{shown} with sensor.model=exact (range noise, dropout and a range "
                                             "limit are the ray sensors': sensor=lidar or sensor=depth_camera)"))
    else:
        if not controller.reads_point_cloud:
            readers = _methods_where(lambda c: c.reads_point_cloud)
            raise ConfigError(error_line("sensor.model", model, f"exact with controller.method={method} (it plans "
                                         "from the true obstacles, not a point cloud; a ray sensor feeds the "
                                         f"point-cloud CBF controllers: {readers})"))
        if data["cbf"]["robot_rows"]:
            raise ConfigError(error_line("cbf.robot_rows", data["cbf"]["robot_rows"], f"0 with sensor.model={model} "
                                         "(the robots' own rows are the exact sensor's)"))
        if data["cbf"]["barrier"] in ("body", "braking"):
            raise ConfigError(error_line("cbf.barrier", data["cbf"]["barrier"], f"nearest, softmin or multi with "
                                         f"sensor.model={model} (the {data['cbf']['barrier']} barrier needs the "
                                         "spheres' centres, which a ray sensor does not give)"))
        if data["cbf"]["sampling_margin"] != "none":
            raise ConfigError(error_line("cbf.sampling_margin", data["cbf"]["sampling_margin"],
                                         f"none with sensor.model={model} (cover is the sampled spheres' margin)"))
    if data["sensitivity"]["relax"] and (model != "exact" or sensor["delay"] > 0):
        raise ConfigError(error_line("sensitivity.relax", True, "false with sensor.model=" + model
                                     + (f" and sensor.delay={sensor['delay']}" if sensor["delay"] else "")
                                     + " (the gradient mode's fading is the exact, undelayed sensor's)"))


#: The scenario keys only a scenario family reads (each None unless scenario.family is set).
FAMILY_KEYS = ("count", "extent", "gap", "obstacle_count")


def _check_family(data: dict) -> None:
    """scenario.family's numbers only with a family; layout_seed only where the family draws."""
    scenario = data["scenario"]
    family = scenario.get("family")
    if family is None:
        for name in FAMILY_KEYS:
            if scenario.get(name) is not None:
                raise ConfigError(error_line(f"scenario.{name}", scenario[name], "null without scenario.family (this "
                                             "scenario lists its own starts, goals and obstacles)"))
    if scenario.get("layout_seed", 0) != 0 and family != "random_field":
        raise ConfigError(error_line("scenario.layout_seed", scenario["layout_seed"],
                                     f"0 with scenario.family={_show(family)} (only random_field draws its layout)"))


def _check_node(node, prefix: str) -> None:
    if not isinstance(node, dict):
        raise ConfigError(error_line(prefix, node, "a mapping"))
    for name, value in node.items():
        full = f"{prefix}.{name}" if prefix else name
        if full in NODES:
            _check_node(value, full)
        elif full in KEYS:
            if value == "???":
                raise ConfigError(error_line(full, value, "set (it has no default)"))
            problem = value_error(KEYS[full], value)
            if problem is not None:
                raise ConfigError(_choice_error(full, value, KEYS[full], problem))
        else:
            raise ConfigError(unknown_key_line(full, value))
    required = [k for k in list(KEYS) + list(NODES)
                if k and k.rpartition(".")[0] == prefix and k.rpartition(".")[2] not in node]
    if required:
        allowed = KEYS[required[0]].allowed() if required[0] in KEYS else "a mapping"
        raise ConfigError(error_line(required[0], None, allowed + " (the key is missing)"))
