"""MPNet planning: bidirectional neural growth, lazy states contraction, neural replanning.

Where it runs: planning is done on the host, once per robot at the start of a run (and again
whenever the caller asks for a re-plan), not inside the jitted rollout; the jitted pieces are the
encoder, and the bidirectional growth (a ``lax.while_loop`` over fixed-size trees that stops at
the join, vmapped over segments). :func:`plan_many` plans many problems in lockstep: the encoder
and the growths of all problems share calls of fixed size (``_ENCODE_BATCH`` clouds,
``_GROWTH_BATCH`` segments; one compiled program each), and as a row's result depends only on that
row, a plan does not depend on the problems planned with it. :func:`plan` is one problem. The path
is tracked in the rollout by the pure-JAX
:func:`lpjax.baselines.mpnet.reference.path_velocity_reference`.

Algorithm (Qureshi et al., T-RO 2020, MPNet with neural replanning):

1. Encode the obstacle point cloud once (latent Z).
2. Bidirectional growth from start (tree A) and goal (tree B), alternating: the planner net maps
   (Z, end of the growing tree, end of the other tree) to a new state appended to the growing tree,
   until a straight segment joins the two ends (the steer-to check) or ``growth_steps`` states
   (80) have been generated. Dropout is on, so every call is a sample: growth j of round r uses
   the plan's key folded with r, then j. The direct start-goal segment is tried first (exact
   float64 check; a free one is the path, with no growth).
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
from lpjax.baselines.mpnet.maps import (
    WORKSPACE_LOWER,
    WORKSPACE_UPPER,
    DiscMap,
    boundary_cloud,
    inflated_radii,
    with_robot_discs,
)
from lpjax.baselines.mpnet.rrt_star import lazy_states_contraction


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

    def body(carry):
        trees, lengths, joined, k = carry
        turn = k % 2
        end_grow = trees[turn, lengths[turn] - 1]
        end_other = trees[1 - turn, lengths[1 - turn] - 1]
        new = networks.planner_step(planner, latent, end_grow, end_other, jax.random.fold_in(key, k))
        new = jnp.clip(new, lower, upper).astype(dtype)
        trees = trees.at[turn, lengths[turn]].set(new)
        lengths = lengths.at[turn].add(1)
        joined = segment_free(new, end_other, centers, inflated, mask)
        return trees, lengths, joined, k + 1

    # stop at the join: most growths join after a few states (vmapped, the loop runs while any row
    # grows, and a finished row's carry is left as it is, so a row's result is its own)
    trees, lengths, joined, _ = jax.lax.while_loop(
        lambda carry: ~carry[2] & (carry[3] < steps), body, (trees, lengths, joined, jnp.asarray(0, jnp.int32))
    )
    return trees, lengths, joined


# Fixed call shapes: one compiled program each, and a row's result depends only on that row (not on
# how many other plans share the call), so a plan does not depend on the batch it is planned in.
_GROWTH_BATCH = 8  # segments per vmapped growth call (measured: larger blocks were no faster)
_ENCODE_BATCH = 8  # point clouds per encoder call


class PlanProblem(NamedTuple):
    """One planning problem: disc_map; start, goal (2,) [m]; key (a JAX PRNG key, the plan's
    dropout samples: same key, same plan)."""

    disc_map: DiscMap
    start: np.ndarray
    goal: np.ndarray
    key: Array


@jax.jit
def _encode_block(encoder, clouds):
    return networks.encode(encoder, clouds)


def _encode_many(weights: MPNetWeights, clouds: np.ndarray) -> np.ndarray:
    """Latents (n, LATENT_SIZE) float32 of clouds (n, CLOUD_POINTS, 2), in blocks of ``_ENCODE_BATCH``."""
    out = []
    for first in range(0, clouds.shape[0], _ENCODE_BATCH):
        block = clouds[first : first + _ENCODE_BATCH]
        real = block.shape[0]
        block = np.concatenate([block, np.repeat(block[-1:], _ENCODE_BATCH - real, 0)]).astype(np.float32)
        out.append(np.asarray(_encode_block(weights.encoder, block))[:real])
    return np.concatenate(out)


def _grow_rows(steps: int):
    def one(planner, latent, start, goal, centers, inflated, mask, key_data, round_index, segment):
        # the growth's key: the plan's key, folded with the replanning round and the segment's index
        key = jax.random.fold_in(jax.random.fold_in(jax.random.wrap_key_data(key_data), round_index), segment)
        return grow(planner, latent, start, goal, centers, inflated, mask, key, steps)

    return jax.jit(jax.vmap(one, in_axes=(None,) + (0,) * 9))


_GROWERS: dict = {}


class _Segment(NamedTuple):
    plan: int  # index of the problem
    round_index: int  # 0: the first growth, r: replanning round r
    segment: int  # index of the segment within the plan's path at that round
    start: np.ndarray  # (2,) [m]
    goal: np.ndarray  # (2,) [m]


def _grow_segments(weights: MPNetWeights, segments: list[_Segment], latents, maps, inflated, key_data, steps: int):
    """Grow every segment (any mix of plans) in calls of ``_GROWTH_BATCH`` rows; returns, per
    segment, (states (n, 2) float64 from its start to its goal, joined)."""
    if steps not in _GROWERS:
        _GROWERS[steps] = _grow_rows(steps)
    grower = _GROWERS[steps]
    out = []
    for first in range(0, len(segments), _GROWTH_BATCH):
        block = segments[first : first + _GROWTH_BATCH]
        rows = block + [block[-1]] * (_GROWTH_BATCH - len(block))  # padding rows, results dropped
        plans = np.array([s.plan for s in rows])
        trees, lengths, joined = jax.device_get(
            grower(
                weights.planner,
                latents[plans],
                np.stack([s.start for s in rows]).astype(np.float32),
                np.stack([s.goal for s in rows]).astype(np.float32),
                np.stack([maps[p].centers for p in plans]).astype(np.float32),
                inflated[plans].astype(np.float32),
                np.stack([maps[p].mask for p in plans]),
                key_data[plans],
                np.array([s.round_index for s in rows], np.int32),
                np.array([s.segment for s in rows], np.int32),
            )
        )
        for i, s in enumerate(block):
            forward = trees[i, 0, : lengths[i, 0]]
            backward = trees[i, 1, : lengths[i, 1]][::-1]
            states = np.concatenate([forward, backward]).astype(np.float64)
            states[0], states[-1] = s.start, s.goal  # exact ends (float32 above)
            out.append((states, bool(joined[i])))
    return out


def _in_workspace(points: np.ndarray) -> np.ndarray:
    return np.all((points >= WORKSPACE_LOWER) & (points <= WORKSPACE_UPPER), axis=-1)


def _key_data(key) -> np.ndarray:
    key = jnp.asarray(key)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    key = np.asarray(key)
    if key.shape != (2,) or key.dtype != np.uint32:
        raise ValueError(f"key: shape {key.shape} dtype {key.dtype} is not a threefry key (jax.random.key(seed))")
    return key


def plan_many(
    weights: MPNetWeights, problems, config: PlannerConfig = PlannerConfig(), key_data: np.ndarray | None = None
) -> list[PlanResult]:
    """Plan every :class:`PlanProblem` of ``problems``, in lockstep: the encoder and the growths of
    all problems share calls (fixed-size blocks), the contraction and the checks run per problem
    on the host (NumPy float64). Each result depends only on its own problem and key.

    ``key_data`` (n, 2) uint32 may replace the problems' keys (the raw data of threefry keys, as
    ``jax.random.key_data`` gives), to avoid one device round trip per key.
    """
    problems = list(problems)
    count = len(problems)
    if key_data is None:
        key_data = np.stack([_key_data(p.key) for p in problems]) if count else np.zeros((0, 2), np.uint32)
    key_data = np.asarray(key_data, np.uint32).reshape(count, 2)
    maps = [p.disc_map for p in problems]
    starts = [np.asarray(p.start, np.float64).reshape(2) for p in problems]
    goals = [np.asarray(p.goal, np.float64).reshape(2) for p in problems]
    inflated = np.stack([inflated_radii(m, config.margin) for m in maps]) if count else np.zeros((0, 0))
    real = [(m.centers[m.mask], inflated[i][m.mask]) for i, m in enumerate(maps)]

    def point_free(i, points):
        return (points_clearance_np(points, *real[i]) >= 0) & _in_workspace(points)

    def succeeded(i, path, rounds):
        clearance = path_clearance_np(path, *real[i])
        if np.all(clearance >= 0) and np.all(_in_workspace(path)):
            return PlanResult(path, True, "", rounds, int(growths[i]), float(clearance.min()))
        return None

    results: list[PlanResult | None] = [None] * count
    growths = np.zeros(count, int)
    for i in range(count):
        for name, point in (("start", starts[i]), ("goal", goals[i])):
            if results[i] is None and not point_free(i, point[None])[0]:
                reason = f"{name} in collision or outside the workspace"
                results[i] = PlanResult(None, False, reason, 0, 0, float("nan"))
        if results[i] is None:  # the direct connection first (exact, float64)
            results[i] = succeeded(i, np.stack([starts[i], goals[i]]), 0)
    pending = [i for i in range(count) if results[i] is None]
    if not pending:
        return results
    latents = np.zeros((count, networks.LATENT_SIZE), np.float32)
    latents[pending] = _encode_many(weights, np.stack([boundary_cloud(maps[i]) for i in pending]))

    def grow_all(segments):
        for s in segments:
            growths[s.plan] += 1
        return _grow_segments(weights, segments, latents, maps, inflated, key_data, config.growth_steps)

    first = grow_all([_Segment(i, 0, 0, starts[i], goals[i]) for i in pending])
    paths = {i: states for i, (states, _) in zip(pending, first)}
    for round_index in range(config.replan_rounds + 1):
        replanned = []
        for i in pending:
            path = lazy_states_contraction(paths[i], *real[i])
            results[i] = succeeded(i, path, round_index)
            if results[i] is not None:
                continue
            if round_index == config.replan_rounds:
                reason = f"no collision-free path after {config.replan_rounds} replanning rounds"
                results[i] = PlanResult(None, False, reason, config.replan_rounds, int(growths[i]), float("nan"))
                continue
            # states in collision can be the end of no free segment: drop them (never start or goal)
            keep = point_free(i, path)
            keep[0] = keep[-1] = True
            paths[i] = path[keep]
            replanned.append(i)
        pending = replanned
        if not pending:
            break
        bad = {i: np.flatnonzero(path_clearance_np(paths[i], *real[i]) < 0) for i in pending}
        segments = [
            _Segment(i, round_index + 1, j, paths[i][b], paths[i][b + 1]) for i in pending for j, b in enumerate(bad[i])
        ]
        grown = iter(grow_all(segments))
        for i in pending:  # splice each plan's new states in, in segment order
            path, pieces, previous = paths[i], [paths[i][:1]], 0
            for b in bad[i]:
                states, _ = next(grown)
                pieces.append(path[previous + 1 : b + 1])
                pieces.append(states[1:-1])
                previous = b
            pieces.append(path[previous + 1 :])
            paths[i] = np.concatenate(pieces)
    return results


def plan(
    weights: MPNetWeights, disc_map: DiscMap, start, goal, key: Array, config: PlannerConfig = PlannerConfig()
) -> PlanResult:
    """Plan a path from ``start`` to ``goal`` ((2,) [m]) among the discs of ``disc_map``."""
    return plan_many(weights, [PlanProblem(disc_map, start, goal, key)], config)[0]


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
