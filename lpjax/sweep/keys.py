"""What a sweep says about its keys beyond their values: the derived keys (defaults computed from other
keys, :data:`lpjax.config.derived.DERIVED_KEYS`) that followed their inputs, their resolved values as
columns, one console line when a swept key moves one, and one line for a swept key that the controller
does not read.

Which keys a controller reads is asked of the controller, never its name: the shared sections it
acts through by its capability flags (:class:`lpjax.controllers.base.Controller`: ``liveness.*`` only
with ``liveness_step="optional"`` and ``controller.liveness``; ``cbf.*`` only with ``point_cloud_cbf``
or ``reads_barrier_derivatives``), a method's own section (``orca.*``, ``mpc.*``, ...: a top-level
section the simulator's shared trees do not hold) by whether its ``static_config`` / ``dynamic_params``
hooks read it.
"""

from __future__ import annotations

import functools

from lpjax.config.derived import DERIVED_KEYS
from lpjax.config.messages import wrap
from lpjax.config.schema import DYNAMIC_KEYS, GROUPS, NODES

#: The top-level sections every method shares (the simulator's trees, the run plan, the scenario); any
#: other top-level section of the schema is a method's own, read only through its controller's hooks.
SHARED_SECTIONS = frozenset({"scenario", "controller", "fidelity", "sim", "plant", "nominal", "tracking", "cbf",
                             "liveness", "sensor", "metrics", "mc", "sensitivity"})

#: How each derived key follows its inputs, in words (the console line).
FOLLOWS = {
    "liveness.thresh": "pi/4 - atan(1/liveness.zeta) [rad], the paper's",
    "sim.steps": "ceil(sim.horizon_multiple x T_line / sim.control_dt) control steps, T_line the farthest "
                 "robot's |goal - start| / nominal.preferred_speed",
}

#: At most this many values are listed in a console line.
SHOWN_VALUES = 6


def derived_columns(points) -> list[str]:
    """The derived keys that followed their default at one grid point at least (``GridPoint.derived``, as
    :func:`lpjax.config.compose.compose_points` fills it), in :data:`DERIVED_KEYS`' order: each is a column
    of runs.parquet and summary.csv with the value that ran at every point."""
    return [key for key in DERIVED_KEYS if any(getattr(p, "derived", {}).get(key) for p in points)]


def group_signature(point, cfg) -> tuple:
    """What one compiled program shares: the swept static keys' values (as written) and the resolved
    value of every static derived key (``sim.steps`` follows dynamic keys, ``nominal.preferred_speed`` and
    ``sim.control_dt``, unless set: points that differ in it cannot share a program)."""
    from omegaconf import OmegaConf

    swept = tuple(sorted((k, v) for k, v in point.values.items() if k not in DYNAMIC_KEYS))
    derived = tuple((key, OmegaConf.select(cfg, key)) for key in DERIVED_KEYS if key not in DYNAMIC_KEYS)
    return swept + derived


def moves(swept: str, key: str) -> bool:
    """Whether swept key (or group) ``swept`` is among the inputs of derived ``key``: an input itself, a
    config group or node above one (a group sets any key), or a scenario key (the family's numbers make its
    starts and goals)."""
    if swept in GROUPS:
        return True
    for source in DERIVED_KEYS[key]:
        if source == swept or source.startswith(swept + "."):
            return True
        if source.startswith("scenario.") and swept.startswith("scenario."):
            return True
    return False


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _varies_with(swept: str, key: str, here, points, values, grid_keys) -> bool:
    """Whether derived ``key``'s value (``values``: point -> value, over the points ``here`` where it
    followed its inputs) changes with ``swept`` alone somewhere in the grid (the other swept keys held)."""
    buckets: dict = {}
    for i in here:
        rest = tuple(points[i].values.get(k) for k in grid_keys if k != swept)
        buckets.setdefault(rest, set()).add(values[i])
    return any(len(found) > 1 for found in buckets.values())


