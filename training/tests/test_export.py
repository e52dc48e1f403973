"""ONNX export: the graph reproduces the trainer's deterministic output (onnxruntime), carries the metadata
the core loader checks, and writes the parity fixture the Rust tract test reads."""

import json
from pathlib import Path

import numpy as np
import onnx
import pytest
from standin_env import StandInVecEnv

from asyncshield_train.config import load_config
from asyncshield_train.export import export_onnx, onnxruntime_subgoal, reference_subgoal, write_fixture
from asyncshield_train.train import Trainer

CONFIG = Path(__file__).parents[1] / "configs" / "ppo_lag.toml"
CORE_KEYS = ["asyncshield.obs_version", "asyncshield.lidar_bins", "asyncshield.lidar_max_range_m",
             "asyncshield.waypoints", "asyncshield.waypoint_spacing_m", "asyncshield.subgoal_max_m",
             "asyncshield.trained_radius_m"]


def trained_bundle(run: Path, *overrides: str) -> dict:
    """A briefly trained policy, so weights and the normaliser are far from their initial values."""
    cfg = load_config(CONFIG, ["run.num_envs=4", "run.steps_per_epoch=256", "run.total_steps=256", *overrides])
    trainer = Trainer(cfg, run, env_factory=lambda c: StandInVecEnv(c.run.num_envs), tensorboard=False)
    trainer.run(progress=False)
    b = trainer.policy_bundle()
    # Make the output layer large so the squash is exercised well away from its linear region.
    b["actor"]["mlp"][-1]["w"] = np.asarray(b["actor"]["mlp"][-1]["w"]) * 300.0
    return b


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    return trained_bundle(tmp_path_factory.mktemp("run"))


def observations(n: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    wps = rng.uniform(-1.5, 1.5, (n, 10))
    lidar = rng.uniform(0.0, 5.0, (n, 144))
    motion = np.concatenate([rng.uniform(-1.0, 1.0, (n, 5)), rng.uniform(0.0, 5.0, (n, 1))], axis=1)
    obs = np.concatenate([wps, lidar, motion], axis=1).astype(np.float32)
    obs[0, 10:] = 50.0  # beyond the normaliser's clip
    return obs


def export_matching_the_trainer(bundle: dict, tmp_path: Path) -> Path:
    """Exports `bundle` and checks onnxruntime against the trainer's own function on 64 observations."""
    path = tmp_path / "policy.onnx"
    export_onnx(bundle, path)
    obs = observations(64)
    np.testing.assert_allclose(onnxruntime_subgoal(path, obs), reference_subgoal(bundle, obs), atol=1e-5)
    return path


def test_onnxruntime_matches_the_trainer(bundle, tmp_path):
    path = tmp_path / "policy.onnx"
    export_onnx(bundle, path)
    obs = observations(256)
    expected = reference_subgoal(bundle, obs)
    got = onnxruntime_subgoal(path, obs)
    assert got.shape == (256, 2) and got.dtype == np.float32
    np.testing.assert_allclose(got, expected, atol=1e-5)
    norms = np.linalg.norm(got, axis=1)
    assert norms.max() <= bundle["subgoal_max_m"] + 1e-5
    assert norms.max() > 0.5 * bundle["subgoal_max_m"], "squash never exercised"


def test_graph_contract_and_metadata(bundle, tmp_path):
    path = tmp_path / "policy.onnx"
    export_onnx(bundle, path)
    model = onnx.load(str(path))
    (inp,), (out,) = model.graph.input, model.graph.output
    assert inp.name == "obs" and [d.dim_value for d in inp.type.tensor_type.shape.dim] == [1, 160]
    assert out.name == "subgoal" and [d.dim_value for d in out.type.tensor_type.shape.dim] == [1, 2]
    meta = {p.key: p.value for p in model.metadata_props}
    for key in CORE_KEYS:
        assert key in meta, key
    assert meta["asyncshield.obs_version"] == "2" and meta["asyncshield.lidar_bins"] == "144"
    assert float(meta["asyncshield.subgoal_max_m"]) == pytest.approx(bundle["subgoal_max_m"])


def test_the_fixture_is_what_the_exported_graph_computes(bundle, tmp_path):
    """What the Rust parity test relies on: the fixture's outputs, within its own tolerance, are what an
    independent runtime (onnxruntime) computes from the exported graph for its inputs, and they vary."""
    path, fixture = tmp_path / "policy.onnx", tmp_path / "fixture.json"
    export_onnx(bundle, path)
    write_fixture(fixture, "policy.onnx", observations(8), reference_subgoal(bundle, observations(8)))
    data = json.loads(fixture.read_text())
    inputs, outputs = np.array(data["inputs"], np.float32), np.array(data["outputs"], np.float32)
    assert inputs.shape == (8, 160) and outputs.shape == (8, 2) and 0 < data["tolerance"] <= 1e-4
    np.testing.assert_allclose(onnxruntime_subgoal(path, inputs), outputs, atol=data["tolerance"])
    assert np.ptp(outputs[:, 0]) > 1e-3, "constant outputs would make the parity check vacuous"


@pytest.mark.parametrize("residual_index", [None, 8])
def test_both_action_forms_match_the_trainer(bundle, tmp_path, residual_index):
    export_matching_the_trainer(dict(bundle, residual_index=residual_index), tmp_path)


def test_a_residual_policy_with_zero_correction_drives_to_the_last_lookahead_point(bundle, tmp_path):
    actor = {"mlp": [dict(layer) for layer in bundle["actor"]["mlp"]], "log_std": bundle["actor"]["log_std"]}
    actor["mlp"][-1] = {"w": np.zeros_like(actor["mlp"][-1]["w"]), "b": np.zeros_like(actor["mlp"][-1]["b"])}
    b = dict(bundle, actor=actor, residual_index=8)
    path = tmp_path / "policy.onnx"
    export_onnx(b, path)
    obs = observations(64)
    target = obs[:, 8:10]
    norms = np.linalg.norm(target, axis=1, keepdims=True)
    expected = target * np.minimum(1.0, b["subgoal_max_m"] / norms)  # scaled back onto the sub-goal disc
    np.testing.assert_allclose(onnxruntime_subgoal(path, obs), expected, atol=1e-5)
    assert (norms > b["subgoal_max_m"]).any() and (norms < b["subgoal_max_m"]).any(), "both branches exercised"


@pytest.mark.parametrize("model", ["asyncshield.onnx", "asyncshield-nosafety.onnx"])
def test_shipped_fixtures_are_what_the_shipped_graphs_compute(model):
    """The committed parity fixtures (tests/model_parity.rs runs them through tract) must still be what an
    independent runtime computes from the committed graphs: a model retrained without regenerating its
    fixture, or a fixture written from another checkpoint, fails here."""
    models = Path(__file__).parents[2] / "models"
    data = json.loads((models / f"{model}.fixture.json").read_text())
    assert data["model"] == model
    inputs, outputs = np.array(data["inputs"], np.float32), np.array(data["outputs"], np.float32)
    assert inputs.shape[1] == 160 and outputs.shape == (len(inputs), 2) and len(inputs) >= 8
    np.testing.assert_allclose(onnxruntime_subgoal(models / model, inputs), outputs, atol=data["tolerance"])
    assert np.ptp(outputs, axis=0).min() > 1e-3, "constant outputs would make the parity check vacuous"
