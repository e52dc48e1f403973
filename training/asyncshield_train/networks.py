"""The adapter's networks as plain JAX pytrees: an MLP, the squashed Gaussian actor and its two critics.

Parameters are dicts of arrays (no framework classes), so checkpoints are plain numpy and the ONNX exporter
reads the very same arrays the trainer used.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

ACTIVATIONS = {"tanh": jnp.tanh, "relu": jax.nn.relu}


def init_mlp(key: jax.Array, sizes: list[int], out_scale: float) -> list[dict[str, jax.Array]]:
    """Orthogonal init (gain sqrt 2 for hidden layers, `out_scale` for the last), zero biases."""
    layers = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, (fan_in, fan_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        gain = out_scale if i == len(sizes) - 2 else math.sqrt(2.0)
        w = jax.nn.initializers.orthogonal(gain)(keys[i], (fan_in, fan_out), jnp.float32)
        layers.append({"w": w, "b": jnp.zeros((fan_out,), jnp.float32)})
    return layers


def mlp(layers: list[dict[str, jax.Array]], x: jax.Array, activation: str) -> jax.Array:
    act = ACTIVATIONS[activation]
    for layer in layers[:-1]:
        x = act(x @ layer["w"] + layer["b"])
    last = layers[-1]
    return x @ last["w"] + last["b"]


def init_actor(key: jax.Array, obs_dim: int, act_dim: int, hidden: list[int], init_log_std: float) -> dict:
    return {
        "mlp": init_mlp(key, [obs_dim, *hidden, act_dim], out_scale=0.01),
        "log_std": jnp.full((act_dim,), init_log_std, jnp.float32),
    }


# Mirror symmetry of the observation contract (core's observation.rs, v2): reflecting the world about the
# robot's x axis negates every y (look-ahead points, the previous sub-goal), the lateral velocity and the yaw
# rate, and maps LiDAR bin k (heading [-π + kΔ, -π + (k+1)Δ)) to bin 143 − k. A sub-goal's y negates too.
LOOKAHEAD_FLOATS = 10
LIDAR_BINS = 144
MOTION_MIRROR_SIGNS = (1.0, -1.0, -1.0, 1.0, -1.0, 1.0)  # vx, vy, ω, prev_dx, prev_dy, intent_age
OBS_DIM = LOOKAHEAD_FLOATS + LIDAR_BINS + len(MOTION_MIRROR_SIGNS)
# The env contract (`VecEnv.metadata`) this mirror is written for; the trainer refuses any other layout.
MIRROR_CONTRACT = {
    "asyncshield.obs_version": "2",
    "asyncshield.waypoints": str(LOOKAHEAD_FLOATS // 2),
    "asyncshield.lidar_bins": str(LIDAR_BINS),
}
ACTION_MIRROR_SIGNS = np.array([1.0, -1.0], np.float32)


def _observation_mirror() -> tuple[np.ndarray, np.ndarray]:
    points = np.arange(LOOKAHEAD_FLOATS)
    bins = LOOKAHEAD_FLOATS + LIDAR_BINS - 1 - np.arange(LIDAR_BINS)
    motion = LOOKAHEAD_FLOATS + LIDAR_BINS + np.arange(len(MOTION_MIRROR_SIGNS))
    sign = np.concatenate([np.tile([1.0, -1.0], LOOKAHEAD_FLOATS // 2), np.ones(LIDAR_BINS), MOTION_MIRROR_SIGNS])
    return np.concatenate([points, bins, motion]), sign.astype(np.float32)


# `mirror(obs) = obs[..., OBS_MIRROR_INDEX] * OBS_MIRROR_SIGN`: a signed permutation and an involution.
OBS_MIRROR_INDEX, OBS_MIRROR_SIGN = _observation_mirror()


def mirror_obs(obs):
    """The observation of the mirrored world (numpy or JAX arrays, last axis `OBS_DIM`)."""
    return obs[..., OBS_MIRROR_INDEX] * OBS_MIRROR_SIGN


def actor_mean(actor: dict, obs_n, activation: str, mirror_symmetric: bool):
    """The actor's pre-squash mean. Mirror-symmetric actors average the MLP with its reflection,
    `(f(z) + M f(mirror(z))) / 2` (Abdolhosseini et al. 2019, "On Learning Symmetric Locomotion"), so the policy
    steers a mirrored world exactly as its mirror image: it can have no side it prefers, and on a symmetric
    observation (a straight intent in open space) its correction has no lateral part at all. Needs a
    normaliser with mirror-symmetric statistics (`RunningNormalizer(mirror_symmetric=True)`), so that
    normalising commutes with `mirror_obs`."""
    mean = mlp(actor["mlp"], obs_n, activation)
    if not mirror_symmetric:
        return mean
    return 0.5 * (mean + mlp(actor["mlp"], mirror_obs(obs_n), activation) * ACTION_MIRROR_SIGNS)


def init_critic(key: jax.Array, obs_dim: int, hidden: list[int]) -> list[dict[str, jax.Array]]:
    return init_mlp(key, [obs_dim, *hidden, 1], out_scale=1.0)


def critic_value(layers: list[dict[str, jax.Array]], obs_n: jax.Array, activation: str) -> jax.Array:
    return mlp(layers, obs_n, activation)[..., 0]


def gaussian_log_prob(mean: jax.Array, log_std: jax.Array, u: jax.Array) -> jax.Array:
    """Log-density of the pre-squash action `u`; the tanh Jacobian cancels in PPO's ratio, so it is omitted."""
    z = (u - mean) / jnp.exp(log_std)
    return jnp.sum(-0.5 * z * z - log_std - 0.5 * math.log(2.0 * math.pi), axis=-1)


