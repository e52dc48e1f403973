"""Per-episode return and cost (J_c) of the residual recipe's untrained base — a zero correction, i.e.
re-projection + pure pursuit — on a scenario: where the cost limit `d` of `configs/ppo_lag.toml` comes from.

    python -m asyncshield_train.base_cost paper-train --episodes 400 --seed 0
"""

from __future__ import annotations

import argparse

import numpy as np

from .config import ModelConfig
from .envs import make_vec_env
from .networks import LOOKAHEAD_TARGET_INDEX, subgoal


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenario")
    ap.add_argument("--episodes", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--num-envs", type=int, default=16)
    args = ap.parse_args(argv)
    env = make_vec_env(args.scenario, args.num_envs, threads=1)
    obs = env.reset(args.seed)
    zero = np.zeros((args.num_envs, env.act_dim), np.float32)
    correction_max_m = np.float32(ModelConfig().correction_max_m)  # irrelevant to a zero correction
    episodes = []
    while len(episodes) < args.episodes:
        action = subgoal(zero, obs, np.float32(env.subgoal_max_m), LOOKAHEAD_TARGET_INDEX, correction_max_m)
        obs, _, _, _, _, info = env.step(action.astype(np.float32))
        for i in np.nonzero(info["episode_done"])[0]:
            episodes.append((info["episode_return"][i], info["episode_cost"][i], info["success"][i], info["collision"][i]))
    e = np.array(episodes[: args.episodes], float)
    success, collision = e[:, 2] > 0, e[:, 3] > 0
    print(f"{args.scenario}: {len(e)} episodes, SR {100 * success.mean():.1f} %, collisions {100 * collision.mean():.1f} %")
    print(f"J_c {e[:, 1].mean():.1f} (successes {e[success, 1].mean():.1f}, collisions {e[collision, 1].mean():.1f}); "
          f"return {e[:, 0].mean():.1f}")


if __name__ == "__main__":
    main()
