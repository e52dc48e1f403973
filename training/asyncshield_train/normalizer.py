"""Running observation normalisation (parallel Welford), clipped, saved with the policy.

The exported ONNX graph applies exactly `clip((obs - mean) / std, ±clip)` with the `mean` and `std` arrays
this class holds, so the deployed model sees what the trainer saw. A mirror-symmetric normaliser keeps the
statistics of the observations together with their mirror images (`networks.mirror_obs`), so that
`normalize(mirror_obs(x)) == mirror_obs(normalize(x))` bit for bit, as a mirror-symmetric actor needs.
"""

from __future__ import annotations

import numpy as np

from .networks import OBS_MIRROR_INDEX, mirror_obs

EPS = 1e-8


class RunningNormalizer:
    def __init__(self, dim: int, clip: float, mirror_symmetric: bool = False):
        self.mean = np.zeros(dim, np.float64)
        self.var = np.ones(dim, np.float64)
        self.count = EPS
        self.clip = clip
        self.mirror_symmetric = mirror_symmetric

    def update(self, batch: np.ndarray) -> None:
        batch = np.asarray(batch, np.float64).reshape(-1, self.mean.shape[0])
        b_mean, b_var, b_count = batch.mean(0), batch.var(0), batch.shape[0]
        delta = b_mean - self.mean
        total = self.count + b_count
        self.mean = self.mean + delta * b_count / total
        m2 = self.var * self.count + b_var * b_count + delta**2 * self.count * b_count / total
        self.var = m2 / total
        self.count = total
        if self.mirror_symmetric:
            self._symmetrize()

    def _symmetrize(self) -> None:
        """Mean and variance of the equal mixture of the data and its mirror image. Exactly symmetric: the
        mirror pairs' sums commute and a negated component's mean is `(m + −m) / 2 = 0`."""
        mirrored_mean = mirror_obs(self.mean)
        mixture_mean = 0.5 * (self.mean + mirrored_mean)
        self.var = 0.5 * (self.var + self.var[OBS_MIRROR_INDEX]) + (0.5 * (self.mean - mirrored_mean)) ** 2
        self.mean = mixture_mean

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.var + EPS).astype(np.float32)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        out = (np.asarray(obs, np.float32) - self.mean.astype(np.float32)) / self.std
        return np.clip(out, -self.clip, self.clip)

    def state_dict(self) -> dict:
        return {
            "mean": self.mean,
            "var": self.var,
            "count": self.count,
            "clip": self.clip,
            "mirror_symmetric": self.mirror_symmetric,
        }

    @classmethod
    def from_state_dict(cls, state: dict) -> "RunningNormalizer":
        norm = cls(len(state["mean"]), float(state["clip"]), bool(state.get("mirror_symmetric", False)))
        norm.mean, norm.var, norm.count = np.array(state["mean"]), np.array(state["var"]), float(state["count"])
        return norm
