"""PPO-Lagrangian mechanics on the test-only stand-in world: the pieces compute what OmniSafe's PPOLag does,
a couple of updates really move the parameters and λ, and a checkpoint resumes the exact state."""

from pathlib import Path

import jax
import numpy as np
import pytest
from standin_env import StandInVecEnv

from asyncshield_train import checkpoint
from asyncshield_train.config import ConfigError, load_config
from asyncshield_train.ppo_lag import Lagrange, act, gae, policy_advantage
from asyncshield_train.train import Trainer

CONFIG = Path(__file__).parents[1] / "configs" / "ppo_lag.toml"
TINY = ["run.num_envs=4", "run.steps_per_epoch=256", "run.total_steps=512", "ppo.update_iters=3"]


def tiny_trainer(tmp_path: Path, *overrides: str) -> Trainer:
    cfg = load_config(CONFIG, [*TINY, *overrides])
    return Trainer(cfg, tmp_path, env_factory=lambda c: StandInVecEnv(c.run.num_envs), tensorboard=False)


def leaves(tree):
    return [np.asarray(x).copy() for x in jax.tree_util.tree_leaves(tree)]


def test_shipped_config_loads_and_rejects_unknown_keys(tmp_path):
    cfg = load_config(CONFIG)
    assert cfg.lagrange.multiplier_init == 0.001 and cfg.lagrange.lambda_lr == 0.035
    assert cfg.ppo.clip_ratio == 0.2 and cfg.ppo.target_kl == 0.02 and cfg.ppo.max_grad_norm == 40.0
    with pytest.raises(ConfigError, match="ppo.clip_ration"):
        load_config(CONFIG, ["ppo.clip_ration=0.1"])
    with pytest.raises(ConfigError, match="must be an integer"):
        load_config(CONFIG, ["run.num_envs=1.5"])


def test_a_scenario_file_is_relative_to_the_config_and_an_override_to_the_working_directory():
    scenario = Path(load_config(CONFIG).env.scenario)
    assert scenario == (CONFIG.parent.parent / "scenarios" / "paper-train-any-heading.toml").resolve()
    assert scenario.is_file()
    assert load_config(CONFIG, ["env.scenario=worlds/x.toml"]).env.scenario == "worlds/x.toml"
    assert load_config(CONFIG, ["env.scenario=paper-train"]).env.scenario == "paper-train"


def test_gae_bootstraps_timeouts_but_not_terminations():
    # One world, three steps: reward 1 each; the episode times out after step 1 and terminates after step 2.
    rewards = np.ones((3, 1), np.float32)
    values = np.zeros((3, 1), np.float32)
    next_values = np.array([[0.0], [10.0], [10.0]], np.float32)  # V(final obs) = 10 at the time-out
    terminated = np.array([[0.0], [0.0], [1.0]], np.float32)
    done = np.array([[0.0], [1.0], [1.0]], np.float32)
    adv, ret = gae(rewards, values, next_values, terminated, done, gamma=0.5, lam=1.0)
    assert adv[2, 0] == pytest.approx(1.0)  # terminated: no bootstrap
    assert adv[1, 0] == pytest.approx(1.0 + 0.5 * 10.0)  # time-out: bootstrap from V(final obs)
    assert adv[0, 0] == pytest.approx(1.0 + 0.5 * adv[1, 0])  # trace continues inside the episode
    np.testing.assert_allclose(ret, adv + values)


def test_policy_advantage_mixes_the_standardised_advantages():
    rng = np.random.default_rng(0)
    a_r, a_c = rng.normal(3, 2, 1000), rng.normal(1, 400, 1000)
    out = policy_advantage(a_r, a_c, penalty=0.5)
    expected = ((a_r - a_r.mean()) / a_r.std() - 0.5 * (a_c - a_c.mean()) / a_c.std()) / 1.5
    np.testing.assert_allclose(out, expected, rtol=1e-6, atol=1e-6)


def test_lagrange_rises_above_the_limit_falls_below_and_stays_non_negative():
    lag = Lagrange(cost_limit=5.0, init=0.001, lr=0.035, enabled=True)
    lag.update(20.0)
    assert lag.value == pytest.approx(0.001 + 0.035, rel=1e-3)  # Adam's first step is lr in size
    peak = lag.value
    for _ in range(40):  # Adam's momentum first carries it up a little, then it falls to the clamp
        lag.update(0.0)
        assert lag.value >= 0.0
    assert lag.value == 0.0 and peak > 0.0
    off = Lagrange(cost_limit=5.0, init=0.001, lr=0.035, enabled=False)
    off.update(100.0)
    assert off.value == 0.0


