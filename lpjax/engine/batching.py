"""Batching: many runs through one compiled program, in fixed-size chunks.

A batch is ``B`` runs of one static group: start positions (B, k, 3) and a :class:`SimParams`
whose leaves have a leading axis B (different grid points simply stack their parameters). The
batch is cut into chunks of ``chunk`` runs; the last chunk is padded (by repeating its last run)
so that every chunk has the same shape and the program compiles once.

With several devices (:func:`lpjax.engine.runtime.shard_devices`: the CPU cores exposed as devices, or
the GPUs) each chunk's runs are split evenly over them: every device runs the same single-device
program on its share (compiled once and loaded on each device, :func:`device_programs`), all
dispatched before any is waited for, with no communication. A run's result does not depend on
the batch it is in, so results do not depend on the device count either. (An SPMD program --
``shard_map`` or sharded ``jit`` -- was measured here to round some operations differently from
the single-device one: intersection, 32 runs, ``min_robot_distance`` up to 3e-7 m apart.)

Each device's share is rounded up to a multiple of :data:`LANES` runs. XLA vectorizes the batched
program across runs; with the default flags (FMA contraction on) the lanes of a vector loop and
those of a shorter remainder loop can round a * b + c differently, so a run's bits depended on
how many runs shared its program (measured: doorway, 400 steps, one device, the same 9 runs in
batches of 9, 17, 18, 24, 32 and 42 gave identical rows, in batches of 20 and 21 other ones). With
every share a whole number of vector widths, every run is computed by the same instructions
whatever ``mc.runs``, ``mc.chunk``, the device count or the shard split (tests/test_determinism.py).
"""

from __future__ import annotations

import collections
import concurrent.futures
import functools
import time
from typing import Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np

from lpjax.sim.rollout import rollout
from lpjax.sim.types import RunInputs, SimConfig, SimParams
from lpjax.engine.runtime import LOAD_EVENT, shard_devices
from lpjax.scenarios.scene import Scenario, initial_positions

#: Counts how often the batched rollout is traced (a sweep over dynamic keys traces once).
TRACE_COUNT = {"rollout": 0}


@functools.partial(jax.jit, static_argnames=("config",))
def simulate_chunk(seeds, noises, nominal, scenario: Scenario, params: SimParams, config: SimConfig,
                   inputs: RunInputs | None = None):
    """Run a chunk: seeds (C,) uint32, noises (C,), nominal (C,) bool, params with leading axis C,
    ``inputs``: the runs' :class:`~lpjax.sim.types.RunInputs` with leading axis C (None: none needed).

    Returns the per-run metrics (and records when ``config.record``), leaves with leading axis C.
    The program runs on the device its inputs are on.
    """
    TRACE_COUNT["rollout"] += 1

    def one(seed, noise, is_nominal, run_params, run_inputs):
        positions = initial_positions(scenario.starts, seed, noise.astype(scenario.starts.dtype), is_nominal)
        metrics, _, records = rollout(positions, scenario, run_params, config, run_inputs, seed)
        return metrics, records

    return jax.vmap(one)(seeds, noises, nominal, params, inputs)


#: Host-side inputs of a chunk: (seeds (C,), noises (C,), nominal (C,)) -> RunInputs with leading axis C.
InputsFn = Callable[[np.ndarray, np.ndarray, np.ndarray], RunInputs]


#: Each device's share of a chunk is a multiple of this many runs: a whole number of SIMD widths
#: (16 float32 lanes in an AVX-512 register, 8 in AVX2), so that no run falls in a remainder loop.
LANES = 16


