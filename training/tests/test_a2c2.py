"""A2C2 residual-head trainer mechanics on the test-only stand-in world: DAgger collection and regression
reduce the error to the expert, and the exported head reproduces the trainer in onnxruntime."""

import numpy as np
import onnxruntime as ort
from standin_env import StandInVecEnv

from asyncshield_train.a2c2 import A2c2Config, A2c2Trainer, export_head, reference_residual


def test_head_learns_the_correction_and_exports(tmp_path):
    cfg = A2c2Config(num_envs=8, iterations=4, steps_per_iteration=2048, epochs_per_iteration=6, lr=3e-3)
    trainer = A2c2Trainer(cfg, StandInVecEnv(cfg.num_envs), tmp_path)
    log = trainer.run()
    np.testing.assert_allclose([row["beta"] for row in log], [1.0, 2 / 3, 1 / 3, 0.0])
    assert log[-1]["mse"] < 0.2 * log[0]["mse"], [row["mse"] for row in log]

    path = tmp_path / "head.onnx"
    bundle = trainer.bundle()
    export_head(bundle, path)
    env = StandInVecEnv(16)
    env.reset(5)
    feats, base, expert = env.a2c2_state()
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = np.concatenate([sess.run(["residual"], {"features": f[None]})[0] for f in feats])
    np.testing.assert_allclose(got, reference_residual(bundle, feats), atol=1e-5)
    # On worlds it never trained on, the exported head moves the stale base towards the expert.
    before = np.linalg.norm(base - expert, axis=1).mean()
    after = np.linalg.norm(base + got - expert, axis=1).mean()
    assert after < 0.5 * before, (before, after)
