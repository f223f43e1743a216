"""MPNet's two networks as plain JAX pytrees: the contractive autoencoder and the planner MLP.

Sizes (smaller than the paper's, to ship small weights; spec: 2800-512-256-128-28 encoder and an
11-hidden-layer planner of 1280..32 units):

- encoder: 800 (400 2-D boundary points) -> 256 -> 128 -> 28 (latent), PReLU between layers;
  decoder (training only, not shipped): 28 -> 128 -> 256 -> 800. Loss: MSE of the reconstruction
  + ``CONTRACTIVE_WEIGHT`` * ||W_last||^2 (the encoder's last weight matrix), as MPNet's
  implementation of the contractive term;
- planner: [latent 28, current state 2, target state 2] -> 256 -> 256 -> 128 -> 64 -> next state 2,
  PReLU after each hidden layer and Dropout(p = 0.5) after every hidden layer but the last;
  dropout stays on at inference (MPNet's stochastic planner). Loss: MSE.

PReLU has one learnt slope per layer (initial 0.25). Linear layers use PyTorch's default
uniform(+-1/sqrt(fan_in)) initialisation. Positions enter normalised: ``normalise`` maps the
workspace to [-1, 1]^2 (and the planner's output is read back with ``denormalise``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from lpjax.baselines.mpnet.maps import CLOUD_POINTS, WORKSPACE_LOWER, WORKSPACE_UPPER

LATENT_SIZE = 28
ENCODER_SIZES = (2 * CLOUD_POINTS, 256, 128, LATENT_SIZE)
PLANNER_SIZES = (LATENT_SIZE + 4, 256, 256, 128, 64, 2)
DROPOUT_RATE = 0.5
CONTRACTIVE_WEIGHT = 1e-3

_CENTER = (WORKSPACE_LOWER + WORKSPACE_UPPER) / 2
_HALF = (WORKSPACE_UPPER - WORKSPACE_LOWER) / 2


def normalise(points: Array) -> Array:
    """Workspace coordinates [m] (..., 2) -> [-1, 1]^2."""
    return (points - jnp.asarray(_CENTER, points.dtype)) / jnp.asarray(_HALF, points.dtype)


def denormalise(points: Array) -> Array:
    return points * jnp.asarray(_HALF, points.dtype) + jnp.asarray(_CENTER, points.dtype)


def init_mlp(key: Array, sizes: tuple[int, ...]) -> list[dict]:
    """Layers [{'w': (m, n), 'b': (n,), 'a': ()}, ...]; 'a' is the PReLU slope after the layer."""
    layers = []
    for key_layer, (fan_in, fan_out) in zip(jax.random.split(key, len(sizes) - 1), zip(sizes[:-1], sizes[1:])):
        key_w, key_b = jax.random.split(key_layer)
        bound = 1.0 / np.sqrt(fan_in)
        layers.append(
            {
                "w": jax.random.uniform(key_w, (fan_in, fan_out), jnp.float32, -bound, bound),
                "b": jax.random.uniform(key_b, (fan_out,), jnp.float32, -bound, bound),
                "a": jnp.asarray(0.25, jnp.float32),
            }
        )
    return layers


def prelu(x: Array, slope: Array) -> Array:
    return jnp.where(x >= 0, x, slope * x)


def mlp(layers: list[dict], x: Array, key: Array | None = None, dropout_layers: int = 0) -> Array:
    """PReLU MLP (no activation after the last layer); Dropout(DROPOUT_RATE) after the first
    ``dropout_layers`` hidden layers when ``key`` is given (inverted dropout: kept units x 2)."""
    for i, layer in enumerate(layers):
        x = x @ layer["w"] + layer["b"]
        if i == len(layers) - 1:
            break
        x = prelu(x, layer["a"])
        if key is not None and i < dropout_layers:
            # uniforms drawn in x's dtype, so that the samples do not depend on jax_enable_x64
            keep = jax.random.uniform(jax.random.fold_in(key, i), x.shape, x.dtype) < 1.0 - DROPOUT_RATE
            x = jnp.where(keep, x / (1.0 - DROPOUT_RATE), 0.0)
    return x


def init_autoencoder(key: Array) -> dict:
    key_encoder, key_decoder = jax.random.split(key)
    return {"encoder": init_mlp(key_encoder, ENCODER_SIZES), "decoder": init_mlp(key_decoder, ENCODER_SIZES[::-1])}


def encode(encoder: list[dict], cloud: Array) -> Array:
    """Point cloud (..., CLOUD_POINTS, 2) [m] -> latent (..., LATENT_SIZE)."""
    flat = normalise(cloud).reshape(cloud.shape[:-2] + (-1,))
    return mlp(encoder, flat)


def autoencoder_loss(params: dict, clouds: Array) -> tuple[Array, Array]:
    """(total, reconstruction MSE) of a batch of clouds (B, CLOUD_POINTS, 2)."""
    flat = normalise(clouds).reshape(clouds.shape[0], -1)
    reconstruction = mlp(params["decoder"], mlp(params["encoder"], flat))
    mse = jnp.mean((reconstruction - flat) ** 2)
    return mse + CONTRACTIVE_WEIGHT * jnp.sum(params["encoder"][-1]["w"] ** 2), mse


def init_planner(key: Array) -> list[dict]:
    return init_mlp(key, PLANNER_SIZES)


def planner_step(planner: list[dict], latent: Array, current: Array, target: Array, key: Array) -> Array:
    """Next state (2,) [m] from latent (28,), current and target states (2,) [m]; dropout on."""
    x = jnp.concatenate([latent, normalise(current), normalise(target)], axis=-1)
    return denormalise(mlp(planner, x, key, dropout_layers=len(PLANNER_SIZES) - 3))


def planner_loss(
    planner: list[dict], latent: Array, current: Array, target: Array, following: Array, key: Array
) -> Array:
    """MSE (in normalised coordinates) of the predicted next state over a batch (B, ...)."""
    keys = jax.random.split(key, latent.shape[0])
    predicted = jax.vmap(planner_step, in_axes=(None, 0, 0, 0, 0))(planner, latent, current, target, keys)
    return jnp.mean((normalise(predicted) - normalise(following)) ** 2)


def to_arrays(prefix: str, layers: list[dict]) -> dict[str, np.ndarray]:
    """Flatten layers to {'prefix.0.w': array, ...} for ``np.savez``."""
    return {
        f"{prefix}.{i}.{name}": np.asarray(value) for i, layer in enumerate(layers) for name, value in layer.items()
    }


def from_arrays(prefix: str, arrays) -> list[dict]:
    """Inverse of :func:`to_arrays` (reads ``prefix.i.{w,b,a}`` for i = 0, 1, ... until absent)."""
    layers = []
    while f"{prefix}.{len(layers)}.w" in arrays:
        i = len(layers)
        layers.append({name: jnp.asarray(arrays[f"{prefix}.{i}.{name}"], jnp.float32) for name in ("w", "b", "a")})
    if not layers:
        raise ValueError(f"weights: no '{prefix}.0.w' array found")
    return layers
