"""PPO-Lagrangian (OmniSafe PPOLag semantics) in JAX: GAE for both critics, the Lagrange multiplier, and a
jitted update pass (shuffle + scan over minibatches) so one epoch's update is a handful of XLA calls.

Conventions follow OmniSafe: λ is updated from the mean episode cost *before* the policy update; the policy
advantage is `(A_r − λ·A_c)/(1 + λ)` with `A_r` standardised; `A_c` is standardised too (OmniSafe only
centres it), because a collision's terminal cost is hundreds of steps' worth of cost in one step, so a centred
`A_c` would outweigh `A_r` at any λ above 0.001 and λ would no longer set the trade-off; each critic
regresses onto its GAE return; time-outs bootstrap from V(final obs), terminations do not.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .config import TrainConfig
from .networks import actor_mean, critic_value, gaussian_kl, gaussian_log_prob, init_actor, init_critic


class Params(NamedTuple):
    actor: dict
    reward_critic: list
    cost_critic: list


class OptStates(NamedTuple):
    actor: optax.OptState
    reward_critic: optax.OptState
    cost_critic: optax.OptState


class Batch(NamedTuple):
    obs_n: jax.Array  # normalised observations, [B, obs_dim]
    u: jax.Array  # pre-squash actions, [B, act_dim]
    logp: jax.Array  # behaviour log-probabilities, [B]
    adv: jax.Array  # combined policy advantage, [B]
    target_r: jax.Array  # reward-critic GAE return, [B]
    target_c: jax.Array  # cost-critic GAE return, [B]
    critic_in: jax.Array | None = None  # the critics' input with a privileged critic (obs_n + privileged state)


def make_optimizers(cfg: TrainConfig):
    """Separate Adam per network, each behind a global-norm clip; the actor's lr is injectable for decay."""
    clip = optax.clip_by_global_norm(cfg.ppo.max_grad_norm)
    actor = optax.chain(clip, optax.inject_hyperparams(optax.adam)(learning_rate=cfg.ppo.actor_lr))
    critic = optax.chain(clip, optax.adam(cfg.ppo.critic_lr))
    return actor, critic


def init_params(key: jax.Array, cfg: TrainConfig, obs_dim: int, act_dim: int, critic_dim: int | None = None) -> Params:
    """`critic_dim`: the critics' input length (default `obs_dim`; more with a privileged critic)."""
    ka, kr, kc = jax.random.split(key, 3)
    hidden = cfg.model.hidden_sizes
    critic_dim = obs_dim if critic_dim is None else critic_dim
    return Params(
        actor=init_actor(ka, obs_dim, act_dim, hidden, cfg.model.init_log_std),
        reward_critic=init_critic(kr, critic_dim, hidden),
        cost_critic=init_critic(kc, critic_dim, hidden),
    )


def set_actor_lr(opt_state: OptStates, lr: float) -> OptStates:
    """Linear decay is applied per epoch by rewriting the injected hyperparameter."""
    opt_state.actor[1].hyperparams["learning_rate"] = jnp.asarray(lr, jnp.float32)
    return opt_state


@partial(jax.jit, static_argnames=("activation", "mirror_symmetric"))
def act(params: Params, obs_n: jax.Array, critic_in: jax.Array, key: jax.Array, activation: str, mirror_symmetric: bool):
    """Samples pre-squash actions for a batch of worlds; returns (u, logp, v_r, v_c, next_key).

    The key is split inside the jitted call, so a rollout step costs one dispatch."""
    key, sub = jax.random.split(key)
    mean = actor_mean(params.actor, obs_n, activation, mirror_symmetric)
    log_std = params.actor["log_std"]
    u = mean + jnp.exp(log_std) * jax.random.normal(sub, mean.shape)
    logp = gaussian_log_prob(mean, log_std, u)
    v_r = critic_value(params.reward_critic, critic_in, activation)
    v_c = critic_value(params.cost_critic, critic_in, activation)
    return u, logp, v_r, v_c, key


@partial(jax.jit, static_argnames=("activation",))
def values(params: Params, critic_in: jax.Array, activation: str):
    return critic_value(params.reward_critic, critic_in, activation), critic_value(params.cost_critic, critic_in, activation)


def gae(rewards, values_t, next_values, terminated, done, gamma, lam):
    """Generalised advantage estimation over a [T, N] rollout.

    `next_values[t]` is V(s_{t+1}) — V(final obs) where the episode was truncated at t; `terminated` zeroes the
    bootstrap; `done` (terminated or truncated) cuts the λ-trace at episode boundaries.
    """
    T = rewards.shape[0]
    adv = np.zeros_like(rewards)
    last = np.zeros_like(rewards[0])
    for t in range(T - 1, -1, -1):
        delta = rewards[t] + gamma * next_values[t] * (1.0 - terminated[t]) - values_t[t]
        last = delta + gamma * lam * (1.0 - done[t]) * last
        adv[t] = last
    return adv, adv + values_t


def policy_advantage(adv_r: np.ndarray, adv_c: np.ndarray, penalty: float) -> np.ndarray:
    """PPOLag's mix `(A_r − λ·A_c)/(1 + λ)` of the standardised advantages (see the module note on A_c)."""
    adv_r = (adv_r - adv_r.mean()) / (adv_r.std() + 1e-8)
    adv_c = (adv_c - adv_c.mean()) / (adv_c.std() + 1e-8)
    return (adv_r - penalty * adv_c) / (1.0 + penalty)


