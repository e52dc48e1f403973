"""Environment steps per second of the Rust `VecEnv` as the trainer sees it (numpy in and out, same-step
auto-reset, so world generation and every reset are in the number), for each thread count asked for.

Actions follow the observation's pure-pursuit target (the point the residual policy starts from), so episodes
end as a competent driver's do and the reset rate is realistic — the policy of `benches/sim_env.rs`.

    python -m asyncshield_train.env_bench [--scenario paper-train] [--num-envs 16] [--threads 1 2] [--seconds 10]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from .envs import make_vec_env
from .networks import LOOKAHEAD_TARGET_INDEX


def steps_per_second(scenario: str, num_envs: int, threads: int, seconds: float) -> tuple[float, int]:
    """(env steps/s over `seconds` of stepping after a warm-up, episodes finished in that time)."""
    env = make_vec_env(scenario, num_envs, threads=threads)
    obs = env.reset(seed=0)
    target = slice(LOOKAHEAD_TARGET_INDEX, LOOKAHEAD_TARGET_INDEX + 2)
    for _ in range(50):  # warm-up: first plans, allocations
        obs, *_ = env.step(np.ascontiguousarray(obs[:, target]))
    steps, episodes = 0, 0
    start = time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        obs, _, _, _, _, info = env.step(np.ascontiguousarray(obs[:, target]))
        steps += num_envs
        episodes += int(np.count_nonzero(info["episode_done"]))
    return steps / elapsed, episodes


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-train", help="preset name or scenario TOML path")
    ap.add_argument("--num-envs", type=int, default=16)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--seconds", type=float, default=10.0, help="stepping time per thread count")
    args = ap.parse_args(argv)
    for threads in args.threads:
        rate, episodes = steps_per_second(args.scenario, args.num_envs, threads, args.seconds)
        print(f"{args.scenario}: {args.num_envs} worlds, {threads} thread(s): {rate:,.0f} env steps/s "
              f"({episodes} episodes finished in {args.seconds:g} s)")


if __name__ == "__main__":
    main()