def gaussian_kl(mean_p, log_std_p, mean_q, log_std_q) -> jax.Array:
    """KL(p || q) of diagonal Gaussians, summed over action dimensions."""
    var_p, var_q = jnp.exp(2 * log_std_p), jnp.exp(2 * log_std_q)
    kl = log_std_q - log_std_p + (var_p + (mean_p - mean_q) ** 2) / (2 * var_q) - 0.5
    return jnp.sum(kl, axis=-1)


SQUASH_EPS = 1e-6


def smooth_norm(v, xp=np):
    """`sqrt(Σv² + SQUASH_EPS²)` over the last axis: the norm, smooth through 0 (the ONNX graph's too)."""
    return xp.sqrt(xp.sum(v * v, axis=-1, keepdims=True) + SQUASH_EPS**2)


def squash(u, subgoal_max_m: float, xp=np):
    """Radial tanh squashing: `R · tanh(‖u‖) · u/‖u‖`, so the sub-goal's norm stays below `R` (the core loader
    reads `asyncshield.subgoal_max_m` as a norm bound) and directions are preserved. `‖u‖` is smoothed by
    `SQUASH_EPS` so the map is smooth through 0. The ONNX graph computes the same expression."""
    norm = smooth_norm(u, xp)
    return subgoal_max_m * xp.tanh(norm) / norm * u


# Observation index of the last look-ahead point's x (points come first, x and y interleaved): the point
# re-projection + pure pursuit drives to (the simulator's PURE_PURSUIT_LOOKAHEAD_INDEX = 4).
LOOKAHEAD_TARGET_INDEX = 8


def subgoal(u, obs, subgoal_max_m: float, residual_index: int | None, correction_max_m: float | None = None, xp=np):
    """The deployed action for pre-squash `u` and raw observations `obs`: `squash(u, subgoal_max_m)`, or, when
    `residual_index` is set, the look-ahead point `obs[residual_index : residual_index + 2]` plus
    `squash(u, correction_max_m)`, the sum scaled back onto the `subgoal_max_m` disc when beyond it (as the
    simulator clips actions). A correction range of twice the disc's radius reaches every point of the disc
    from any look-ahead point on it, so the bound never swallows a correction the robot needs (a stop, a
    sideways step). The ONNX graph computes the same expression."""
    if residual_index is None:
        return squash(u, subgoal_max_m, xp)
    s = obs[..., residual_index : residual_index + 2] + squash(u, correction_max_m, xp)
    return s * xp.minimum(np.float32(1.0), subgoal_max_m / smooth_norm(s, xp))


def deterministic_subgoal(
    actor: dict,
    obs: np.ndarray,
    obs_n: np.ndarray,
    activation: str,
    subgoal_max_m: float,
    residual_index: int | None,
    correction_max_m: float | None = None,
    mirror_symmetric: bool = False,
) -> np.ndarray:
    """What the exported graph computes: the mean action through `subgoal`."""
    mean = np.asarray(actor_mean(actor, jnp.asarray(obs_n, jnp.float32), activation, mirror_symmetric), np.float32)
    correction = None if correction_max_m is None else np.float32(correction_max_m)
    return subgoal(
        mean, np.asarray(obs, np.float32), np.float32(subgoal_max_m), residual_index, correction
    ).astype(np.float32)
