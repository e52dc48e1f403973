"""A tiny numpy point-robot world with the 160-float observation layout (v2), used ONLY to test the trainer's
mechanics (that PPO-Lagrangian updates parameters and λ, checkpoints resume, export matches). It is never a
training target: the shipped models train on the Rust simulator (`asyncshield_env`).
"""

from __future__ import annotations

import numpy as np

OBS_DIM, ACT_DIM, BINS = 160, 2, 144


class StandInVecEnv:
    obs_dim, act_dim, subgoal_max_m = OBS_DIM, ACT_DIM, 1.0
    metadata = {"asyncshield.obs_version": "2", "asyncshield.lidar_bins": "144",
                "asyncshield.lidar_max_range_m": "5.0", "asyncshield.waypoints": "5",
                "asyncshield.waypoint_spacing_m": "0.2", "asyncshield.subgoal_max_m": "1.0",
                "asyncshield.trained_radius_m": "0.2"}

    def __init__(self, num_envs: int, horizon: int = 40):
        self.num_envs, self.horizon = num_envs, horizon
        self._angles = -np.pi + (np.arange(BINS) + 0.5) * 2 * np.pi / BINS

    def reset(self, seed: int) -> np.ndarray:
        self._rng = np.random.default_rng(seed)
        self.pos = np.zeros((self.num_envs, 2))
        self.goal = np.zeros((self.num_envs, 2))
        self.obstacle = np.zeros((self.num_envs, 2))
        self.t = np.zeros(self.num_envs, int)
        self.ret = np.zeros(self.num_envs)
        self.cst = np.zeros(self.num_envs)
        for i in range(self.num_envs):
            self._reset_one(i)
        return self._obs()

    def _reset_one(self, i: int) -> None:
        self.pos[i] = 0.0
        self.goal[i] = self._rng.uniform(-3, 3, 2)
        self.obstacle[i] = self.goal[i] * self._rng.uniform(0.3, 0.7) + self._rng.normal(0, 0.3, 2)
        self.t[i], self.ret[i], self.cst[i] = 0, 0.0, 0.0

    def _obs(self) -> np.ndarray:
        to_goal = self.goal - self.pos
        dist = np.linalg.norm(to_goal, axis=1, keepdims=True) + 1e-9
        unit = to_goal / dist
        steps = 0.2 * np.arange(1, 6)[None, :, None]
        wps = (unit[:, None, :] * np.minimum(steps, dist[:, None, :])).reshape(self.num_envs, 10)
        rel = self.obstacle - self.pos
        bearing = np.arctan2(rel[:, 1], rel[:, 0])
        clearance = np.linalg.norm(rel, axis=1) - 0.5
        diff = np.abs((self._angles[None] - bearing[:, None] + np.pi) % (2 * np.pi) - np.pi)
        lidar = np.where(diff < 0.3, np.clip(clearance, 0, 5)[:, None], 5.0)
        motion = np.zeros((self.num_envs, 6))  # twist, previous sub-goal, intent age: not modelled here
        return np.concatenate([wps, lidar, motion], axis=1).astype(np.float32)

    # A2C2 mode: features = lidar 144, velocity 3, waypoints 10, base sub-goal 2, time-in-chunk 2, chunk age 1
    # (162), like the simulator's; the "expert" heads for the goal, the "base" is that direction rotated by a
    # stale 0.5 rad. A third of the worlds have no label, and their expert slot says "stop" (0, 0): a trainer
    # that learnt from them would be pulled off the expert.
    a2c2_feature_dim = 162
    a2c2_metadata = {"asyncshield.a2c2.feature_dim": "162"}

    def a2c2_state(self):
        obs = self._obs()
        expert = obs[:, 0:2] / (np.linalg.norm(obs[:, 0:2], axis=1, keepdims=True) + 1e-9)
        c, s = np.cos(0.5), np.sin(0.5)
        base = np.stack([c * expert[:, 0] - s * expert[:, 1], s * expert[:, 0] + c * expert[:, 1]], axis=1)
        k = 2 * np.pi * (self.t % 7) / 7
        feats = np.concatenate([obs[:, 10 : 10 + BINS], np.zeros((self.num_envs, 3)), obs[:, :10], base,
                                np.stack([np.sin(k), np.cos(k), 0.05 * self.t], axis=1)], axis=1)
        has_base = np.ones(self.num_envs, bool)
        has_label = (np.arange(self.num_envs) + self.t) % 3 != 0
        expert = np.where(has_label[:, None], expert, 0.0)
        return (feats.astype(np.float32), base.astype(np.float32), expert.astype(np.float32), has_base,
                has_label)

    # Privileged critic state (model.privileged_critic): what the observation does not show, the goal and the
    # obstacle relative to the robot.
    privileged_dim = 4

    def privileged(self) -> np.ndarray:
        return np.concatenate([self.goal - self.pos, self.obstacle - self.pos], axis=1).astype(np.float32)

    def step(self, actions: np.ndarray):
        actions = np.clip(np.asarray(actions, np.float64), -1, 1)
        before = np.linalg.norm(self.goal - self.pos, axis=1)
        self.pos += 0.1 * actions
        after = np.linalg.norm(self.goal - self.pos, axis=1)
        clearance = np.linalg.norm(self.obstacle - self.pos, axis=1) - 0.5
        reward = (before - after).astype(np.float32)
        cost = ((clearance < 0.3) + 2.0 * np.maximum(0, 0.3 - clearance)).astype(np.float32)
        self.t += 1
        self.ret += reward
        self.cst += cost
        success = after < 0.2
        terminated = success | (clearance < 0)
        truncated = ~terminated & (self.t >= self.horizon)
        done = terminated | truncated
        final_obs = self._obs()
        info = {"final_obs": final_obs, "final_privileged": self.privileged(), "episode_done": done, "episode_return": self.ret.copy(),
                "episode_cost": self.cst.copy(), "episode_length": self.t.copy(), "success": success,
                "collision": clearance < 0}
        for i in np.flatnonzero(done):
            self._reset_one(i)
        info["privileged"] = self.privileged()
        return self._obs(), reward, cost, terminated, truncated, info
