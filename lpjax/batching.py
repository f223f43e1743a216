"""Batching: many runs through one compiled program, in fixed-size chunks.

A batch is ``B`` runs of one static group: start positions (B, k, 3) and a :class:`SimParams`
whose leaves have a leading axis B (different grid points simply stack their parameters). The
batch is cut into chunks of ``chunk`` runs; the last chunk is padded (by repeating its last run)
so that every chunk has the same shape and the program compiles once.

With several devices (:func:`lpjax.runtime.shard_devices`: the CPU cores exposed as devices, or
the GPUs) each chunk's runs are split evenly over them with ``shard_map``: every device runs the
same per-run program on its share, with no communication, so results do not depend on the
device count. The chunk is rounded up to a multiple of the device count.
"""

from __future__ import annotations

import functools
from typing import Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from lpjax.rollout import SimConfig, SimParams, rollout
from lpjax.scenario import Scenario, initial_positions

#: Counts how often the batched rollout is traced (a sweep over dynamic keys traces once).
TRACE_COUNT = {"rollout": 0}


#: Name of the mesh axis the runs of a chunk are split along.
RUNS_AXIS = "runs"


def _simulate_runs(seeds, noises, nominal, scenario: Scenario, params: SimParams, config: SimConfig):
    def one(seed, noise, is_nominal, run_params):
        positions = initial_positions(scenario.starts, seed, noise.astype(scenario.starts.dtype), is_nominal)
        metrics, _, records = rollout(positions, scenario, run_params, config)
        return metrics, records

    return jax.vmap(one)(seeds, noises, nominal, params)


@functools.partial(jax.jit, static_argnames=("config", "mesh"))
def simulate_chunk(seeds, noises, nominal, scenario: Scenario, params: SimParams, config: SimConfig,
                   mesh: Mesh | None = None):
    """Run a chunk: seeds (C,) uint32, noises (C,), nominal (C,) bool, params with leading axis C.

    ``mesh`` (static): a 1-D device mesh (axis ``RUNS_AXIS``) to split the C runs over (C a
    multiple of its size); None runs on one device. Returns the per-run metrics (and records
    when ``config.record``), leaves with leading axis C.
    """
    TRACE_COUNT["rollout"] += 1
    run = functools.partial(_simulate_runs, config=config)
    if mesh is None or mesh.size == 1:
        return run(seeds, noises, nominal, scenario, params)
    split, whole = PartitionSpec(RUNS_AXIS), PartitionSpec()
    return jax.shard_map(run, mesh=mesh, in_specs=(split, split, split, whole, split), out_specs=split,
                         check_vma=False)(seeds, noises, nominal, scenario, params)


def run_mesh(devices: int | None = None) -> Mesh | None:
    """The mesh of :func:`lpjax.runtime.shard_devices` (``devices``: None = configured, 0 = all), or
    None for a single device."""
    from lpjax.runtime import shard_devices

    chosen = shard_devices(devices)
    return None if len(chosen) == 1 else Mesh(np.array(chosen), (RUNS_AXIS,))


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
) -> Iterator[tuple[int, int, object]]:
    """Yield ``(start, stop, outputs)`` per chunk (outputs as numpy, padding dropped).

    ``devices``: how many devices to split each chunk over (None: as configured by
    :func:`lpjax.runtime.configure`, all by default; 0: all). Only one chunk's outputs are held
    at a time; what the caller keeps is up to it.
    """
    total = len(seeds)
    mesh = run_mesh(devices)
    width = 1 if mesh is None else mesh.size
    chunk = max(1, min(chunk, total))
    chunk = -(-chunk // width) * width  # every device gets the same number of runs
    step = min(chunk, total)
    for start in range(0, total, step):
        stop = min(start + step, total)
        index = np.arange(start, start + chunk).clip(max=total - 1)  # pad with the last run
        inputs = (seeds[index], noises[index], nominal[index], jax.tree.map(lambda x: np.asarray(x)[index], params))
        if mesh is not None:
            inputs = jax.device_put(inputs, NamedSharding(mesh, PartitionSpec(RUNS_AXIS)))
        else:
            inputs = jax.tree.map(jnp.asarray, inputs)
        out = simulate_chunk(inputs[0], inputs[1], inputs[2], scenario, inputs[3], config, mesh)
        out = jax.tree.map(lambda x: np.asarray(x)[: stop - start], out)
        if progress is not None:
            progress(stop - start)
        yield start, stop, out


def stack_params(params_list: list[SimParams], repeats: list[int]) -> SimParams:
    """Stack per-grid-point params, each repeated for its runs -> leaves with leading axis sum(repeats)."""
    return jax.tree.map(
        lambda *leaves: jnp.concatenate([jnp.broadcast_to(l, (r,) + l.shape) for l, r in zip(leaves, repeats)]),
        *params_list,
    )
