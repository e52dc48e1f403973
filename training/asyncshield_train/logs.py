"""Run logging: one CSV row and one TensorBoard scalar set per epoch, and the learning-curve figure.

The CSV is the source of truth (the figure is drawn from it), so a resumed run appends to the same file and
its curve covers the whole run.
"""

from __future__ import annotations

import csv
from pathlib import Path

COLUMNS = [
    "epoch", "env_steps", "wall_s", "steps_per_s", "episodes", "ep_return", "ep_cost", "ep_length",
    "success_rate", "collision_rate", "lambda", "cost_limit", "actor_lr", "std", "kl", "update_passes",
    "loss_actor", "loss_reward_critic", "loss_cost_critic", "rollout_s", "update_s",
]


class RunLog:
    def __init__(self, run_dir: Path, tensorboard: bool = True):
        self.csv_path = run_dir / "progress.csv"
        new = not self.csv_path.exists()
        self._file = open(self.csv_path, "a", newline="")
        self._csv = csv.DictWriter(self._file, fieldnames=COLUMNS)
        if new:
            self._csv.writeheader()
        self._tb = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self._tb = SummaryWriter(str(run_dir / "tb"))

    def write(self, row: dict) -> None:
        self._csv.writerow({k: row.get(k, "") for k in COLUMNS})
        self._file.flush()
        if self._tb is not None:
            for k, v in row.items():
                if k not in ("epoch", "env_steps") and isinstance(v, (int, float)):
                    self._tb.add_scalar(k, v, row["env_steps"])
            self._tb.flush()

    def close(self) -> None:
        self._file.close()
        if self._tb is not None:
            self._tb.close()


def read_csv(path: Path) -> dict[str, list[float]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out: dict[str, list[float]] = {k: [] for k in COLUMNS}
    for row in rows:
        for k in COLUMNS:
            out[k].append(float(row[k]) if row.get(k) not in (None, "") else float("nan"))
    return out


def plot_learning_curves(csv_path: Path, png_path: Path, title: str) -> None:
    """Return, episode cost against the limit d, λ, and success/collision rates over environment steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = read_csv(csv_path)
    x = [s / 1e6 for s in d["env_steps"]]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    axes[0, 0].plot(x, d["ep_return"])
    axes[0, 0].set_ylabel("episode return")
    axes[0, 1].plot(x, d["ep_cost"], label="J_c (last 100 episodes)")
    axes[0, 1].plot(x, d["cost_limit"], "--", label="limit d")
    axes[0, 1].set_ylabel("episode cost")
    axes[0, 1].legend()
    axes[1, 0].plot(x, d["lambda"])
    axes[1, 0].set_ylabel("λ")
    axes[1, 1].plot(x, [100 * v for v in d["success_rate"]], label="success")
    axes[1, 1].plot(x, [100 * v for v in d["collision_rate"]], label="collision")
    axes[1, 1].set_ylabel("% of last 100 episodes")
    axes[1, 1].legend()
    for ax in axes[1]:
        ax.set_xlabel("environment steps (M)")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)