def derived_lines(points, configs, grid_keys) -> list[str]:
    """One line per derived key that followed its inputs and took more than one value over the grid
    points: what it follows, its resolved values by the swept keys that moved it."""
    from omegaconf import OmegaConf

    lines = []
    for key in DERIVED_KEYS:
        here = [i for i, p in enumerate(points) if getattr(p, "derived", {}).get(key)]
        values = {i: OmegaConf.select(configs[i][0], key) for i in here}
        if len(set(values.values())) < 2:
            continue
        inputs = [k for k in grid_keys if moves(k, key) and _varies_with(k, key, here, points, values, grid_keys)]
        pairs = {}
        for i in here:
            label = ", ".join(f"{k}={points[i].values[k]}" for k in inputs) or f"point {i}"
            pairs.setdefault(label, values[i])
        listed = [f"{_cell(v)} at {label}" for label, v in pairs.items()]
        if len(listed) > SHOWN_VALUES:
            listed = listed[:SHOWN_VALUES] + [f"... ({len(listed)} in all)"]
        text = (f"{key} follows {', '.join(inputs) or 'the grid'} (left unset: {FOLLOWS[key]}): "
                f"{'; '.join(listed)}; set {key} to hold it")
        if key not in DYNAMIC_KEYS and any(k in DYNAMIC_KEYS for k in inputs):
            text += " (each of its values compiles on its own)"
        lines += wrap(text + ".", "note  ", "      ")
    return lines


class _Reads:
    """A composed config that records which top-level sections are read from it."""

    def __init__(self, cfg):
        self._cfg = cfg
        self.sections = set()

    def __getattr__(self, name):
        self.sections.add(name)
        return getattr(self._cfg, name)

    def __getitem__(self, name):
        self.sections.add(name)
        return self._cfg[name]

    def __contains__(self, name):
        return name in self._cfg

    def get(self, name, default=None):
        self.sections.add(name)
        return self._cfg.get(name, default)


def hook_sections(controller, cfg) -> frozenset | None:
    """The top-level sections a controller's ``static_config`` and ``dynamic_params`` hooks read of
    ``cfg`` (None when a hook fails on it: then nothing is claimed)."""
    reads = _Reads(cfg)
    try:
        controller.static_config(reads)
        controller.dynamic_params(reads, "float32")
    except Exception:  # noqa: BLE001 (a hook that cannot run here says nothing about what it reads)
        return None
    return frozenset(reads.sections)


@functools.lru_cache(maxsize=None)
def _method_sections() -> frozenset:
    return frozenset(node for node in NODES if node and "." not in node and node not in SHARED_SECTIONS)


def ignored_because(key: str, cfg) -> str | None:
    """Why the controller of ``cfg`` does not read ``key`` (one clause), or None when it does (or when
    that cannot be told)."""
    from lpjax import controllers  # imports JAX: only when a sweep reports

    section = key.split(".")[0]
    method = str(cfg.controller.method)
    if method not in controllers.names():
        return None
    controller = controllers.get(method)
    if section == "liveness":
        if controller.liveness_step != "optional":
            return "it has no liveness step (liveness.* is read only by a method with one)"
        if not bool(cfg.controller.liveness):
            return "its liveness step is off (controller.liveness=false)"
        return None
    if section == "cbf":
        if controller.point_cloud_cbf or controller.reads_barrier_derivatives:
            return None
        clause = "its safety is not the point-cloud barrier (cbf.* shapes only that constraint)"
        if key == "cbf.delta":
            clause += "; only the h < 0 count, h_negative_steps, measured with cbf.delta, moves"
        return clause
    if section in _method_sections():
        read = hook_sections(controller, cfg)
        if read is not None and section not in read:
            return f"{section}.* is another method's own section (its hooks read none of it)"
    return None


def ignored_lines(configs, grid_keys) -> list[str]:
    """One line per swept key that the controller of some grid point does not read: the runs there are
    the same at every value of it."""
    lines = []
    for key in grid_keys:
        if key in GROUPS or "." not in key:
            continue
        why = {}
        for cfg, _ in configs:
            reason = ignored_because(key, cfg)
            if reason is not None:
                why.setdefault(str(cfg.controller.method), reason)
        for method, reason in why.items():
            lines += wrap(f"{key} is swept, but controller.method={method} does not read it: {reason}; its runs "
                          f"there fly the same at every value.", "note  ", "      ")
    return lines
