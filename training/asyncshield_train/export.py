"""ONNX export of the deterministic adapter: `obs f32[1,160]` in, `subgoal f32[1,2]` metres out.

The graph holds the whole deployed function — `squash(MLP(clip((obs − mean)/std, ±clip)))` (the MLP averaged
with its mirror image for mirror-symmetric actors; added to the observation's last look-ahead point and
clipped to the sub-goal disc for residual policies), with the radial
tanh squash of `networks.squash` and the scaling to metres — so the contract is physical units (DESIGN §4.3),
plus the `asyncshield.*` metadata the core loader checks.

    python -m asyncshield_train.export runs/full/policy.pkl models/asyncshield.onnx \
        --fixture models/asyncshield.onnx.fixture.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from . import checkpoint
from .networks import ACTION_MIRROR_SIGNS, OBS_MIRROR_INDEX, OBS_MIRROR_SIGN, SQUASH_EPS, deterministic_subgoal

OPSET = 17
IR_VERSION = 8
INPUT_NAME = "obs"
OUTPUT_NAME = "subgoal"
FIXTURE_TOLERANCE_M = 1e-5
ACTIVATION_OPS = {"tanh": "Tanh", "relu": "Relu"}


def smooth_norm_nodes(x: str, out: str) -> list:
    """`networks.smooth_norm` of `x` into `out` (needs the `ones` and `eps_sq` initialisers); Σ via MatMul."""
    return [
        helper.make_node("Mul", [x, x], [f"{out}_sq"]),
        helper.make_node("MatMul", [f"{out}_sq", "ones"], [f"{out}_sq_sum"]),
        helper.make_node("Add", [f"{out}_sq_sum", "eps_sq"], [f"{out}_sq_sum_eps"]),
        helper.make_node("Sqrt", [f"{out}_sq_sum_eps"], [out]),
    ]


def mlp_nodes(layers: list, activation: str, x: str, prefix: str) -> tuple[list, str]:
    """`networks.mlp` of `x` (weights in the `w{i}` / `b{i}` initialisers); returns the nodes and the output."""
    nodes, h = [], x
    for i in range(len(layers)):
        nodes.append(helper.make_node("MatMul", [h, f"w{i}"], [f"{prefix}mm{i}"]))
        nodes.append(helper.make_node("Add", [f"{prefix}mm{i}", f"b{i}"], [f"{prefix}z{i}"]))
        h = f"{prefix}z{i}"
        if i < len(layers) - 1:
            nodes.append(helper.make_node(ACTIVATION_OPS[activation], [h], [f"{prefix}h{i + 1}"]))
            h = f"{prefix}h{i + 1}"
    return nodes, h


def correction_radius_m(bundle: dict) -> float:
    """The residual's correction radius; bundles from before `model.correction_max_m` used the sub-goal's."""
    return bundle.get("correction_max_m") or bundle["subgoal_max_m"]


def build_model(bundle: dict) -> onnx.ModelProto:
    actor = bundle["actor"]
    layers = actor["mlp"]
    obs_dim = int(np.asarray(layers[0]["w"]).shape[0])
    act_dim = int(np.asarray(layers[-1]["w"]).shape[1])
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
    inits = [
        numpy_helper.from_array(f32(bundle["obs_mean"]).reshape(1, obs_dim), "obs_mean"),
        numpy_helper.from_array(f32(bundle["obs_std"]).reshape(1, obs_dim), "obs_std"),
        numpy_helper.from_array(np.array(-bundle["obs_clip"], np.float32), "clip_lo"),
        numpy_helper.from_array(np.array(bundle["obs_clip"], np.float32), "clip_hi"),
        numpy_helper.from_array(np.array(bundle["subgoal_max_m"], np.float32), "subgoal_max_m"),
    ]
    nodes = [
        helper.make_node("Sub", [INPUT_NAME, "obs_mean"], ["centred"]),
        helper.make_node("Div", ["centred", "obs_std"], ["scaled"]),
        helper.make_node("Clip", ["scaled", "clip_lo", "clip_hi"], ["h0"]),
    ]
    for i, layer in enumerate(layers):
        inits.append(numpy_helper.from_array(f32(layer["w"]), f"w{i}"))
        inits.append(numpy_helper.from_array(f32(layer["b"]), f"b{i}"))
    mlp, u = mlp_nodes(layers, bundle["activation"], "h0", "")
    nodes += mlp
    if bundle.get("mirror_symmetric", False):
        # networks.actor_mean: (f(z) + M f(mirror(z))) / 2, the mirror a Gather of the bins and a sign flip.
        inits += [
            numpy_helper.from_array(OBS_MIRROR_INDEX.astype(np.int64), "mirror_index"),
            numpy_helper.from_array(OBS_MIRROR_SIGN.reshape(1, obs_dim), "mirror_sign"),
            numpy_helper.from_array(ACTION_MIRROR_SIGNS.reshape(1, act_dim), "action_mirror_sign"),
            numpy_helper.from_array(np.array(0.5, np.float32), "half"),
        ]
        nodes += [
            helper.make_node("Gather", ["h0", "mirror_index"], ["h0_gathered"], axis=1),
            helper.make_node("Mul", ["h0_gathered", "mirror_sign"], ["m_h0"]),
        ]
        mirrored, m_u = mlp_nodes(layers, bundle["activation"], "m_h0", "m_")
        nodes += mirrored
        nodes += [
            helper.make_node("Mul", [m_u, "action_mirror_sign"], ["m_u_reflected"]),
            helper.make_node("Add", [u, "m_u_reflected"], ["u_sum"]),
            helper.make_node("Mul", ["u_sum", "half"], ["u_mean"]),
        ]
        u = "u_mean"
    # Radial squash (networks.squash): R · tanh(n) / n · u with n = sqrt(Σu² + ε²); Σ via MatMul with ones.
    inits.append(numpy_helper.from_array(np.ones((act_dim, 1), np.float32), "ones"))
    inits.append(numpy_helper.from_array(np.array(SQUASH_EPS**2, np.float32), "eps_sq"))
    nodes += smooth_norm_nodes(u, "u_norm")
    nodes += [
        helper.make_node("Tanh", ["u_norm"], ["u_norm_tanh"]),
        helper.make_node("Div", ["u_norm_tanh", "u_norm"], ["radial_gain"]),
        helper.make_node("Mul", [u, "radial_gain"], ["squashed"]),
    ]
    residual_index = bundle.get("residual_index")
    if residual_index is None:
        nodes.append(helper.make_node("Mul", ["squashed", "subgoal_max_m"], [OUTPUT_NAME]))
    else:
        # networks.subgoal: the look-ahead point plus the correction, scaled back onto the R-disc beyond it.
        inits += [
            numpy_helper.from_array(np.array([residual_index], np.int64), "target_start"),
            numpy_helper.from_array(np.array([residual_index + 2], np.int64), "target_end"),
            numpy_helper.from_array(np.array([1], np.int64), "target_axis"),
            numpy_helper.from_array(np.array(1.0, np.float32), "one"),
        ]
        inits.append(numpy_helper.from_array(np.array(correction_radius_m(bundle), np.float32), "correction_max_m"))
        nodes += [
            helper.make_node("Mul", ["squashed", "correction_max_m"], ["correction"]),
            helper.make_node("Slice", [INPUT_NAME, "target_start", "target_end", "target_axis"], ["target"]),
            helper.make_node("Add", ["target", "correction"], ["summed"]),
            *smooth_norm_nodes("summed", "s_norm"),
            helper.make_node("Div", ["subgoal_max_m", "s_norm"], ["s_room"]),
            helper.make_node("Min", ["one", "s_room"], ["s_gain"]),
            helper.make_node("Mul", ["summed", "s_gain"], [OUTPUT_NAME]),
        ]
    graph = helper.make_graph(
        nodes,
        "asyncshield_adapter",
        [helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, [1, obs_dim])],
        [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, [1, act_dim])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="asyncshield_train")
    model.ir_version = IR_VERSION
    meta = {str(k): str(v) for k, v in bundle["metadata"].items()}
    meta.setdefault("asyncshield.subgoal_max_m", repr(float(bundle["subgoal_max_m"])))
    meta["asyncshield.trainer_env_steps"] = str(int(bundle.get("env_steps", 0)))
    helper.set_model_props(model, meta)
    onnx.checker.check_model(model, full_check=True)
    return model


def reference_subgoal(bundle: dict, obs: np.ndarray) -> np.ndarray:
    """The trainer's own deterministic output for raw observations [B, obs_dim] (float32 path)."""
    obs = np.asarray(obs, np.float32)
    obs_n = np.clip((obs - np.asarray(bundle["obs_mean"], np.float32)) / np.asarray(bundle["obs_std"], np.float32),
                    -bundle["obs_clip"], bundle["obs_clip"])
    return deterministic_subgoal(
        bundle["actor"],
        obs,
        obs_n,
        bundle["activation"],
        bundle["subgoal_max_m"],
        bundle.get("residual_index"),
        correction_radius_m(bundle),
        bundle.get("mirror_symmetric", False),
    )


