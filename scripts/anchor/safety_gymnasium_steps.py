"""Anchor for the simulator benchmark: Safety-Gymnasium's SafetyPointGoal1-v0 (the paper's training stack).

Measures random-action environment steps per second on one core, with resets counted and without, so the
Rust simulator's steps/s can be compared against it on the same machine (`side_by_side.py` runs the two in
alternation). Setup (Python 3.10 only):

    ~/.pyenv/versions/3.10.13/bin/python -m venv /tmp/sg310
    /tmp/sg310/bin/pip install -r scripts/anchor/requirements.txt
    /tmp/sg310/bin/python scripts/anchor/safety_gymnasium_steps.py --episodes 5
"""

import argparse
import json
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, like the Rust benchmark

import numpy as np
import safety_gymnasium


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="SafetyPointGoal1-v0")
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    env = safety_gymnasium.make(args.env)
    rng = np.random.default_rng(args.seed)
    low, high = env.action_space.low, env.action_space.high

    steps = 0
    step_time_s = 0.0
    reset_time_s = 0.0
    wall_start = time.perf_counter()
    for episode in range(args.episodes):
        t0 = time.perf_counter()
        env.reset(seed=args.seed + episode)
        reset_time_s += time.perf_counter() - t0
        done = False
        while not done:
            action = rng.uniform(low, high).astype(np.float32)
            t0 = time.perf_counter()
            _, _, _, terminated, truncated, _ = env.step(action)
            step_time_s += time.perf_counter() - t0
            steps += 1
            done = terminated or truncated
    wall_s = time.perf_counter() - wall_start

    print(
        json.dumps(
            {
                "env": args.env,
                "episodes": args.episodes,
                "steps": steps,
                "steps_per_s_including_resets": steps / wall_s,
                "steps_per_s_steps_only": steps / step_time_s,
                "mean_reset_s": reset_time_s / args.episodes,
                "wall_s": wall_s,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