def device_shares(chunk: int, total: int, width: int) -> tuple[int, int]:
    """The compiled batch size for ``chunk`` requested runs of ``total`` over ``width`` devices, and
    each device's share: the runs split evenly, each share rounded up to a multiple of :data:`LANES`."""
    share = -(-max(1, min(chunk, total)) // width)
    share = -(-share // LANES) * LANES
    return share * width, share


def iterate_chunks(
    seeds: np.ndarray,
    noises: np.ndarray,
    nominal: np.ndarray,
    params: SimParams,
    scenario: Scenario,
    config: SimConfig,
    chunk: int,
    progress: Callable[[int], None] | None = None,
    devices: int | None = None,
    run_inputs: InputsFn | None = None,
) -> Iterator[tuple[int, int, object]]:
    """Yield ``(start, stop, outputs)`` per chunk (outputs as numpy, padding dropped).

    ``devices``: how many devices to split each chunk over (None: as configured by
    :func:`lpjax.engine.runtime.configure`, all by default; 0: all). ``run_inputs``: computes the chunk's
    per-run inputs on the host before it is dispatched (e.g. MPNet's plans,
    :func:`lpjax.sim.from_config.run_inputs_from_config`). Only one chunk's outputs are held at a time;
    what the caller keeps is up to it.
    """
    total = len(seeds)
    targets = shard_devices(devices)
    width = len(targets)
    step = max(1, min(chunk, total))  # new runs per chunk; the compiled batch may hold more (padding)
    chunk, share = device_shares(chunk, total, width)
    placed_scenario = {}
    for start in range(0, total, step):
        stop = min(start + step, total)
        index = np.arange(start, start + chunk).clip(max=total - 1)  # pad with the last run
        inputs = None
        if run_inputs is not None:  # computed for the chunk's own runs only, then padded the same way
            planned = run_inputs(seeds[start:stop], noises[start:stop], nominal[start:stop])
            inputs = jax.tree.map(lambda x: np.asarray(x)[np.minimum(index - start, stop - start - 1)], planned)
        host = (seeds[index], noises[index], nominal[index], jax.tree.map(lambda x: np.asarray(x)[index], params),
                inputs)
        parts = []
        for i, device in enumerate(targets):
            if device not in placed_scenario:
                placed_scenario[device] = jax.device_put(scenario, device)
            part = jax.device_put(jax.tree.map(lambda x: x[i * share:(i + 1) * share], host), device)
            parts.append((part[0], part[1], part[2], placed_scenario[device], part[3], config, part[4]))

        # every device's share is dispatched before any is waited for, so they run at the same time
        if width == 1:
            pending = [simulate_chunk(*parts[0])]
        else:
            programs = device_programs(parts, targets)
            pending = [program(*part[:5], part[6]) for program, part in zip(programs, parts)]
        out = jax.tree.map(lambda *x: np.concatenate([np.asarray(v) for v in x]), *pending)
        out = jax.tree.map(lambda x: np.asarray(x)[: stop - start], out)
        if progress is not None:
            progress(stop - start)
        yield start, stop, out


#: Compiled chunk programs per (static config, argument shapes, devices), one per device.
_PROGRAMS: dict = {}
_CACHE_HITS = [0]  # JAX's persistent compile cache: hits so far (a listener counts them)


def clear_cache() -> None:
    """Forget every compiled chunk program (the jitted one's and the per-device copies)."""
    simulate_chunk.clear_cache()
    _PROGRAMS.clear()


def device_programs(parts: list[tuple], targets: list) -> list[Callable]:
    """The chunk program for each device in ``targets``, ``parts[i]`` being device i's arguments.

    Compiled once, for the first device, then loaded on the others: an executable is bound to a
    device only by the device assignment it is loaded with, so every device runs the very same
    machine code (the same bits as one device alone), and a machine with n cores exposed as n
    devices compiles once instead of n times. The serialized executable is kept beside JAX's
    persistent compile cache (whose CPU entries are keyed by device, so it cannot share one), so a
    later process loads it on every device. Where it cannot be serialized or loaded, each device
    compiles its own, as jit would.
    """
    signature = jax.tree.map(lambda x: (x.shape, x.dtype) if hasattr(x, "shape") else x, parts[0][:5] + parts[0][6:])
    key = (parts[0][5], str(jax.tree.structure(signature)), tuple(jax.tree.leaves(signature)),
           tuple(device.id for device in targets))
    if key in _PROGRAMS:
        return _PROGRAMS[key]
    lowered = simulate_chunk.lower(*parts[0])
    stored = _stored_program_path(lowered, targets[0])
    programs = None
    if stored is not None and stored.exists():
        started = time.perf_counter()
        try:
            payload = stored.read_bytes()
            programs = [_load_on(payload, lowered, device) for device in targets]
        except Exception:  # noqa: BLE001 -- unreadable or from another build: compile it again
            programs = None
        else:
            jax.monitoring.record_event_duration_secs(LOAD_EVENT, time.perf_counter() - started)
    if programs is None:
        _listen_to_cache_hits()
        hits = _CACHE_HITS[0]
        first = lowered.compile()
        programs = [first]
        started = time.perf_counter()
        try:
            # serialized at once: a CPU executable may not serialize once it has run, and one JAX
            # loaded from its cache serializes without parts of its code (measured: jaxlib 0.10.2)
            if _CACHE_HITS[0] != hits:
                raise RuntimeError("loaded from JAX's cache")
            from jax.experimental import serialize_executable

            payload = serialize_executable.serialize(first)[0]
            programs += [_load_on(payload, lowered, device) for device in targets[1:]]
            if stored is not None:
                _write_atomically(stored, payload)
        except Exception:  # noqa: BLE001 -- compile per device, in threads, as jit would
            with concurrent.futures.ThreadPoolExecutor(len(targets) - 1) as pool:
                programs = [first] + list(pool.map(lambda part: simulate_chunk.lower(*part).compile(), parts[1:]))
        else:
            jax.monitoring.record_event_duration_secs(LOAD_EVENT, time.perf_counter() - started)
    _PROGRAMS[key] = programs
    return programs


def _listen_to_cache_hits() -> None:
    if not _CACHE_HITS[1:]:
        def on_event(event: str, **_) -> None:
            if event == "/jax/compilation_cache/cache_hits":
                _CACHE_HITS[0] += 1

        jax.monitoring.register_event_listener(on_event)
        _CACHE_HITS.append(True)


def _stored_program_path(lowered, device):
    """Where the serialized chunk program is kept (None without a persistent compile cache): named by
    a hash of the program's text, the JAX and jaxlib versions, the XLA flags and the device kind."""
    import hashlib
    import os
    import pathlib

    directory = jax.config.jax_compilation_cache_dir
    if not directory:
        return None
    digest = hashlib.sha256()
    for part in (lowered.as_text(), jax.__version__, jax.lib.__version__, os.environ.get("XLA_FLAGS", ""),
                 device.platform, device.device_kind, device.client.platform_version):
        digest.update(str(part).encode())
        digest.update(b"\0")
    return pathlib.Path(directory) / "lpjax-chunk-programs" / digest.hexdigest()


def _write_atomically(path, payload: bytes) -> None:
    import os
    import tempfile

    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent)
    with os.fdopen(handle, "wb") as file:
        file.write(payload)
    os.replace(temporary, path)


def _load_on(payload: bytes, lowered, device):
    """The serialized single-device chunk program ``payload`` (jax.experimental.serialize_executable)
    loaded to run on ``device``, without compiling: its executable with the device assignment jit
    gives a program on that device, the one device it names (in its shardings) replaced by ``device``."""
    import io

    from jax._src import compiler
    from jax.experimental import serialize_executable

    class OnDevice(serialize_executable._JaxPjrtUnpickler):
        def __init__(self, file):
            super().__init__(file, device.client, [device])
            self.devices_by_id = collections.defaultdict(lambda: device)

        def persistent_load(self, pid):
            if pid[0] == "exec":
                options = compiler.get_compile_options(num_replicas=1, num_partitions=1, device_assignment=[device],
                                                       backend=device.client)
                return self.backend.deserialize_executable(pid[1], executable_devices=self.execution_devices,
                                                           compile_options=options)
            return super().persistent_load(pid)

    unloaded, args_info, no_kwargs = OnDevice(io.BytesIO(payload)).load()
    return jax.stages.Compiled(unloaded.load(), [], lowered.in_tree.unflatten(args_info), lowered.out_tree,
                               no_kwargs=no_kwargs)


def stack_params(params_list: list[SimParams], repeats: list[int]) -> SimParams:
    """Stack per-grid-point params, each repeated for its runs -> leaves with leading axis sum(repeats)."""
    return jax.tree.map(
        lambda *leaves: jnp.concatenate([jnp.broadcast_to(l, (r,) + l.shape) for l, r in zip(leaves, repeats)]),
        *params_list,
    )
