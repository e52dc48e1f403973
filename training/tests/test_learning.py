"""The trainer must learn, not just move parameters: from scratch (no residual on the intent, so the untrained
policy's near-zero sub-goals go nowhere), PPO-Lagrangian on the real simulator has to learn to drive to the
intent in an open field. A flipped surrogate sign, or a policy advantage that drops or inverts the reward
advantage, keeps the success rate at the untrained policy's level and fails this test. Then the cost limit is
put below any reachable episode cost, so λ must climb on every epoch: a λ update that is skipped, or whose sign
is flipped, fails it too.
"""

from pathlib import Path

import numpy as np
import pytest

from asyncshield_train.config import load_config
from asyncshield_train.ppo_lag import Lagrange
from asyncshield_train.train import Trainer

asyncshield_env = pytest.importorskip("asyncshield_env")

OPEN_FIELD = Path(__file__).parent / "scenarios" / "open-field.toml"
# Untrained: 0–2 % over the first three epochs. From scratch this task is learned or not by the seed and the
# CPU's floating point: at 600 k steps seeds 0–3 ended at 0.86–1.00 on the machine of 2026-12-24 and seed 0 at
# 0.57 on that of 2026-12-25; at 1 M steps seeds 0 / 1 / 2 end at 0.99 / 0.02 / 0.96 there. So the test trains
# 1 M steps and passes if either of two seeds learns: a broken optimiser learns on neither.
SEEDS = (0, 1)
MIN_FINAL_SUCCESS_RATE = 0.6
MAX_UNTRAINED_SUCCESS_RATE = 0.1


def trained(tmp_path: Path, seed: int) -> tuple[Trainer, float, float]:
    """A from-scratch run on the open field; returns the trainer and its untrained and final success rates."""
    cfg = load_config(
        Path(__file__).parents[1] / "configs" / "ppo_lag.toml",
        [
            f"env.scenario={OPEN_FIELD}",
            "env.threads=2",
            "model.residual_on_lookahead=false",
            "model.init_log_std=-0.5",
            # From scratch the actor needs a faster step than the residual recipe's 3e-4 to learn this
            # within the test's budget (measured for seeds 0 and 1 over 600 k steps: 0.86 / 1.00 at 2e-3;
            # over 800 k steps at 1e-3: 0.99 / 0.51).
            "ppo.actor_lr=2e-3",
            # The optimiser is under test, not the shipped recipe's knobs: with its mirror-symmetric actor and
            # gamma 0.995 from scratch, seeds 0-3 end at 1.00 / 0.08 / 0.99 / 1.00 in 600 k steps; with these
            # two values at 0.86 / 1.00 / 1.00 / 0.94.
            "model.mirror_symmetric=false",
            "ppo.gamma=0.99",
            "ppo.min_std=0.0",  # measured as above, before the recipe's std floor
            "run.total_steps=1000000",
            "run.steps_per_epoch=4096",
            "run.max_wall_s=0.0",
            f"run.seed={seed}",
        ],
    )
    trainer = Trainer(cfg, tmp_path / f"seed{seed}", tensorboard=False)
    for _ in range(3):  # 768 steps per world: every world has finished at least one 600-step episode
        trainer.train_epoch()
    untrained = trainer.mean_episode("success")
    trainer.run(progress=False)
    return trainer, untrained, trainer.mean_episode("success")


def test_ppo_lagrangian_learns_to_drive_to_the_intent(tmp_path):
    outcomes = []
    for seed in SEEDS:
        trainer, untrained, final = trained(tmp_path, seed)
        assert untrained <= MAX_UNTRAINED_SUCCESS_RATE, f"seed {seed}: untrained policy already succeeds: {untrained:.2f}"
        outcomes.append(f"seed {seed}: {untrained:.2f} -> {final:.2f} after {trainer.env_steps} steps")
        if final >= MIN_FINAL_SUCCESS_RATE:
            break
    assert final >= MIN_FINAL_SUCCESS_RATE, f"success rate below {MIN_FINAL_SUCCESS_RATE}: {'; '.join(outcomes)}"
    assert np.isfinite(trainer.mean_episode("return"))
    # An open field costs next to nothing, so with d below zero the constraint is violated on every epoch and
    # a fresh multiplier (no Adam momentum from the epochs where J_c was far below d) must rise by about
    # lambda_lr each time.
    cfg = trainer.cfg
    trainer.lagrange = Lagrange(-1.0, cfg.lagrange.multiplier_init, cfg.lagrange.lambda_lr, enabled=True)
    before = trainer.lagrange.value
    for _ in range(3):
        trainer.train_epoch()
    assert trainer.lagrange.value > before + 2 * cfg.lagrange.lambda_lr, f"λ {before} -> {trainer.lagrange.value}"