def onnxruntime_subgoal(path: Path, obs: np.ndarray) -> np.ndarray:
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return np.concatenate([sess.run([OUTPUT_NAME], {INPUT_NAME: o[None].astype(np.float32)})[0] for o in obs])


def export_onnx(bundle: dict, path: Path) -> onnx.ModelProto:
    model = build_model(bundle)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(path))
    return model


def write_fixture(path: Path, model_name: str, inputs: np.ndarray, outputs: np.ndarray) -> None:
    """Inputs and the trainer's outputs for the Rust tract parity test (crates/py/tests/py.rs).

    The tolerance is 1e-5 m: both sides run the same float32 graph, so differences come only from the order of
    float32 accumulation in the matrix products (observed ≈1e-7 m)."""
    payload = {
        "model": model_name,
        "tolerance": FIXTURE_TOLERANCE_M,
        "inputs": np.asarray(inputs, np.float32).tolist(),
        "outputs": np.asarray(outputs, np.float32).tolist(),
    }
    path.write_text(json.dumps(payload))


def sample_observations(scenario: str, count: int, seed: int) -> np.ndarray:
    """Real observations from the simulator (worlds driven by seeded random sub-goals), for fixtures."""
    from .envs import make_vec_env

    env = make_vec_env(scenario, 4)
    rng = np.random.default_rng(seed)
    obs = env.reset(seed)
    picked = []
    for step in range(25 * count):
        if step % 25 == 0:
            picked.append(obs[len(picked) % env.num_envs].copy())
        obs = env.step(rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32))[0]
    return np.stack(picked[:count])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policy", type=Path, help="policy.pkl written by the trainer")
    ap.add_argument("onnx", type=Path)
    ap.add_argument("--fixture", type=Path, help="also write a tract parity fixture (inputs + trainer outputs)")
    ap.add_argument("--scenario", default="paper-train", help="where the fixture's observations come from")
    ap.add_argument("--samples", type=int, default=32)
    args = ap.parse_args(argv)
    bundle = checkpoint.load(args.policy)
    export_onnx(bundle, args.onnx)
    if args.fixture is not None:
        obs = sample_observations(args.scenario, args.samples, seed=0)
        expected = reference_subgoal(bundle, obs)
        np.testing.assert_allclose(onnxruntime_subgoal(args.onnx, obs), expected, atol=FIXTURE_TOLERANCE_M)
        write_fixture(args.fixture, args.onnx.name, obs, expected)
    print(f"wrote {args.onnx}" + (f" and {args.fixture}" if args.fixture else ""))


if __name__ == "__main__":
    main()
