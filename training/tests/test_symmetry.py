"""Mirror symmetry: the mirror is a signed permutation of the v2 observation, the mirror-symmetric normaliser
commutes with it bit for bit, and the mirror-symmetric actor (trainer and exported graph alike) steers a
mirrored observation exactly as the mirror image of the original: on a symmetric observation its correction
has no lateral part. That the LiDAR bins mirror as k -> 143 - k is pinned on the Rust side
(`observation::tests::binning_commutes_with_reflection`)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from standin_env import StandInVecEnv
from test_export import CONFIG, export_matching_the_trainer, observations, trained_bundle

from asyncshield_train.config import load_config
from asyncshield_train.export import onnxruntime_subgoal
from asyncshield_train.networks import (
    ACTION_MIRROR_SIGNS,
    OBS_DIM,
    OBS_MIRROR_INDEX,
    actor_mean,
    init_actor,
    mirror_obs,
)
from asyncshield_train.normalizer import RunningNormalizer
from asyncshield_train.train import Trainer


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    """A briefly trained mirror-symmetric policy, its output layer enlarged to exercise the squash."""
    return trained_bundle(tmp_path_factory.mktemp("run"), "model.mirror_symmetric=true")


def symmetric_observation() -> np.ndarray:
    """A straight intent along +x in a world that is its own mirror image, the robot at rest."""
    obs = observations(2)[1]
    obs[:10] = np.ravel([[0.2 * (i + 1), 0.0] for i in range(5)])
    bins = obs[10:154]
    obs[10:154] = np.minimum(bins, bins[::-1])
    obs[154:159] = [0.5, 0.0, 0.0, 1.0, 0.0]
    return obs


def test_mirror_is_a_signed_involutive_permutation():
    assert sorted(OBS_MIRROR_INDEX.tolist()) == list(range(OBS_DIM))
    x = observations(16)
    np.testing.assert_array_equal(mirror_obs(mirror_obs(x)), x)
    # Look-ahead x stays, y flips; bin 0 (heading -π) swaps with bin 143, bin 72 (heading 0+) with bin 71.
    m = mirror_obs(x)
    np.testing.assert_array_equal(m[:, 0:10:2], x[:, 0:10:2])
    np.testing.assert_array_equal(m[:, 1:10:2], -x[:, 1:10:2])
    np.testing.assert_array_equal(m[:, [10, 153, 82, 81]], x[:, [153, 10, 81, 82]])
    np.testing.assert_array_equal(m[:, 154:], x[:, 154:] * np.array([1, -1, -1, 1, -1, 1], np.float32))
    np.testing.assert_array_equal(mirror_obs(symmetric_observation()), symmetric_observation())


def test_mirror_symmetric_normaliser_commutes_with_the_mirror():
    rng = np.random.default_rng(3)
    norm = RunningNormalizer(OBS_DIM, clip=5.0, mirror_symmetric=True)
    for _ in range(3):
        norm.update(observations(64) * rng.uniform(0.5, 2.0) + rng.normal(0.0, 0.3, OBS_DIM).astype(np.float32))
    x = observations(64) * 3.0
    np.testing.assert_array_equal(norm.normalize(mirror_obs(x)), mirror_obs(norm.normalize(x)))
    plain = RunningNormalizer(OBS_DIM, clip=5.0)
    plain.update(observations(64) + 1.0)
    assert not np.array_equal(plain.normalize(mirror_obs(x)), mirror_obs(plain.normalize(x)))
    restored = RunningNormalizer.from_state_dict(norm.state_dict())
    assert restored.mirror_symmetric


def test_mirror_symmetric_actor_is_equivariant():
    actor = init_actor(jax.random.PRNGKey(0), OBS_DIM, 2, [64, 64], -1.0)
    # Bigger output weights than the init's 0.01 scale, so the check is not one of near-zero numbers.
    actor["mlp"][-1]["w"] = actor["mlp"][-1]["w"] * 100.0
    z = jnp.asarray(observations(32) / 3.0)
    mean = np.asarray(actor_mean(actor, z, "tanh", True))
    mirrored = np.asarray(actor_mean(actor, mirror_obs(z), "tanh", True))
    np.testing.assert_allclose(mirrored, mean * ACTION_MIRROR_SIGNS, atol=1e-6)
    assert np.abs(mean[:, 1]).max() > 0.1, "lateral outputs too small for the check to mean anything"
    plain = np.asarray(actor_mean(actor, z, "tanh", False))
    assert np.abs(np.asarray(actor_mean(actor, mirror_obs(z), "tanh", False)) - plain * ACTION_MIRROR_SIGNS).max() > 0.1
    sym = np.asarray(actor_mean(actor, jnp.asarray(symmetric_observation()[None] / 3.0), "tanh", True))
    assert sym[0, 1] == 0.0 and sym[0, 0] != 0.0


@pytest.mark.parametrize("mirror_symmetric", [True, False])
def test_exported_graph_is_the_trainers_actor(bundle, tmp_path, mirror_symmetric):
    path = export_matching_the_trainer(dict(bundle, mirror_symmetric=mirror_symmetric), tmp_path)
    if mirror_symmetric:
        obs = observations(64)
        got = onnxruntime_subgoal(path, np.concatenate([obs, mirror_obs(obs)]))
        np.testing.assert_allclose(got[64:], got[:64] * ACTION_MIRROR_SIGNS, atol=1e-5)
        assert onnxruntime_subgoal(path, symmetric_observation()[None])[0, 1] == 0.0


def test_trainer_writes_a_mirror_symmetric_bundle(bundle):
    assert bundle["mirror_symmetric"] is True
    mean, std = np.asarray(bundle["obs_mean"]), np.asarray(bundle["obs_std"])
    np.testing.assert_array_equal(mirror_obs(mean), mean)
    np.testing.assert_array_equal(std[OBS_MIRROR_INDEX], std)


def test_a_mirror_symmetric_trainer_refuses_another_layout_of_the_same_size(tmp_path):
    """The mirror permutes by position, so a 160-float contract with 72 bins would be mirrored wrongly:
    the layout in the env's metadata is checked, not only the observation's size."""
    cfg = load_config(CONFIG, ["run.num_envs=2", "model.mirror_symmetric=true"])

    class Bins72(StandInVecEnv):
        metadata = dict(StandInVecEnv.metadata, **{"asyncshield.lidar_bins": "72"})

    with pytest.raises(ValueError, match="lidar_bins.: .72"):
        Trainer(cfg, tmp_path, env_factory=lambda c: Bins72(c.run.num_envs), tensorboard=False)
