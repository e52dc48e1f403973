"""The Rust simulator as seen from Python: `asyncshield_env.VecEnv` (batched, auto-reset, Safety-Gymnasium
step convention) and the Gymnasium-registered `AsyncShield/Nav-v0`."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import asyncshield_env
from asyncshield_train import envs  # noqa: F401  (registers AsyncShield/Nav-v0)

SCENARIO = "paper-train"
N = 4


def rollout(env, seed: int, steps: int):
    """Fixed pseudo-random actions; returns every output stacked over time."""
    rng = np.random.default_rng(123)
    obs0 = env.reset(seed)
    out = {"obs0": obs0, "obs": [], "reward": [], "cost": [], "terminated": [], "truncated": [], "final_obs": []}
    for _ in range(steps):
        a = rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32)
        obs, r, c, term, trunc, info = env.step(a)
        for k, v in (("obs", obs), ("reward", r), ("cost", c), ("terminated", term), ("truncated", trunc),
                     ("final_obs", info["final_obs"])):
            out[k].append(v)
    return {k: np.asarray(v) for k, v in out.items()}


def test_presets_include_the_training_scenario():
    assert SCENARIO in asyncshield_env.preset_names()
    with pytest.raises(ValueError, match="no-such-scenario"):
        asyncshield_env.VecEnv("no-such-scenario", 1)


def test_the_any_heading_training_world_changes_only_the_start_heading():
    """training/scenarios/paper-train-any-heading.toml loads, and on the same seeds its robots start in the
    same places but (mostly) facing elsewhere, which turns their first scans."""
    from pathlib import Path

    path = Path(__file__).parents[1] / "scenarios" / "paper-train-any-heading.toml"
    wide = asyncshield_env.VecEnv(str(path), 16, 1).reset(5)
    base = asyncshield_env.VecEnv(SCENARIO, 16, 1).reset(5)
    bins = slice(10, 154)
    turned = [not np.array_equal(w[bins], b[bins]) for w, b in zip(wide, base)]
    assert sum(turned) >= 12, turned
    # Rotating the robot on the spot permutes what it sees: the nearest return is the same distance.
    np.testing.assert_allclose(wide[:, bins].min(axis=1), base[:, bins].min(axis=1), atol=0.2)


def test_shapes_dtypes_and_step_convention():
    env = asyncshield_env.VecEnv(SCENARIO, N)
    assert (env.num_envs, env.obs_dim, env.act_dim) == (N, 160, 2)
    obs = env.reset(0)
    assert obs.shape == (N, 160) and obs.dtype == np.float32
    obs, r, c, term, trunc, info = env.step(np.zeros((N, 2), np.float32))
    assert obs.shape == (N, 160) and obs.dtype == np.float32
    assert r.shape == c.shape == (N,) and r.dtype == c.dtype == np.float32
    assert term.dtype == trunc.dtype == np.bool_ and term.shape == (N,)
    assert info["final_obs"].shape == (N, 160)
    assert np.isfinite(obs).all() and (c >= 0).all()
    lidar = obs[:, 10:154]
    assert (lidar >= 0).all() and (lidar <= float(env.metadata["asyncshield.lidar_max_range_m"]) + 1e-6).all()
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((N + 1, 2), np.float32))


def test_same_seed_same_trajectory_other_seed_differs():
    a = rollout(asyncshield_env.VecEnv(SCENARIO, N), 7, 60)
    b = rollout(asyncshield_env.VecEnv(SCENARIO, N), 7, 60)
    c = rollout(asyncshield_env.VecEnv(SCENARIO, N), 8, 60)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert not np.array_equal(a["obs"], c["obs"])


def test_auto_reset_starts_the_next_episode_on_the_same_step():
    env = asyncshield_env.VecEnv(SCENARIO, N)
    env.reset(3)
    ended = 0
    for _ in range(5000):
        # Drive straight ahead at the sub-goal bound: episodes end by collision, success or time-out.
        obs, _, _, term, trunc, info = env.step(np.tile([[env.subgoal_max_m, 0.0]], (N, 1)).astype(np.float32))
        done = term | trunc
        np.testing.assert_array_equal(done, info["episode_done"])
        for i in np.flatnonzero(done):
            assert not np.array_equal(obs[i], info["final_obs"][i]), "obs must already be the next episode's"
            assert info["episode_length"][i] > 0
            ended += 1
        if ended >= 3:
            break
    assert ended >= 3


def test_gymnasium_env_passes_check_env():
    env = gym.make("AsyncShield/Nav-v0").unwrapped
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert "cost" in info and isinstance(reward, float)


def test_privileged_state_follows_the_step_convention():
    plain = asyncshield_env.VecEnv(SCENARIO, N)
    plain.reset(3)
    assert "privileged" not in plain.step(np.zeros((N, 2), np.float32))[5]  # not computed unless asked for
    env = asyncshield_env.VecEnv(SCENARIO, N, privileged=True)
    env.reset(3)
    first = env.privileged()
    assert first.shape == (N, env.privileged_dim) and first.dtype == np.float32
    np.testing.assert_array_equal(first[:, 2], 1.0)  # the whole step budget is left
    for _ in range(2000):
        _, _, _, term, trunc, info = env.step(np.tile([[env.subgoal_max_m, 0.0]], (N, 1)).astype(np.float32))
        done = term | trunc
        # Where an episode ended, "privileged" already describes the next one and "final_privileged" the last.
        np.testing.assert_array_equal(info["privileged"][done, 2], 1.0)
        assert (info["final_privileged"][done, 2] < 1.0).all()
        np.testing.assert_array_equal(info["privileged"][~done], info["final_privileged"][~done])
        if done.any():
            return
    pytest.fail("no episode ended")


def test_the_governor_option_brakes_blind_drives():
    def collisions(governor: bool) -> int:
        env = asyncshield_env.VecEnv(SCENARIO, N, governor=governor)
        env.reset(11)
        crashed = finished = 0
        while finished < 12:
            _, _, _, _, _, info = env.step(np.tile([[env.subgoal_max_m, 0.0]], (N, 1)).astype(np.float32))
            finished += int(info["episode_done"].sum())
            crashed += int(info["collision"][info["episode_done"]].sum())
        return crashed

    blind, governed = collisions(False), collisions(True)
    assert blind >= 6 and governed * 2 <= blind, (blind, governed)
