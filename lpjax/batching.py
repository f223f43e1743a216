"""Batching: many runs through one compiled program, in fixed-size chunks.

A batch is ``B`` runs of one static group: start positions (B, k, 3) and a :class:`SimParams`
whose leaves have a leading axis B (different grid points simply stack their parameters). The
batch is cut into chunks of ``chunk`` runs; the last chunk is padded (by repeating its last run)
so that every chunk has the same shape and the program compiles once.
"""

from __future__ import annotations

import functools
from typing import Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np

from lpjax.rollout import SimConfig, SimParams, rollout
from lpjax.scenario import Scenario, initial_positions

#: Counts how often the batched rollout is traced (a sweep over dynamic keys traces once).
TRACE_COUNT = {"rollout": 0}


@functools.partial(jax.jit, static_argnames=("config",))
def simulate_chunk(seeds, noises, nominal, scenario: Scenario, params: SimParams, config: SimConfig):
    """Run a chunk: seeds (C,) uint32, noises (C,), nominal (C,) bool, params with leading axis C.

    Returns the per-run metrics (and records when ``config.record``), leaves with leading axis C.
    """
    TRACE_COUNT["rollout"] += 1

    def one(seed, noise, is_nominal, run_params):
        positions = initial_positions(scenario.starts, seed, noise.astype(scenario.starts.dtype), is_nominal)
        metrics, _, records = rollout(positions, scenario, run_params, config)
        return metrics, records

    return jax.vmap(one)(seeds, noises, nominal, params)


def iterate_chunks(
    seeds: np.ndarray,
    noises: np.ndarray,
    nominal: np.ndarray,
    params: SimParams,
    scenario: Scenario,
    config: SimConfig,
    chunk: int,
    progress: Callable[[int], None] | None = None,
) -> Iterator[tuple[int, int, object]]:
    """Yield ``(start, stop, outputs)`` per chunk (outputs as numpy, padding dropped)."""
    total = len(seeds)
    chunk = max(1, min(chunk, total))
    for start in range(0, total, chunk):
        stop = min(start + chunk, total)
        index = np.arange(start, start + chunk).clip(max=total - 1)  # pad with the last run
        out = simulate_chunk(
            jnp.asarray(seeds[index]),
            jnp.asarray(noises[index]),
            jnp.asarray(nominal[index]),
            scenario,
            jax.tree.map(lambda x: x[index], params),
            config,
        )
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
