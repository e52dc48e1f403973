"""Model selection on the validation seeds: every snapshot of a run (`run.snapshot_every_epochs`) exported and
evaluated by the simulator's own harness behind the daemon's decision (`asyncshield-sim eval --validation`,
seeds 10000.. of `paper-eval-ideal` and `paper-eval-mixed`), the one with the highest mean success rate of the
two profiles kept as `selected.pkl`. The evaluation seeds 0..600 are never touched.

    python -m asyncshield_train.select runs/full0                 # the full method (`--method asyncshield`)
    python -m asyncshield_train.select runs/nosafe0 --method no-safety
    python -m asyncshield_train.select runs/full0 --method asyncshield-governor   # behind core's governor

Writes `validation.csv` (one row per snapshot) and `validation_curve.png` into the run directory.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from . import checkpoint
from .export import export_onnx

SCENARIOS = ("paper-eval-ideal", "paper-eval-mixed")
# Each learned method of the harness: its model flag and its name in results.json.
MODEL_FLAGS = {"asyncshield": "--model", "asyncshield-governor": "--model", "no-safety": "--model-nosafety"}
RESULT_NAMES = {"asyncshield": "AsyncShield", "asyncshield-governor": "AsyncShieldGovernor", "no-safety": "NoSafety"}


def default_sim() -> Path:
    target = Path(os.environ.get("CARGO_TARGET_DIR", Path.home() / ".cache" / "asyncshield" / "target"))
    return target / "release" / "asyncshield-sim"


def validate(sim: Path, onnx: Path, method: str, episodes: int, out: Path) -> dict[str, dict]:
    """Runs the harness on the validation seeds; returns {scenario: the method's row of results.json}."""
    cmd = [str(sim), "eval", "--scenario", *SCENARIOS, "--methods", method, "--episodes", str(episodes),
           "--validation", "--no-figure", MODEL_FLAGS[method], str(onnx), "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"select: `{' '.join(cmd)}` failed:\n{done.stderr}")
    results = json.loads((out / "results.json").read_text())
    rows = {}
    for table in results["table_i"] + results["table_ii"]:
        for row in table["rows"]:
            if row["method"] == RESULT_NAMES[method] and row["ours"] is not None:
                rows[table["scenario"]] = row["ours"]
    missing = [s for s in SCENARIOS if s not in rows]
    if missing:
        raise SystemExit(f"select: {out / 'results.json'} has no {RESULT_NAMES[method]} row for {missing}")
    return rows


def plot(rows: list[dict], best: dict, png: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    x = [r["env_steps"] / 1e6 for r in rows]
    for scenario in SCENARIOS:
        ax.plot(x, [r[f"{scenario}_sr_pct"] for r in rows], marker=".", label=scenario)
    ax.axvline(best["env_steps"] / 1e6, color="grey", ls="--", label=f"selected (epoch {best['epoch']})")
    ax.set_xlabel("environment steps (M)")
    ax.set_ylabel("validation SR %")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path, help="run directory with snapshots/policy_e*.pkl")
    ap.add_argument("--method", choices=sorted(MODEL_FLAGS), default="asyncshield")
    ap.add_argument("--episodes", type=int, default=300, help="validation episodes per profile")
    ap.add_argument("--sim", type=Path, default=default_sim(), help="release asyncshield-sim binary")
    args = ap.parse_args(argv)
    snapshots = sorted((args.run / "snapshots").glob("policy_e*.pkl"))
    if not snapshots:
        raise SystemExit(f"select: no snapshots in {args.run / 'snapshots'} (train with run.snapshot_every_epochs)")
    if not args.sim.is_file():
        raise SystemExit(f"select: no simulator at {args.sim}: cargo build --release -p asyncshield-sim")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, path in enumerate(snapshots):
            bundle = checkpoint.load(path)
            onnx = Path(tmp) / "policy.onnx"
            export_onnx(bundle, onnx)
            result = validate(args.sim, onnx, args.method, args.episodes, Path(tmp) / "eval")
            row = {"snapshot": path.name, "epoch": int(path.stem.split("_e")[1]), "env_steps": bundle["env_steps"]}
            for scenario in SCENARIOS:
                row[f"{scenario}_sr_pct"] = result[scenario]["success_rate_pct"]
                row[f"{scenario}_rer_pct"] = result[scenario]["rer_pct"]
                row[f"{scenario}_cost"] = result[scenario]["mean_episode_cost"]
            row["mean_sr_pct"] = sum(row[f"{s}_sr_pct"] for s in SCENARIOS) / len(SCENARIOS)
            rows.append(row)
            print(f"[{i + 1}/{len(snapshots)}] {path.name}: " + " / ".join(f"{row[f'{s}_sr_pct']:.1f}" for s in SCENARIOS)
                  + " % SR", file=sys.stderr, flush=True)
    with open(args.run / "validation.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    # Highest mean SR; among equals the earliest snapshot.
    best = max(rows, key=lambda r: (r["mean_sr_pct"], -r["epoch"]))
    (args.run / "selected.pkl").write_bytes((args.run / "snapshots" / best["snapshot"]).read_bytes())
    plot(rows, best, args.run / "validation_curve.png", f"{args.run.name}: validation SR ({args.method})")
    print(json.dumps({"selected": best["snapshot"], **{k: best[k] for k in best if k != "snapshot"}}))


if __name__ == "__main__":
    main()
