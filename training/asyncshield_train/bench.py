"""Times one jitted PPO minibatch step (64 × 160 input, 64-64 actor and critics, three Adams), the number
DESIGN §8 quotes (≈0.4 ms), by timing whole update passes over an OmniSafe-sized epoch.

    python -m asyncshield_train.bench [--passes 10]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from .config import load_config
from .ppo_lag import Batch, OptStates, init_params, make_optimizers, make_update_pass


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--passes", type=int, default=10)
    args = ap.parse_args(argv)
    cfg = load_config(None)
    n, obs_dim = cfg.run.steps_per_epoch, 160
    params = init_params(jax.random.PRNGKey(0), cfg, obs_dim, 2)
    actor_opt, critic_opt = make_optimizers(cfg)
    opt = OptStates(actor_opt.init(params.actor), critic_opt.init(params.reward_critic),
                    critic_opt.init(params.cost_critic))
    rng = np.random.default_rng(0)
    f = lambda *shape: jnp.asarray(rng.normal(size=shape).astype(np.float32))  # noqa: E731
    batch = Batch(f(n, obs_dim), f(n, 2), f(n), f(n), f(n), f(n))
    update_pass = make_update_pass(cfg, actor_opt, critic_opt)
    old_mean, old_log_std = f(n, 2), params.actor["log_std"]
    key = jax.random.PRNGKey(1)
    params, opt, stats = update_pass(params, opt, batch, old_mean, old_log_std, key)  # compile
    jax.block_until_ready(stats["kl"])
    times = []
    for _ in range(args.passes):
        t0 = time.perf_counter()
        params, opt, stats = update_pass(params, opt, batch, old_mean, old_log_std, key)
        jax.block_until_ready(stats["kl"])
        times.append(time.perf_counter() - t0)
    per_mb_ms = 1e3 * np.median(times) / (n // cfg.ppo.minibatch_size)
    print(f"{n // cfg.ppo.minibatch_size} minibatches/pass, median pass {1e3 * np.median(times):.1f} ms, "
          f"{per_mb_ms:.3f} ms per minibatch step (jax {jax.__version__}, {jax.devices()[0].platform})")


if __name__ == "__main__":
    main()
