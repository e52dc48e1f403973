"""The simulator's step rate and the Safety-Gymnasium anchor, measured side by side on this machine.

The issue's targets are relative to the anchor measured beside the simulator, and both numbers move with the
hardware (2026-12-16: 50,600 steps/s and 548 anchor steps/s; 2026-12-18, another machine: 44,700 and 384; a
third the same day: 53,751 and 533), so they are only comparable when taken in alternation on one machine.
Each round runs the `sim_env` benchmark's thread-CPU group once, then the anchor once; the medians and the
ratio are printed at the end.

    python3 scripts/anchor/side_by_side.py --rounds 5 --anchor-python /tmp/sg310/bin/python

Needs the anchor's Python 3.10 venv (see safety_gymnasium_steps.py) and cargo; run it on an otherwise idle
machine (a build beside it moves both numbers).
"""

import argparse
import json
import re
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BENCHES = ("paper_train", "paper_literal_train")
# Criterion's throughput line (the bench counts one element per world step): the median of its three values.
THROUGHPUT = re.compile(
    r"^on_cpu/vec_env/step_16_worlds_with_autoreset/(\S+)\s*\n.*\n\s*thrpt:\s*\[\S+ \S+ (\S+) (\S+)", re.M
)
ELEMENTS = {"elem/s": 1.0, "Kelem/s": 1e3, "Melem/s": 1e6, "Gelem/s": 1e9}


def bench_executable() -> str:
    """Builds the `sim_env` bench (release profile) and returns its executable."""
    out = subprocess.run(
        ["cargo", "bench", "--bench", "sim_env", "--no-run", "--message-format=json"],
        cwd=ROOT, check=True, capture_output=True, text=True,
    ).stdout
    for line in out.splitlines():
        message = json.loads(line)
        if message.get("reason") == "compiler-artifact" and message.get("executable") and \
                message["target"]["name"] == "sim_env":
            return message["executable"]
    sys.exit("side_by_side: cargo built no sim_env bench executable")


def bench_round(executable: str) -> dict:
    """Environment steps per second (thread-CPU) of each bench, from one run of the thread-CPU group."""
    out = subprocess.run(
        [executable, "--bench", "on_cpu", "--noplot", "--warm-up-time", "1", "--measurement-time", "4"],
        cwd=ROOT, check=True, capture_output=True, text=True,
    ).stdout
    rates = {name: float(value) * ELEMENTS[unit] for name, value, unit in THROUGHPUT.findall(out)}
    missing = [b for b in BENCHES if b not in rates]
    if missing:
        sys.exit(f"side_by_side: no throughput for {missing} in the bench output")
    return rates


def anchor_round(python: str) -> dict:
    out = subprocess.run(
        [python, str(ROOT / "scripts/anchor/safety_gymnasium_steps.py"), "--episodes", "5"],
        cwd=ROOT, check=True, capture_output=True, text=True,
    ).stdout
    return json.loads(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--anchor-python", default="/tmp/sg310/bin/python",
                        help="Python 3.10 with scripts/anchor/requirements.txt installed")
    args = parser.parse_args()
    if args.rounds < 1:
        sys.exit("side_by_side: --rounds must be at least 1")
    if not Path(args.anchor_python).exists():
        sys.exit(f"side_by_side: {args.anchor_python} not found (set up the venv: see "
                 "scripts/anchor/safety_gymnasium_steps.py)")

    executable = bench_executable()
    steps_per_s = {b: [] for b in BENCHES}
    anchor = []
    for r in range(1, args.rounds + 1):
        rates = bench_round(executable)
        for b in BENCHES:
            steps_per_s[b].append(rates[b])
        a = anchor_round(args.anchor_python)
        anchor.append(a["steps_per_s_including_resets"])
        print(f"round {r}/{args.rounds}: " + ", ".join(
            f"{b} {rates[b]:,.0f} steps/s" for b in BENCHES
        ) + f"; anchor {anchor[-1]:.1f} steps/s (steps only {a['steps_per_s_steps_only']:.0f}, "
            f"reset {a['mean_reset_s']:.2f} s)", flush=True)

    a = statistics.median(anchor)
    print(f"\nmedians over {args.rounds} alternated rounds (anchor {min(anchor):.1f}–{max(anchor):.1f}):")
    print(f"  Safety-Gymnasium SafetyPointGoal1-v0, resets included: {a:.1f} steps/s")
    for b in BENCHES:
        s = statistics.median(steps_per_s[b])
        print(f"  simulator {b}: {s:,.0f} steps/s per core "
              f"({min(steps_per_s[b]):,.0f}–{max(steps_per_s[b]):,.0f}) = {s / a:.0f}x the anchor")


if __name__ == "__main__":
    main()
