"""The expert planner: k-nearest RRT* (Karaman & Frazzoli 2011) in JAX, batched over problems.

Fixed shapes so that it jits and vmaps: the tree is an array of ``iterations + 1`` node slots of
which the first ``count`` are real. Each iteration samples a point (the goal with probability
``goal_bias``, else uniform in the workspace), steers from the nearest node by at most ``step``,
chooses the cheapest collision-free parent among the ``neighbours`` nearest nodes, and rewires
those neighbours through the new node where that is cheaper. Simplification, stated: the costs
of a rewired node's descendants are not propagated (they stay upper bounds), which only makes
later parent choices conservative; paths are read from the parent pointers and so stay valid.
After the last iteration the goal is connected to the cheapest collision-free node among its
``neighbours`` nearest. Every edge is checked exactly (:func:`collision.segment_free`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from lpjax.baselines.mpnet.collision import in_workspace, segment_free, segments_clearance_np
from lpjax.baselines.mpnet.maps import WORKSPACE_LOWER, WORKSPACE_UPPER


@dataclass(frozen=True)
class RRTStarConfig:
    """Static RRT* settings: iterations (tree size - 1), step [m], neighbours k, goal_bias."""

    iterations: int = 1500
    step: float = 0.3
    neighbours: int = 16
    goal_bias: float = 0.05


class RRTStarTree(NamedTuple):
    """nodes (K, 2) [m], parent (K,) int32, cost (K,) [m], count (); goal_parent () int32
    (-1: the goal could not be connected) and path_cost () [m]."""

    nodes: Array
    parent: Array
    cost: Array
    count: Array
    goal_parent: Array
    path_cost: Array


def rrt_star(
    key: Array, start: Array, goal: Array, centers: Array, inflated: Array, mask: Array, config: RRTStarConfig
) -> RRTStarTree:
    """One RRT* tree from ``start`` (2,) toward ``goal`` (2,) among discs (D, 2) / (D,) / (D,)."""
    size = config.iterations + 1
    dtype = start.dtype
    lower = jnp.asarray(WORKSPACE_LOWER, dtype)
    upper = jnp.asarray(WORKSPACE_UPPER, dtype)
    slots = jnp.arange(size)
    free = jax.vmap(segment_free, in_axes=(0, None, None, None, None))

    def neighbours_of(nodes, count, point):
        d2 = jnp.where(slots < count, jnp.sum((nodes - point) ** 2, axis=-1), jnp.inf)
        negative, index = jax.lax.top_k(-d2, config.neighbours)
        return index, jnp.sqrt(-negative), jnp.isfinite(negative)

    def iteration(i, tree):
        nodes, parent, cost, count = tree
        key_goal, key_sample = jax.random.split(jax.random.fold_in(key, i))
        sample = jnp.where(
            jax.random.uniform(key_goal) < config.goal_bias,
            goal,
            jax.random.uniform(key_sample, (2,), dtype, lower, upper),
        )
        d2 = jnp.where(slots < count, jnp.sum((nodes - sample) ** 2, axis=-1), jnp.inf)
        nearest = nodes[jnp.argmin(d2)]
        offset = sample - nearest
        distance = jnp.sqrt(jnp.sum(offset * offset))
        new = nearest + offset * jnp.minimum(1.0, config.step / jnp.maximum(distance, 1e-12))
        index, gap, real = neighbours_of(nodes, count, new)
        edge_free = real & free(nodes[index], new, centers, inflated, mask)
        candidate = jnp.where(edge_free, cost[index] + gap, jnp.inf)
        best = jnp.argmin(candidate)
        new_cost = candidate[best]
        accept = jnp.isfinite(new_cost) & (distance > 1e-9) & in_workspace(new, lower, upper)
        nodes = nodes.at[count].set(jnp.where(accept, new, nodes[count]))
        parent = parent.at[count].set(jnp.where(accept, index[best], parent[count]))
        cost = cost.at[count].set(jnp.where(accept, new_cost, cost[count]))
        improve = accept & edge_free & (new_cost + gap < cost[index])
        parent = parent.at[index].set(jnp.where(improve, count, parent[index]))
        cost = cost.at[index].set(jnp.where(improve, new_cost + gap, cost[index]))
        return nodes, parent, cost, count + accept.astype(count.dtype)

    nodes = jnp.zeros((size, 2), dtype).at[0].set(start)
    parent = jnp.zeros(size, jnp.int32)
    cost = jnp.full(size, jnp.inf, dtype).at[0].set(0.0)
    start_ok = segment_free(start, start, centers, inflated, mask)
    nodes, parent, cost, count = jax.lax.fori_loop(
        0, config.iterations, iteration, (nodes, parent, cost, jnp.asarray(1, jnp.int32))
    )
    index, gap, real = neighbours_of(nodes, count, goal)
    candidate = jnp.where(real & free(nodes[index], goal, centers, inflated, mask), cost[index] + gap, jnp.inf)
    best = jnp.argmin(candidate)
    found = jnp.isfinite(candidate[best]) & start_ok
    return RRTStarTree(nodes, parent, cost, count, jnp.where(found, index[best], -1).astype(jnp.int32), candidate[best])


def batched_rrt_star(config: RRTStarConfig):
    """A jitted RRT* over a batch: (keys (B,), starts, goals (B, 2), centers (B, D, 2), inflated, mask (B, D))."""
    return jax.jit(jax.vmap(lambda k, s, g, c, r, m: rrt_star(k, s, g, c, r, m, config)))


def extract_path(tree: RRTStarTree, start: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
    """The start -> goal path (n, 2) of one tree (NumPy), or None when the goal was not connected."""
    goal_parent = int(tree.goal_parent)
    if goal_parent < 0:
        return None
    nodes = np.asarray(tree.nodes, np.float64)
    parent = np.asarray(tree.parent)
    chain = [goal_parent]
    while chain[-1] != 0:
        chain.append(int(parent[chain[-1]]))
        if len(chain) > nodes.shape[0]:
            raise RuntimeError("rrt_star: parent pointers form a cycle")
    path = nodes[chain[::-1]]
    path[0] = start
    return np.concatenate([path, np.asarray(goal, np.float64)[None]])


def lazy_states_contraction(path: np.ndarray, centers: np.ndarray, inflated: np.ndarray) -> np.ndarray:
    """MPNet's lazy states contraction: from each kept state, jump to the farthest later state that
    it connects to with a collision-free segment (the direct successor is kept when none is)."""
    path = np.asarray(path, np.float64)
    kept = [0]
    while kept[-1] < path.shape[0] - 1:
        i = kept[-1]
        later = np.arange(i + 1, path.shape[0])
        clear = segments_clearance_np(np.repeat(path[i][None], later.size, 0), path[later], centers, inflated) >= 0
        reachable = later[clear]
        kept.append(int(reachable.max()) if reachable.size else i + 1)
    return path[kept]


def resample(path: np.ndarray, max_segment: float) -> np.ndarray:
    """Insert equally spaced states so that no segment of ``path`` is longer than ``max_segment``."""
    out = [path[0]]
    for a, b in zip(path[:-1], path[1:]):
        pieces = max(1, int(np.ceil(np.linalg.norm(b - a) / max_segment - 1e-9)))
        for k in range(1, pieces + 1):
            out.append(a + (b - a) * k / pieces)
    return np.asarray(out)
