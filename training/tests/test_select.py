"""Model selection runs every snapshot through the real simulator harness on the validation seeds and keeps the
best one. The harness is the debug `asyncshield-sim` that scripts/test-all builds before pytest runs."""

import csv
import os
from pathlib import Path

from standin_env import StandInVecEnv
from test_export import CONFIG

from asyncshield_train import select
from asyncshield_train.config import load_config
from asyncshield_train.train import Trainer

SIM = Path(os.environ.get("CARGO_TARGET_DIR", Path(__file__).parents[2] / "target")) / "debug" / "asyncshield-sim"


def test_select_keeps_the_snapshot_with_the_best_validation_success_rate(tmp_path):
    assert SIM.is_file(), f"{SIM} is missing: build it with scripts/test-all (or cargo build --workspace --bins)"
    overrides = ["run.num_envs=4", "run.steps_per_epoch=256", "run.total_steps=768", "run.snapshot_every_epochs=1"]
    cfg = load_config(CONFIG, overrides)
    trainer = Trainer(cfg, tmp_path, lambda c: StandInVecEnv(c.run.num_envs), tensorboard=False)
    trainer.run(progress=False)
    snapshots = sorted((tmp_path / "snapshots").glob("policy_e*.pkl"))
    assert [p.name for p in snapshots] == ["policy_e00001.pkl", "policy_e00002.pkl", "policy_e00003.pkl"]

    select.main([str(tmp_path), "--episodes", "2", "--sim", str(SIM)])

    with open(tmp_path / "validation.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["snapshot"] for r in rows] == [p.name for p in snapshots]
    for r in rows:
        srs = [float(r[f"{s}_sr_pct"]) for s in select.SCENARIOS]
        assert all(v in (0.0, 50.0, 100.0) for v in srs), srs  # 2 episodes per profile
        assert float(r["mean_sr_pct"]) == sum(srs) / 2
    best = max(rows, key=lambda r: (float(r["mean_sr_pct"]), -int(r["epoch"])))
    assert (tmp_path / "selected.pkl").read_bytes() == (tmp_path / "snapshots" / best["snapshot"]).read_bytes()
    assert (tmp_path / "validation_curve.png").stat().st_size > 0
