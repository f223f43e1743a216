"""MPNet planning: bidirectional neural growth, lazy states contraction, neural replanning.

Where it runs: planning is done on the host, once per robot at the start of a run (and again
whenever the caller asks for a re-plan), not inside the jitted rollout; the jitted pieces are the
encoder, and the bidirectional growth (a ``lax.scan`` of fixed length over fixed-size trees,
vmapped over the segments being replanned). The path it returns is tracked in the rollout by the
pure-JAX :func:`lpjax.baselines.mpnet.reference.path_velocity_reference`.

Algorithm (Qureshi et al., T-RO 2020, MPNet with neural replanning):

1. Encode the obstacle point cloud once (latent Z).
2. Bidirectional growth from start (tree A) and goal (tree B), alternating: the planner net maps
   (Z, end of the growing tree, end of the other tree) to a new state appended to the growing tree,
   until a straight segment joins the two ends (the steer-to check) or ``growth_steps`` states
   (80) have been generated. Dropout is on, so every call is a sample. The direct start-goal
   segment is tried first.
3. Path = A followed by B reversed (if the trees never joined, the join is just an infeasible
   segment, left to replanning). Lazy states contraction removes every state that a later state can
   be reached from directly.
4. If some segment is not free: interior states that are themselves in collision are dropped, and
   every infeasible segment is replanned by a bidirectional growth between its ends (new dropout
   samples); the new states are spliced in (a growth that does not join still contributes its
   states), then contraction again. At most ``replan_rounds`` rounds.
5. Failure is reported as such (``PlanResult.success`` False, ``path`` None): a path is returned
   only when every segment passes the exact float64 check with ``margin`` clearance and every state
   lies in the workspace.

Collision: a disc of radius r blocks the robot centre within r + ``ROBOT_RADIUS`` (+ margin).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from lpjax.baselines.mpnet import networks
from lpjax.baselines.mpnet.collision import path_clearance_np, points_clearance_np, segment_free
from lpjax.baselines.mpnet.data import inflated_radii
from lpjax.baselines.mpnet.maps import WORKSPACE_LOWER, WORKSPACE_UPPER, DiscMap, boundary_cloud, with_robot_discs
from lpjax.baselines.mpnet.rrt_star import lazy_states_contraction

_SEGMENT_BATCH = 8  # replanned segments per vmapped growth call (one compiled shape)


class MPNetWeights(NamedTuple):
    encoder: list
    planner: list


def default_weights_path() -> Path:
    return Path(str(resources.files("lpjax.baselines").joinpath("weights", "mpnet.npz")))


def load_weights(path: str | Path | None = None) -> MPNetWeights:
    """Weights saved by :mod:`lpjax.baselines.mpnet.train` (``np.load`` without pickle)."""
    path = default_weights_path() if path is None else Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"weights: {str(path)!r} does not exist (train with python -m lpjax.baselines.mpnet.train)"
        )
    with np.load(path, allow_pickle=False) as arrays:
        return MPNetWeights(networks.from_arrays("encoder", arrays), networks.from_arrays("planner", arrays))


@dataclass(frozen=True)
class PlannerConfig:
    """Static planner settings: growth_steps (states per bidirectional growth, MPNet: 80),
    replan_rounds, margin [m] (clearance required beyond the collision radius)."""

    growth_steps: int = 80
    replan_rounds: int = 10
    margin: float = 0.0


class PlanResult(NamedTuple):
    """path (n, 2) [m] start -> goal or None; success; reason ('' on success); rounds (replanning
    rounds used); growths (bidirectional growths run); clearance [m] (min over the path, NaN if none)."""

    path: np.ndarray | None
    success: bool
    reason: str
    rounds: int
    growths: int
    clearance: float


def grow(
    planner: list,
    latent: Array,
    start: Array,
    goal: Array,
    centers: Array,
    inflated: Array,
    mask: Array,
    key: Array,
    steps: int,
):
    """Bidirectional growth (JAX, fixed size). Returns (trees (2, steps + 1, 2), lengths (2,), joined).

    trees[0] grows from ``start``, trees[1] from ``goal``; only the first lengths[i] rows are real.
    """
    dtype = start.dtype
    lower = jnp.asarray(WORKSPACE_LOWER, dtype)
    upper = jnp.asarray(WORKSPACE_UPPER, dtype)
    trees = jnp.zeros((2, steps + 1, 2), dtype).at[0, 0].set(start).at[1, 0].set(goal)
    lengths = jnp.ones(2, jnp.int32)
    joined = segment_free(start, goal, centers, inflated, mask)

    def body(carry, k):
        trees, lengths, joined = carry
        turn = k % 2
        end_grow = trees[turn, lengths[turn] - 1]
        end_other = trees[1 - turn, lengths[1 - turn] - 1]
        new = networks.planner_step(planner, latent, end_grow, end_other, jax.random.fold_in(key, k))
        new = jnp.clip(new, lower, upper).astype(dtype)
        active = ~joined
        trees = trees.at[turn, lengths[turn]].set(jnp.where(active, new, trees[turn, lengths[turn]]))
        lengths = lengths.at[turn].add(active.astype(jnp.int32))
        joined = joined | (active & segment_free(new, end_other, centers, inflated, mask))
        return (trees, lengths, joined), None

    (trees, lengths, joined), _ = jax.lax.scan(body, (trees, lengths, joined), jnp.arange(steps))
    return trees, lengths, joined


@jax.jit
def _encode(encoder, cloud):
    return networks.encode(encoder, cloud)


def _grow_batch(steps: int):
    def one(p, z, s, g, c, r, m, k):
        return grow(p, z, s, g, c, r, m, k, steps)

    return jax.jit(jax.vmap(one, in_axes=(None, None, 0, 0, None, None, None, 0)))


_GROWERS: dict = {}


def _grow_segments(
    weights: MPNetWeights,
    latent,
    starts: np.ndarray,
    goals: np.ndarray,
    disc_map: DiscMap,
    inflated: np.ndarray,
    key,
    steps: int,
) -> list[tuple[np.ndarray, bool]]:
    """Grow between each starts[i] -> goals[i]; returns (states (n, 2) from start to goal, joined)."""
    if steps not in _GROWERS:
        _GROWERS[steps] = _grow_batch(steps)
    grower = _GROWERS[steps]
    centers = disc_map.centers.astype(np.float32)
    radii = inflated.astype(np.float32)
    out = []
    for first in range(0, starts.shape[0], _SEGMENT_BATCH):
        s = starts[first : first + _SEGMENT_BATCH]
        g = goals[first : first + _SEGMENT_BATCH]
        real = s.shape[0]
        pad = _SEGMENT_BATCH - real
        s = np.concatenate([s, np.repeat(s[-1:], pad, 0)]).astype(np.float32)
        g = np.concatenate([g, np.repeat(g[-1:], pad, 0)]).astype(np.float32)
        keys = jax.random.split(jax.random.fold_in(key, first), _SEGMENT_BATCH)
        trees, lengths, joined = jax.device_get(
            grower(weights.planner, latent, s, g, centers, radii, disc_map.mask, keys)
        )
        for i in range(real):
            forward = trees[i, 0, : lengths[i, 0]]
            backward = trees[i, 1, : lengths[i, 1]][::-1]
            states = np.concatenate([forward, backward]).astype(np.float64)
            states[0], states[-1] = starts[first + i], goals[first + i]  # exact ends (float32 above)
            out.append((states, bool(joined[i])))
    return out


def _in_workspace(points: np.ndarray) -> np.ndarray:
    return np.all((points >= WORKSPACE_LOWER) & (points <= WORKSPACE_UPPER), axis=-1)


def plan(
    weights: MPNetWeights, disc_map: DiscMap, start, goal, key: Array, config: PlannerConfig = PlannerConfig()
) -> PlanResult:
    """Plan a path from ``start`` to ``goal`` ((2,) [m]) among the discs of ``disc_map``."""
    start = np.asarray(start, np.float64).reshape(2)
    goal = np.asarray(goal, np.float64).reshape(2)
    centers = disc_map.centers[disc_map.mask]
    inflated = inflated_radii(disc_map, config.margin)
    real_inflated = inflated[disc_map.mask]

    def point_free(points):
        return (points_clearance_np(points, centers, real_inflated) >= 0) & _in_workspace(points)

    for name, point in (("start", start), ("goal", goal)):
        if not point_free(point[None])[0]:
            return PlanResult(None, False, f"{name} in collision or outside the workspace", 0, 0, float("nan"))
    latent = _encode(weights.encoder, jnp.asarray(boundary_cloud(disc_map), jnp.float32))
    growths = 0
    ((path, _),) = _grow_segments(
        weights, latent, start[None], goal[None], disc_map, inflated, jax.random.fold_in(key, 0), config.growth_steps
    )
    growths += 1
    for round_index in range(config.replan_rounds + 1):
        path = lazy_states_contraction(path, centers, real_inflated)
        clearance = path_clearance_np(path, centers, real_inflated)
        if np.all(clearance >= 0) and np.all(_in_workspace(path)):
            return PlanResult(path, True, "", round_index, growths, float(clearance.min()))
        if round_index == config.replan_rounds:
            break
        # states in collision can be the end of no free segment: drop them (never start or goal)
        keep = point_free(path)
        keep[0] = keep[-1] = True
        path = path[keep]
        clearance = path_clearance_np(path, centers, real_inflated)
        bad = np.flatnonzero(clearance < 0)
        key_round = jax.random.fold_in(key, round_index + 1)
        grown = _grow_segments(
            weights, latent, path[bad], path[bad + 1], disc_map, inflated, key_round, config.growth_steps
        )
        growths += len(bad)
        pieces, previous = [path[:1]], 0
        for segment, (states, _) in zip(bad, grown):
            pieces.append(path[previous + 1 : segment + 1])
            pieces.append(states[1:-1])
            previous = segment
        pieces.append(path[previous + 1 :])
        path = np.concatenate(pieces)
    reason = f"no collision-free path after {config.replan_rounds} replanning rounds"
    return PlanResult(None, False, reason, config.replan_rounds, growths, float("nan"))


def plan_for_robot(
    weights: MPNetWeights,
    static_map: DiscMap,
    start,
    goal,
    other_robots,
    key: Array,
    config: PlannerConfig = PlannerConfig(),
    robot_radius: float = 0.1,
) -> PlanResult:
    """One robot's plan in a scenario: the other robots are static discs of ``robot_radius`` at
    their current positions ``other_robots`` (k, 2) [m] (so they block within 2 x 0.1 m)."""
    return plan(weights, with_robot_discs(static_map, other_robots, robot_radius), start, goal, key, config)
