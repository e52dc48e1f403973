"""Running observation normalisation (parallel Welford), clipped, saved with the policy.

The exported ONNX graph applies exactly `clip((obs - mean) / std, ±clip)` with the `mean` and `std` arrays
this class holds, so the deployed model sees what the trainer saw.
"""

from __future__ import annotations

import numpy as np

EPS = 1e-8


class RunningNormalizer:
    def __init__(self, dim: int, clip: float):
        self.mean = np.zeros(dim, np.float64)
        self.var = np.ones(dim, np.float64)
        self.count = EPS
        self.clip = clip

    def update(self, batch: np.ndarray) -> None:
        batch = np.asarray(batch, np.float64).reshape(-1, self.mean.shape[0])
        b_mean, b_var, b_count = batch.mean(0), batch.var(0), batch.shape[0]
        delta = b_mean - self.mean
        total = self.count + b_count
        self.mean = self.mean + delta * b_count / total
        m2 = self.var * self.count + b_var * b_count + delta**2 * self.count * b_count / total
        self.var = m2 / total
        self.count = total

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.var + EPS).astype(np.float32)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        out = (np.asarray(obs, np.float32) - self.mean.astype(np.float32)) / self.std
        return np.clip(out, -self.clip, self.clip)

    def state_dict(self) -> dict:
        return {"mean": self.mean, "var": self.var, "count": self.count, "clip": self.clip}

    @classmethod
    def from_state_dict(cls, state: dict) -> "RunningNormalizer":
        norm = cls(len(state["mean"]), float(state["clip"]))
        norm.mean, norm.var, norm.count = np.array(state["mean"]), np.array(state["var"]), float(state["count"])
        return norm
