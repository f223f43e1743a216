"""Train MPNet's encoder and planner with optax (Adam) and save the weights.

    python -m lpjax.baselines.mpnet.train --maps 400 --paths 4 --epochs 40 \
        --out lpjax/baselines/weights/mpnet.npz

Steps: generate ``--maps`` maps and ``--paths`` problems per map (seed ``--seed``), solve them with
RRT* (:mod:`rrt_star`), train the contractive autoencoder on the clouds of these maps and of
``--encoder-maps`` further maps (no paths needed), then the planner on the expert pairs with the
encoder frozen (MPNet's two-stage training). Writes ``OUT`` (np.savez: encoder.* and planner.*
arrays, no pickle) and ``OUT`` with suffix .json (the configuration, data sizes, losses, time).
Both files are written to temporaries first and renamed, so a failed run leaves nothing behind.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from lpjax.baselines.mpnet import networks
from lpjax.baselines.mpnet.data import expert_data, training_pairs
from lpjax.baselines.mpnet.maps import CLOUD_POINTS, boundary_cloud, generate_map, map_rng
from lpjax.baselines.mpnet.rrt_star import RRTStarConfig

ENCODER_MAP_OFFSET = 1_000_000  # extra encoder maps are maps 1e6.. of the same seed (disjoint)


def train_autoencoder(
    clouds: np.ndarray, epochs: int, batch: int, learning_rate: float, key
) -> tuple[dict, list[float]]:
    """Adam on :func:`networks.autoencoder_loss`; returns params and the mean MSE per epoch
    (the first entry is the MSE before training)."""
    key_init, key_order = jax.random.split(key)
    params = networks.init_autoencoder(key_init)
    optimiser = optax.adam(learning_rate)
    state = optimiser.init(params)

    @jax.jit
    def step(params, state, clouds):
        (loss, mse), grads = jax.value_and_grad(networks.autoencoder_loss, has_aux=True)(params, clouds)
        updates, state = optimiser.update(grads, state, params)
        return optax.apply_updates(params, updates), state, mse

    data = jnp.asarray(clouds, jnp.float32)
    history = [float(networks.autoencoder_loss(params, data)[1])]
    batches = max(1, data.shape[0] // batch)
    for epoch in range(epochs):
        order = jax.random.permutation(jax.random.fold_in(key_order, epoch), data.shape[0])
        total = 0.0
        for b in range(batches):
            params, state, mse = step(params, state, data[order[b * batch : (b + 1) * batch]])
            total += float(mse)
        history.append(total / batches)
    return params, history


def train_planner(
    latents, index, current, target, following, epochs: int, batch: int, learning_rate: float, key
) -> tuple[list, list[float]]:
    """Adam on :func:`networks.planner_loss` (dropout on); mean MSE per epoch, first = before."""
    key_init, key_order, key_dropout = jax.random.split(key, 3)
    params = networks.init_planner(key_init)
    optimiser = optax.adam(learning_rate)
    state = optimiser.init(params)
    latents = jnp.asarray(latents, jnp.float32)
    arrays = [jnp.asarray(a) for a in (index, current, target, following)]

    def loss_of(params, rows, key):
        i, c, t, f = (a[rows] for a in arrays)
        return networks.planner_loss(params, latents[i], c, t, f, key)

    @jax.jit
    def step(params, state, rows, key):
        loss, grads = jax.value_and_grad(loss_of)(params, rows, key)
        updates, state = optimiser.update(grads, state, params)
        return optax.apply_updates(params, updates), state, loss

    count = arrays[0].shape[0]
    batches = max(1, count // batch)
    probe = jnp.arange(min(count, 4096))
    history = [float(loss_of(params, probe, key_dropout))]
    for epoch in range(epochs):
        order = jax.random.permutation(jax.random.fold_in(key_order, epoch), count)
        total = 0.0
        for b in range(batches):
            key_step = jax.random.fold_in(key_dropout, epoch * batches + b)
            params, state, loss = step(params, state, order[b * batch : (b + 1) * batch], key_step)
            total += float(loss)
        history.append(total / batches)
    return params, history


def _positive(name: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < 1:
            raise argparse.ArgumentTypeError(f"--{name}: {text!r} is not a positive integer")
        return value

    return parse


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m lpjax.baselines.mpnet.train", description=__doc__.split("\n")[0])
    parser.add_argument("--maps", type=_positive("maps"), default=400, help="training maps with expert paths")
    parser.add_argument("--paths", type=_positive("paths"), default=4, help="RRT* problems per map")
    parser.add_argument("--encoder-maps", type=int, default=2000, help="extra maps for the autoencoder only")
    parser.add_argument("--epochs", type=_positive("epochs"), default=40, help="planner epochs")
    parser.add_argument("--encoder-epochs", type=_positive("encoder-epochs"), default=60)
    parser.add_argument("--iterations", type=_positive("iterations"), default=1000, help="RRT* iterations")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--learning-rate", type=float, default=1e-3)
    parser.add_argument("--out", type=Path, required=True, help="weights file (.npz)")
    args = parser.parse_args(argv)
    if args.encoder_maps < 0:
        parser.error(f"--encoder-maps: {args.encoder_maps} is not >= 0")
    if not args.learning_rate > 0:
        parser.error(f"--learning-rate: {args.learning_rate} is not > 0")
    if args.out.suffix != ".npz":
        parser.error(f"--out: {str(args.out)!r} does not end in .npz")
    if not args.out.parent.is_dir():
        parser.error(f"--out: directory {str(args.out.parent)!r} does not exist")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    began = time.perf_counter()
    log = lambda text: print(f"[{time.perf_counter() - began:7.1f} s] {text}", flush=True)  # noqa: E731

    rrt = RRTStarConfig(iterations=args.iterations)
    data = expert_data(args.seed, args.maps, args.paths, rrt, progress=lambda d, n: log(f"RRT* {d}/{n}"))
    log(f"expert paths: {len(data.paths)} of {data.attempted} problems")
    extra = [
        boundary_cloud(generate_map(map_rng(args.seed, ENCODER_MAP_OFFSET + i)), CLOUD_POINTS)
        for i in range(args.encoder_maps)
    ]
    extra = np.stack(extra) if extra else np.zeros((0, CLOUD_POINTS, 2))
    clouds = np.concatenate([data.clouds, extra])
    key = jax.random.key(args.seed)
    autoencoder, encoder_history = train_autoencoder(
        clouds, args.encoder_epochs, 100, args.learning_rate, jax.random.fold_in(key, 1)
    )
    log(f"autoencoder MSE {encoder_history[0]:.5f} -> {encoder_history[-1]:.5f}")
    latents = networks.encode(autoencoder["encoder"], jnp.asarray(data.clouds, jnp.float32))
    pairs = training_pairs(data.paths)
    log(f"planner pairs: {pairs[0].shape[0]}")
    planner, planner_history = train_planner(
        latents, *pairs, args.epochs, 256, args.learning_rate, jax.random.fold_in(key, 2)
    )
    log(f"planner MSE {planner_history[0]:.5f} -> {planner_history[-1]:.5f}")

    arrays = networks.to_arrays("encoder", autoencoder["encoder"]) | networks.to_arrays("planner", planner)
    if not all(np.all(np.isfinite(a)) for a in arrays.values()):
        print("train: non-finite weights after training; nothing written", file=sys.stderr)
        return 1
    meta = {
        "command": "python -m lpjax.baselines.mpnet.train " + " ".join(sys.argv[1:] if argv is None else argv),
        "config": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "rrt_star": vars(rrt) if hasattr(rrt, "__dict__") else str(rrt),
        "encoder_sizes": networks.ENCODER_SIZES,
        "planner_sizes": networks.PLANNER_SIZES,
        "dropout_rate": networks.DROPOUT_RATE,
        "contractive_weight": networks.CONTRACTIVE_WEIGHT,
        "expert_paths": len(data.paths),
        "rrt_star_problems": data.attempted,
        "autoencoder_clouds": int(clouds.shape[0]),
        "planner_pairs": int(pairs[0].shape[0]),
        "autoencoder_mse_per_epoch": encoder_history,
        "planner_mse_per_epoch": planner_history,
        "seconds": time.perf_counter() - began,
        "versions": {"jax": jax.__version__, "optax": optax.__version__, "numpy": np.__version__},
    }
    tmp_weights = args.out.with_name(args.out.name + ".tmp.npz")
    tmp_meta = args.out.with_suffix(".json.tmp")
    np.savez(tmp_weights, **arrays)
    tmp_meta.write_text(json.dumps(meta, indent=1) + "\n")
    os.replace(tmp_weights, args.out)
    os.replace(tmp_meta, args.out.with_suffix(".json"))
    log(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.2f} MB) and {args.out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
