"""Python face of the Rust simulator: the vectorised env the trainer uses and a Gymnasium single env.

`asyncshield_env.VecEnv` (crates/py) steps N worlds in one call with numpy in and out and auto-resets
(Safety-Gymnasium convention: `obs, reward, cost, terminated, truncated, info`; on the step an episode ends,
`obs` already starts the next episode and `info["final_obs"]` holds the last one).

`AsyncShield/Nav-v0` is one world behind the standard Gymnasium 5-tuple, with the cost in `info["cost"]` (the
way Safety-Gymnasium's Gymnasium adapter reports it), and no auto-reset: call `reset()` after an episode ends.
"""

from __future__ import annotations

from typing import Any, Protocol

import gymnasium as gym
import numpy as np


class VecEnvProtocol(Protocol):
    """What the trainer needs from a vectorised env (the Rust `asyncshield_env.VecEnv` implements it)."""

    num_envs: int
    obs_dim: int
    act_dim: int
    subgoal_max_m: float
    metadata: dict[str, str]

    def reset(self, seed: int) -> np.ndarray: ...

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]: ...


def make_vec_env(scenario: str, num_envs: int, **kwargs: Any) -> VecEnvProtocol:
    """N worlds of `scenario` (a preset name such as `paper-train`, or a TOML path)."""
    import asyncshield_env

    return asyncshield_env.VecEnv(scenario, num_envs, **kwargs)


class AsyncShieldNavEnv(gym.Env):
    """One simulated world; action = sub-goal (dx, dy) in metres, observation = the 160-float contract (v2)."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: str = "paper-train"):
        self._vec = make_vec_env(scenario, 1)
        self.contract = dict(self._vec.metadata)
        # The simulator clips the sub-goal by norm; the box is the smallest one around that disc.
        lim = np.float32(self._vec.subgoal_max_m)
        self.action_space = gym.spaces.Box(-lim, lim, shape=(self._vec.act_dim,), dtype=np.float32)
        # Look-ahead points are unbounded metres, LiDAR bins are clipped to [0, r_max], then the motion state:
        # twist and previous sub-goal unbounded, the intent's age in [0, INTENT_AGE_MAX_S = 5] s.
        waypoint_floats = 2 * int(self.contract["asyncshield.waypoints"])
        bins = int(self.contract["asyncshield.lidar_bins"])
        r_max = np.float32(self.contract["asyncshield.lidar_max_range_m"])
        motion = self._vec.obs_dim - waypoint_floats - bins
        unbounded = np.full(waypoint_floats, np.inf)
        low = np.concatenate([-unbounded, np.zeros(bins), np.full(motion - 1, -np.inf), [0.0]])
        high = np.concatenate([unbounded, np.full(bins, r_max), np.full(motion - 1, np.inf), [5.0]])
        self.observation_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = int(self.np_random.integers(0, 2**63 - 1))
        obs = self._vec.reset(episode_seed)
        return obs[0], {}

    def step(self, action):
        action = np.asarray(action, np.float32).reshape(1, -1)
        obs, reward, cost, terminated, truncated, info = self._vec.step(action)
        done = bool(terminated[0] or truncated[0])
        out_obs = info["final_obs"][0] if done else obs[0]
        step_info = {"cost": float(cost[0])}
        for key in ("success", "collision", "clearance_m"):
            if key in info:
                step_info[key] = info[key][0].item()
        return out_obs, float(reward[0]), bool(terminated[0]), bool(truncated[0]), step_info


def register() -> None:
    if "AsyncShield/Nav-v0" not in gym.registry:
        gym.register(id="AsyncShield/Nav-v0", entry_point=AsyncShieldNavEnv)


register()
