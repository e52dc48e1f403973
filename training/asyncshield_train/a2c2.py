"""A2C2 baseline (DESIGN §7): a per-tick residual head over the Naive-async base sub-goal, trained supervised.

Faithful to A2C2 (Sendai et al. 2025): the head sees the latest LiDAR, the measured velocity, the stale base
waypoints, the base sub-goal and the time-in-chunk feature `(sin 2πk/H, cos 2πk/H)` (the simulator builds
this 161-float vector with the same code the evaluation harness runs), and regresses
`expert − base`, where the expert is the zero-latency intent tracked by a privileged planner. Data is
collected DAgger-style: with probability β the expert drives, otherwise `base + head`, β decaying to 0 so the
head is trained on the states it visits itself.

    python -m asyncshield_train.a2c2 --out runs/a2c2 --export models/a2c2-head.onnx
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import onnx
import optax
from onnx import TensorProto, helper, numpy_helper
from tqdm import tqdm

from . import checkpoint
from .export import IR_VERSION, OPSET
from .networks import init_mlp, mlp
from .normalizer import RunningNormalizer

INPUT_NAME = "features"
OUTPUT_NAME = "residual"


@dataclass
class A2c2Config:
    seed: int = 0
    scenario: str = "paper-train"
    num_envs: int = 16
    iterations: int = 20
    steps_per_iteration: int = 20_000  # env steps collected per DAgger iteration (all worlds)
    beta_start: float = 1.0  # probability that the expert drives, decayed linearly to 0
    dataset_cap: int = 400_000  # most recent samples kept
    hidden_sizes: tuple[int, ...] = (128, 128)
    lr: float = 1e-3
    minibatch_size: int = 256
    epochs_per_iteration: int = 4
    residual_max_m: float = 1.0  # |residual| bound, applied by tanh inside the graph (per component)


def _loss(params, x, y):
    pred = params["scale"] * jnp.tanh(mlp(params["mlp"], x, "relu"))
    return jnp.mean(jnp.sum((pred - y) ** 2, axis=-1))


def head_residual(params: dict, features_n: np.ndarray) -> np.ndarray:
    return np.asarray(params["scale"] * jnp.tanh(mlp(params["mlp"], jnp.asarray(features_n), "relu")))


class A2c2Trainer:
    def __init__(self, cfg: A2c2Config, env, run_dir: Path):
        self.cfg, self.env, self.run_dir = cfg, env, run_dir
        run_dir.mkdir(parents=True, exist_ok=True)
        self.feature_dim = int(env.a2c2_feature_dim)
        key = jax.random.PRNGKey(cfg.seed)
        self.params = {
            "mlp": init_mlp(key, [self.feature_dim, *cfg.hidden_sizes, 2], out_scale=0.01),
            "scale": jnp.asarray(cfg.residual_max_m, jnp.float32),
        }
        self.opt = optax.adam(cfg.lr)
        self.opt_state = self.opt.init(self.params["mlp"])
        self.norm = RunningNormalizer(self.feature_dim, clip=5.0)
        self.rng = np.random.default_rng(cfg.seed)
        self.data_x = np.zeros((0, self.feature_dim), np.float32)
        self.data_y = np.zeros((0, 2), np.float32)
        scale = self.params["scale"]

        @jax.jit
        def sgd_step(mlp_params, opt_state, x, y):
            loss, grads = jax.value_and_grad(lambda p: _loss({"mlp": p, "scale": scale}, x, y))(mlp_params)
            updates, opt_state = self.opt.update(grads, opt_state, mlp_params)
            return optax.apply_updates(mlp_params, updates), opt_state, loss

        self._sgd_step = sgd_step

    def collect(self, beta: float, seed: int) -> dict:
        cfg, env = self.cfg, self.env
        env.reset(seed)
        steps = -(-cfg.steps_per_iteration // env.num_envs)
        xs, ys, outcomes = [], [], []
        for _ in range(steps):
            feats, base, expert = env.a2c2_state()
            self.norm.update(feats)
            residual = head_residual(self.params, self.norm.normalize(feats))
            use_expert = self.rng.random(env.num_envs) < beta
            action = np.where(use_expert[:, None], expert, base + residual).astype(np.float32)
            xs.append(feats.copy())
            ys.append((expert - base).astype(np.float32))
            _, _, _, _, _, info = env.step(action)
            done = info["episode_done"]
            outcomes += [(bool(s), bool(c)) for s, c in zip(info["success"][done], info["collision"][done])]
        x, y = np.concatenate(xs), np.concatenate(ys)
        self.data_x = np.concatenate([self.data_x, x])[-cfg.dataset_cap :]
        self.data_y = np.concatenate([self.data_y, y])[-cfg.dataset_cap :]
        sr = float(np.mean([s for s, _ in outcomes])) if outcomes else float("nan")
        cr = float(np.mean([c for _, c in outcomes])) if outcomes else float("nan")
        return {"episodes": len(outcomes), "success_rate": sr, "collision_rate": cr}

    def fit(self) -> float:
        cfg = self.cfg
        x_all = self.norm.normalize(self.data_x)
        n, mb = len(x_all), cfg.minibatch_size
        losses = []
        for _ in range(cfg.epochs_per_iteration):
            perm = self.rng.permutation(n)
            for i in range(0, n - mb + 1, mb):
                idx = perm[i : i + mb]
                self.params["mlp"], self.opt_state, loss = self._sgd_step(
                    self.params["mlp"], self.opt_state, x_all[idx], self.data_y[idx]
                )
                losses.append(loss)
        return float(np.mean(jax.device_get(losses))) if losses else float("nan")

    def run(self) -> list[dict]:
        cfg = self.cfg
        log = []
        t0 = time.perf_counter()
        for it in tqdm(range(cfg.iterations), unit="iter", dynamic_ncols=True):
            beta = cfg.beta_start * max(0.0, 1.0 - it / max(1, cfg.iterations - 1))
            stats = self.collect(beta, cfg.seed * 1_000_003 + it)
            stats.update(iteration=it + 1, beta=beta, mse=self.fit(), samples=len(self.data_x),
                         wall_s=round(time.perf_counter() - t0, 2))
            log.append(stats)
            tqdm.write(json.dumps(stats))
        (self.run_dir / "a2c2_log.json").write_text(json.dumps(log, indent=1))
        checkpoint.save(self.run_dir / "a2c2_head.pkl", self.bundle())
        return log

    def bundle(self) -> dict:
        return {
            "params": jax.device_get(self.params),
            "feat_mean": self.norm.mean.astype(np.float32),
            "feat_std": self.norm.std,
            "feat_clip": self.norm.clip,
            "metadata": dict(self.env.a2c2_metadata),
            "config": asdict(self.cfg),
        }


def reference_residual(bundle: dict, features: np.ndarray) -> np.ndarray:
    x = np.clip((features - bundle["feat_mean"]) / bundle["feat_std"], -bundle["feat_clip"], bundle["feat_clip"])
    return head_residual(bundle["params"], x.astype(np.float32)).astype(np.float32)


def export_head(bundle: dict, path: Path) -> onnx.ModelProto:
    """`features f32[1, D]` → `residual f32[1, 2]` metres, normalisation and tanh bound inside the graph."""
    layers = bundle["params"]["mlp"]
    dim = int(np.asarray(layers[0]["w"]).shape[0])
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
    inits = [
        numpy_helper.from_array(f32(bundle["feat_mean"]).reshape(1, dim), "feat_mean"),
        numpy_helper.from_array(f32(bundle["feat_std"]).reshape(1, dim), "feat_std"),
        numpy_helper.from_array(np.array(-bundle["feat_clip"], np.float32), "clip_lo"),
        numpy_helper.from_array(np.array(bundle["feat_clip"], np.float32), "clip_hi"),
        numpy_helper.from_array(f32(bundle["params"]["scale"]), "residual_max_m"),
    ]
    nodes = [
        helper.make_node("Sub", [INPUT_NAME, "feat_mean"], ["centred"]),
        helper.make_node("Div", ["centred", "feat_std"], ["scaled"]),
        helper.make_node("Clip", ["scaled", "clip_lo", "clip_hi"], ["h0"]),
    ]
    h = "h0"
    for i, layer in enumerate(layers):
        inits += [numpy_helper.from_array(f32(layer["w"]), f"w{i}"), numpy_helper.from_array(f32(layer["b"]), f"b{i}")]
        nodes += [helper.make_node("MatMul", [h, f"w{i}"], [f"mm{i}"]), helper.make_node("Add", [f"mm{i}", f"b{i}"], [f"z{i}"])]
        if i < len(layers) - 1:
            nodes.append(helper.make_node("Relu", [f"z{i}"], [f"h{i + 1}"]))
            h = f"h{i + 1}"
    nodes += [
        helper.make_node("Tanh", [f"z{len(layers) - 1}"], ["bounded"]),
        helper.make_node("Mul", ["bounded", "residual_max_m"], [OUTPUT_NAME]),
    ]
    graph = helper.make_graph(
        nodes, "a2c2_residual_head",
        [helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, [1, dim])],
        [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, [1, 2])],
        initializer=inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="asyncshield_train")
    model.ir_version = IR_VERSION
    meta = {str(k): str(v) for k, v in bundle["metadata"].items()}
    meta["asyncshield.a2c2.residual_max_m"] = repr(float(bundle["params"]["scale"]))
    helper.set_model_props(model, meta)
    onnx.checker.check_model(model, full_check=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(path))
    return model


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--export", type=Path, default=None)
    ap.add_argument("--fixture", type=Path, default=None, help="tract parity fixture (needs --export)")
    scalar_types = {"int": int, "float": float, "str": str}
    for f in A2c2Config.__dataclass_fields__.values():
        if f.type in scalar_types:
            ap.add_argument(f"--{f.name.replace('_', '-')}", type=scalar_types[f.type], default=f.default)
    args = ap.parse_args(argv)
    cfg = A2c2Config(**{k: getattr(args, k) for k in A2c2Config.__dataclass_fields__ if hasattr(args, k)})
    from .envs import make_vec_env

    env = make_vec_env(cfg.scenario, cfg.num_envs, a2c2=True)
    trainer = A2c2Trainer(cfg, env, args.out)
    trainer.run()
    if args.export is not None:
        bundle = trainer.bundle()
        export_head(bundle, args.export)
        print(f"wrote {args.export}")
        if args.fixture is not None:
            from .export import FIXTURE_TOLERANCE_M, write_fixture

            env.reset(12345)
            rows = []
            for _ in range(8):
                feats, base, _expert = env.a2c2_state()
                rows.append(feats[0].copy())
                for _ in range(20):
                    env.step(np.ascontiguousarray(base, np.float32))
                    feats, base, _expert = env.a2c2_state()
            inputs = np.stack(rows)
            expected = reference_residual(bundle, inputs)
            import onnxruntime as ort

            sess = ort.InferenceSession(str(args.export), providers=["CPUExecutionProvider"])
            got = np.concatenate([sess.run([OUTPUT_NAME], {INPUT_NAME: f[None]})[0] for f in inputs])
            np.testing.assert_allclose(got, expected, atol=FIXTURE_TOLERANCE_M)
            write_fixture(args.fixture, args.export.name, inputs, expected)
            print(f"wrote {args.fixture}")


if __name__ == "__main__":
    main()
