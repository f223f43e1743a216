"""Process set-up before JAX starts: how many devices a batch is sharded over, and the compile cache.

Call :func:`configure` once, before anything creates a JAX array (the sweep and the bench do it
first thing). It

- exposes the CPU cores as JAX CPU devices (``jax_num_cpu_devices``; ``vmap`` alone keeps a batch
  on one core): ``devices=0`` means one device per core. On a GPU machine the accelerators are the
  default devices and nothing CPU-specific is forced; ``devices=0`` then means all of them.
- turns on JAX's persistent compilation cache (``jax_compilation_cache_dir``), so a sweep started as
  a separate process with the same static configuration loads its program instead of compiling it.
  Default location (``mc.compile_cache``'s default, :mod:`lpjax.config.schema`): ``$LPJAX_COMPILE_CACHE`` if set,
  else ``~/.cache/lpjax/jax-cache``; ``compile_cache=None`` or ``""`` turns it off.

- turns on double precision (``jax_enable_x64``) when a config asks for ``sim.dtype=float64``:
  without it JAX silently makes every float64 array float32.

Config keys: ``mc.devices`` (int >= 0, 0 = all), ``mc.compile_cache`` (path, or null / "" = off) and
``sim.dtype``.
"""

from __future__ import annotations

import os
from typing import Any, NamedTuple

from lpjax.config.compose import compose_points, expand_overrides
from lpjax.config.schema import ConfigError

#: Marker for "use the default cache location".
DEFAULT = "default"

#: The JAX monitoring event (seconds) of loading a compiled chunk program on the other devices
#: (:func:`lpjax.engine.batching.device_programs`).
LOAD_EVENT = "/lpjax/batching/load_duration"

#: Compile-time events: JAX's (tracing, lowering, backend compile or persistent-cache load) and
#: :data:`LOAD_EVENT`; the sweep and the bench count the wall time they cover as compile time.
COMPILE_EVENTS = ("/jax/core/compile/backend_compile_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
                  "/jax/core/compile/jaxpr_trace_duration", LOAD_EVENT)

_state: dict[str, Any] = {"devices": 0, "configured": False}


class RuntimeSetup(NamedTuple):
    """What :func:`configure` set: requested devices (0 = all), cache directory (None = off), and
    whether JAX had already started (then the device count could not be changed)."""

    devices: int
    compile_cache: str | None
    backend_was_running: bool


def default_cache_dir() -> str:
    """``$LPJAX_COMPILE_CACHE``, else ``~/.cache/lpjax/jax-cache`` (the default of ``mc.compile_cache``)."""
    return os.path.expanduser(os.environ.get("LPJAX_COMPILE_CACHE") or os.path.join("~", ".cache", "lpjax", "jax-cache"))


def _backend_running() -> bool:
    from jax._src import xla_bridge

    return bool(xla_bridge.backends_are_initialized())


def configure(devices: int = 0, compile_cache: str | None = DEFAULT, x64: bool = False) -> RuntimeSetup:
    """Set the device count and the persistent compilation cache; call before JAX starts.

    ``devices``: CPU devices to expose and shard over (0 = one per core; on a GPU all GPUs).
    ``compile_cache``: a directory, ``DEFAULT`` (see :func:`default_cache_dir`), or None / "" (off).
    If JAX is already running the device count stays as it is (batches use what exists).
    ``x64``: enable float64 (needed by ``sim.dtype=float64``; never turned off once on).
    """
    import jax

    if not isinstance(devices, int) or isinstance(devices, bool) or devices < 0:
        raise ValueError(f"mc.devices={devices!r}: must be an integer >= 0 (0 = all)")
    running = _backend_running()
    if not running:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        # only the CPU platform reads this; a GPU stays the default backend
        jax.config.update("jax_num_cpu_devices", devices or cores)
    if x64:
        jax.config.update("jax_enable_x64", True)
    cache = default_cache_dir() if compile_cache == DEFAULT else (os.path.expanduser(compile_cache) if compile_cache else None)
    if cache:
        os.makedirs(cache, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", cache)
        # cache every program (JAX by default skips those compiled in under a second)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    else:
        jax.config.update("jax_compilation_cache_dir", None)
    _state.update(devices=devices, configured=True)
    return RuntimeSetup(devices, cache, running)


def configure_from_config(cfg, x64: bool | None = None) -> RuntimeSetup:
    """:func:`configure` from a composed config's ``mc.devices`` and ``mc.compile_cache``; float64
    when ``x64`` (default: when its ``sim.dtype`` is float64)."""
    mc = cfg.mc
    x64 = cfg.sim.get("dtype", "float32") == "float64" if x64 is None else x64
    return configure(int(mc.get("devices", 0)), mc.get("compile_cache", DEFAULT), x64)


def configure_from_overrides(overrides: list[str]) -> RuntimeSetup | None:
    """Compose the config of ``overrides`` (sweeps: the first grid point) and :func:`configure` from it.

    Bad overrides are left for the caller's own composition to report: then nothing is set and
    None is returned.
    """
    try:

        _, points = expand_overrides([o for o in overrides if not o.startswith("-")])
        (cfg, _), = compose_points(points[:1])
        return configure_from_config(cfg)
    except Exception:  # reported, with its one-line message, by the run that follows
        return None


def shard_devices(count: int | None = None) -> list:
    """The devices a batch is sharded over: the first ``count`` default devices (None: the
    configured ``mc.devices``; 0: all)."""
    import jax

    count = _state["devices"] if count is None else count
    available = jax.devices()
    if count and count > len(available):

        raise ConfigError(f"mc.devices={count}: only {len(available)} {available[0].platform} device(s) available")
    return available[:count] if count else available