class Lagrange:
    """λ ≥ 0 trained by Adam on `−λ·(J_c − d)` (OmniSafe common/lagrange.py), clamped after each step."""

    def __init__(self, cost_limit: float, init: float, lr: float, enabled: bool):
        self.cost_limit = cost_limit
        self.enabled = enabled
        self.value = float(init) if enabled else 0.0
        self._opt = optax.adam(lr)
        self._state = self._opt.init(jnp.asarray(self.value))

    def update(self, mean_episode_cost: float) -> float:
        if not self.enabled:
            return self.value
        grad = -(mean_episode_cost - self.cost_limit)  # d/dλ of −λ·(J_c − d)
        updates, self._state = self._opt.update(jnp.asarray(grad, jnp.float32), self._state)
        self.value = max(0.0, float(self.value + updates))
        return self.value

    def state_dict(self) -> dict:
        return {"value": self.value, "opt": jax.device_get(self._state)}

    def load_state_dict(self, state: dict) -> None:
        self.value = float(state["value"])
        self._state = jax.tree_util.tree_map(jnp.asarray, state["opt"])


def make_update_pass(cfg: TrainConfig, actor_opt, critic_opt):
    """Builds the jitted function that runs one shuffled pass over the epoch's batch.

    Returns (params, opt_states, stats) where stats holds the mean losses and the KL between the behaviour
    policy and the updated policy over the whole batch (for the KL early stop).
    """
    activation = cfg.model.activation
    mirror_symmetric = cfg.model.mirror_symmetric
    clip_ratio = cfg.ppo.clip_ratio
    entropy_coef = cfg.ppo.entropy_coef
    mb_size = cfg.ppo.minibatch_size
    # A floor under the learned std: the KL early stop bounds a mean step by ~0.2 std, so a collapsed std
    # freezes the mean (models/asyncshield.md, "a floor under the std").
    min_log_std = math.log(cfg.ppo.min_std) if cfg.ppo.min_std > 0 else None

    def actor_loss(actor, mb: Batch):
        mean = actor_mean(actor, mb.obs_n, activation, mirror_symmetric)
        logp = gaussian_log_prob(mean, actor["log_std"], mb.u)
        ratio = jnp.exp(logp - mb.logp)
        surr = jnp.minimum(ratio * mb.adv, jnp.clip(ratio, 1 - clip_ratio, 1 + clip_ratio) * mb.adv)
        entropy = jnp.sum(actor["log_std"] + 0.5 * jnp.log(2 * jnp.pi * jnp.e))
        return -jnp.mean(surr) - entropy_coef * entropy

    def critic_loss(critic, obs_n, target):
        return jnp.mean((critic_value(critic, obs_n, activation) - target) ** 2)

    def step(batch: Batch, carry, idx):
        params, opt = carry
        mb = jax.tree_util.tree_map(lambda x: x[idx], batch)
        la, ga = jax.value_and_grad(actor_loss)(params.actor, mb)
        critic_in = mb.obs_n if mb.critic_in is None else mb.critic_in
        lr, gr = jax.value_and_grad(critic_loss)(params.reward_critic, critic_in, mb.target_r)
        lc, gc = jax.value_and_grad(critic_loss)(params.cost_critic, critic_in, mb.target_c)
        ua, oa = actor_opt.update(ga, opt.actor, params.actor)
        ur, orc = critic_opt.update(gr, opt.reward_critic, params.reward_critic)
        uc, occ = critic_opt.update(gc, opt.cost_critic, params.cost_critic)
        actor = optax.apply_updates(params.actor, ua)
        if min_log_std is not None:
            actor = {**actor, "log_std": jnp.maximum(actor["log_std"], min_log_std)}
        params = Params(
            actor,
            optax.apply_updates(params.reward_critic, ur),
            optax.apply_updates(params.cost_critic, uc),
        )
        return (params, OptStates(oa, orc, occ)), jnp.stack([la, lr, lc])

    @jax.jit
    def update_pass(params: Params, opt: OptStates, batch: Batch, old_mean: jax.Array, old_log_std, key):
        n = batch.obs_n.shape[0]
        n_mb = n // mb_size
        perm = jax.random.permutation(key, n)[: n_mb * mb_size].reshape(n_mb, mb_size)
        (params, opt), losses = jax.lax.scan(partial(step, batch), (params, opt), perm)
        new_mean = actor_mean(params.actor, batch.obs_n, activation, mirror_symmetric)
        kl = jnp.mean(gaussian_kl(old_mean, old_log_std, new_mean, params.actor["log_std"]))
        stats = {
            "loss_actor": losses[:, 0].mean(),
            "loss_reward_critic": losses[:, 1].mean(),
            "loss_cost_critic": losses[:, 2].mean(),
            "kl": kl,
        }
        return params, opt, stats

    return update_pass


_actor_mean = jax.jit(actor_mean, static_argnums=(2, 3))


def update(cfg: TrainConfig, update_pass, params: Params, opt: OptStates, batch: Batch, key: jax.Array):
    """Up to `update_iters` passes, stopping once KL(old ‖ new) exceeds `target_kl` (OmniSafe's rule)."""
    activation = cfg.model.activation
    old_mean = _actor_mean(params.actor, batch.obs_n, activation, cfg.model.mirror_symmetric)
    old_log_std = params.actor["log_std"]
    stats = {}
    passes = 0
    for _ in range(cfg.ppo.update_iters):
        key, sub = jax.random.split(key)
        params, opt, stats = update_pass(params, opt, batch, old_mean, old_log_std, sub)
        passes += 1
        if float(stats["kl"]) > cfg.ppo.target_kl:
            break
    stats = {k: float(v) for k, v in stats.items()}
    stats["update_passes"] = passes
    return params, opt, stats