def test_two_updates_change_every_network_and_lambda(tmp_path):
    trainer = tiny_trainer(tmp_path, "lagrange.cost_limit=0.0")
    before = leaves(trainer.params)
    trainer.run(progress=False)
    after = leaves(trainer.params)
    assert trainer.epoch == 2 and trainer.env_steps == 512
    changed = [not np.array_equal(b, a) for b, a in zip(before, after)]
    assert all(changed), f"{changed.count(False)} parameter arrays never moved"
    assert trainer.lagrange.value > 0.001  # the stand-in always costs something, and d = 0
    rows = (tmp_path / "progress.csv").read_text().strip().splitlines()
    assert len(rows) == 3 and rows[0].startswith("epoch,env_steps")


def test_a_std_floor_holds_the_policy_noise(tmp_path):
    free = tiny_trainer(tmp_path / "free", "ppo.min_std=0.0")
    free.run(progress=False)
    free_std = np.exp(np.asarray(free.params.actor["log_std"]))
    floored = tiny_trainer(tmp_path / "floor", "ppo.min_std=0.3")  # above the initial std (0.18)
    floored.run(progress=False)
    np.testing.assert_allclose(np.exp(np.asarray(floored.params.actor["log_std"])), 0.3, rtol=1e-6)
    assert np.all(np.abs(free_std - 0.3) > 0.05)  # without it the std stays near its start
    with pytest.raises(ConfigError, match="ppo.min_std"):
        load_config(CONFIG, ["ppo.min_std=-0.1"])


def test_without_safety_lambda_stays_zero(tmp_path):
    trainer = tiny_trainer(tmp_path, "lagrange.enabled=false", "lagrange.cost_limit=0.0")
    trainer.run(progress=False)
    assert trainer.lagrange.value == 0.0


def test_checkpoint_resume_restores_the_exact_state(tmp_path):
    first = tiny_trainer(tmp_path / "a", "run.total_steps=256")
    first.run(progress=False)
    path = first.save_checkpoint()
    resumed = tiny_trainer(tmp_path / "b")
    resumed.load_state_dict(checkpoint.load(path))
    for a, b in zip(leaves(first.params), leaves(resumed.params)):
        np.testing.assert_array_equal(a, b)
    assert resumed.epoch == 1 and resumed.env_steps == 256
    assert resumed.lagrange.value == first.lagrange.value
    np.testing.assert_array_equal(resumed.norm.mean, first.norm.mean)
    resumed.run(progress=False)  # continues to the configured 2 epochs
    assert resumed.epoch == 2


def test_a_privileged_critic_sees_the_ground_truth_and_the_policy_does_not(tmp_path):
    trainer = tiny_trainer(tmp_path, "model.privileged_critic=true")
    obs_dim, priv_dim = trainer.obs_dim, StandInVecEnv.privileged_dim
    assert trainer.params.actor["mlp"][0]["w"].shape[0] == obs_dim
    for critic in (trainer.params.reward_critic, trainer.params.cost_critic):
        assert critic[0]["w"].shape[0] == obs_dim + priv_dim
    before = leaves(trainer.params)
    trainer.run(progress=False)
    assert all(not np.array_equal(b, a) for b, a in zip(before, leaves(trainer.params)))
    # Another privileged state moves both values and neither the action nor its probability.
    obs_n = trainer.norm.normalize(trainer.obs)
    key = jax.random.PRNGKey(0)
    one = act(trainer.params, obs_n, trainer.critic_input(obs_n, trainer.priv), key, "tanh", True)
    other = act(trainer.params, obs_n, trainer.critic_input(obs_n, trainer.priv + 1.0), key, "tanh", True)
    np.testing.assert_array_equal(one[0], other[0])
    np.testing.assert_array_equal(one[1], other[1])
    assert not np.allclose(one[2], other[2]) and not np.allclose(one[3], other[3])
    # The deployable bundle is the actor on the observation alone.
    bundle = trainer.policy_bundle()
    assert bundle["obs_mean"].shape == (obs_dim,) and "reward_critic" not in bundle


def test_a_privileged_critic_resumes_its_normaliser(tmp_path):
    first = tiny_trainer(tmp_path / "a", "model.privileged_critic=true", "run.total_steps=256")
    first.run(progress=False)
    resumed = tiny_trainer(tmp_path / "b", "model.privileged_critic=true")
    resumed.load_state_dict(checkpoint.load(first.save_checkpoint()))
    np.testing.assert_array_equal(resumed.priv_norm.mean, first.priv_norm.mean)
    assert resumed.priv.shape == (4, StandInVecEnv.privileged_dim)


def test_a_privileged_critic_needs_an_env_with_a_privileged_state(tmp_path):
    class Plain(StandInVecEnv):
        privileged_dim = None

    cfg = load_config(CONFIG, [*TINY, "model.privileged_critic=true"])
    with pytest.raises(ValueError, match="privileged"):
        Trainer(cfg, tmp_path, env_factory=lambda c: Plain(c.run.num_envs), tensorboard=False)
