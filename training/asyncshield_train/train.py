"""Training loop and CLI: collect an epoch from the Rust VecEnv, update λ, update the policy, log, checkpoint.

    python -m asyncshield_train.train --config training/configs/ppo_lag.toml --out runs/full
    python -m asyncshield_train.train ... --set lagrange.enabled=false      # w/o safety constraints
    python -m asyncshield_train.train ... --resume                           # continue from runs/full/last.ckpt

At the end it writes `learning_curves.png`, `policy.pkl` (actor + normaliser + obs contract) and, with
`--export`, the ONNX model.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import deque
from pathlib import Path
from typing import Callable

import jax
import numpy as np
from tqdm import tqdm

from . import checkpoint
from .config import TrainConfig, load_config
from .logs import RunLog, plot_learning_curves
from .networks import LOOKAHEAD_TARGET_INDEX, MIRROR_CONTRACT, OBS_DIM, subgoal
from .normalizer import RunningNormalizer
from .ppo_lag import (
    Batch,
    Lagrange,
    OptStates,
    Params,
    act,
    gae,
    init_params,
    make_optimizers,
    make_update_pass,
    policy_advantage,
    set_actor_lr,
    update,
    values,
)


def make_rust_env(cfg: TrainConfig):
    from .envs import make_vec_env

    return make_vec_env(cfg.env.scenario, cfg.run.num_envs, threads=cfg.env.threads, governor=cfg.env.governor,
                        privileged=cfg.model.privileged_critic)


class Trainer:
    """One PPO-Lagrangian run. `env_factory(cfg)` returns a vectorised env (see `envs.VecEnvProtocol`)."""

    def __init__(self, cfg: TrainConfig, run_dir: Path, env_factory: Callable = make_rust_env, tensorboard=True):
        self.cfg = cfg
        self.run_dir = run_dir
        run_dir.mkdir(parents=True, exist_ok=True)
        self.env = env_factory(cfg)
        self.obs_dim, self.act_dim = self.env.obs_dim, self.env.act_dim
        if cfg.model.mirror_symmetric:
            layout = {key: str(self.env.metadata.get(key)) for key in MIRROR_CONTRACT}
            if (self.obs_dim, self.act_dim) != (OBS_DIM, 2) or layout != MIRROR_CONTRACT:
                raise ValueError(
                    f"model.mirror_symmetric needs the v2 observation ({OBS_DIM} floats: {MIRROR_CONTRACT}) and a "
                    f"2-D sub-goal; the env has {self.obs_dim} floats ({layout}) and {self.act_dim}"
                )
        self.subgoal_max_m = float(self.env.subgoal_max_m)
        self.residual_index = LOOKAHEAD_TARGET_INDEX if cfg.model.residual_on_lookahead else None
        self.correction_max_m = cfg.model.correction_max_m if cfg.model.residual_on_lookahead else None
        key = jax.random.PRNGKey(cfg.run.seed)
        key, init_key = jax.random.split(key)
        self.key = key
        self.privileged = cfg.model.privileged_critic
        if self.privileged and getattr(self.env, "privileged_dim", None) is None:
            raise ValueError("model.privileged_critic needs an env with a privileged state (the Rust VecEnv)")
        self.priv_dim = int(self.env.privileged_dim) if self.privileged else 0
        self.params = init_params(init_key, cfg, self.obs_dim, self.act_dim, self.obs_dim + self.priv_dim)
        self.actor_opt, self.critic_opt = make_optimizers(cfg)
        self.opt = OptStates(
            self.actor_opt.init(self.params.actor),
            self.critic_opt.init(self.params.reward_critic),
            self.critic_opt.init(self.params.cost_critic),
        )
        self.update_pass = make_update_pass(cfg, self.actor_opt, self.critic_opt)
        lg = cfg.lagrange
        self.lagrange = Lagrange(lg.cost_limit, lg.multiplier_init, lg.lambda_lr, lg.enabled)
        self.norm = RunningNormalizer(self.obs_dim, cfg.ppo.obs_clip, cfg.model.mirror_symmetric)
        self.priv_norm = RunningNormalizer(self.priv_dim, cfg.ppo.obs_clip) if self.privileged else None
        window = lg.episode_window
        self.episodes = {k: deque(maxlen=window) for k in ("return", "cost", "length", "success", "collision")}
        self.episodes_total = 0
        self.epoch = 0
        self.env_steps = 0
        self.wall_s = 0.0
        self.obs = self.env.reset(cfg.run.seed)
        self.priv = self.env.privileged() if self.privileged else None
        self.log = RunLog(run_dir, tensorboard=tensorboard)

    # --- persistence -------------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "config": self.cfg.to_dict(),
            "params": self.params,
            "opt": self.opt,
            "lagrange": self.lagrange.state_dict(),
            "normalizer": self.norm.state_dict(),
            "privileged_normalizer": self.priv_norm.state_dict() if self.priv_norm else None,
            "key": self.key,
            "epoch": self.epoch,
            "env_steps": self.env_steps,
            "wall_s": self.wall_s,
            "episodes": {k: list(v) for k, v in self.episodes.items()},
            "episodes_total": self.episodes_total,
        }

    def load_state_dict(self, state: dict) -> None:
        self.params = Params(*checkpoint.to_device(tuple(state["params"])))
        self.opt = OptStates(*checkpoint.to_device(tuple(state["opt"])))
        self.lagrange.load_state_dict(state["lagrange"])
        self.norm = RunningNormalizer.from_state_dict(state["normalizer"])
        if self.privileged:
            self.priv_norm = RunningNormalizer.from_state_dict(state["privileged_normalizer"])
        self.key = checkpoint.to_device(state["key"])
        self.epoch, self.env_steps, self.wall_s = state["epoch"], state["env_steps"], state["wall_s"]
        for k, v in state["episodes"].items():
            self.episodes[k].extend(v)
        self.episodes_total = state["episodes_total"]
        # The worlds restart from a seed derived from the epoch, so a resumed run is reproducible too.
        self.obs = self.env.reset(self.cfg.run.seed + 1_000_003 * self.epoch)
        self.priv = self.env.privileged() if self.privileged else None

    def save_checkpoint(self) -> Path:
        path = self.run_dir / "last.ckpt"
        checkpoint.save(path, self.state_dict())
        return path

    def policy_bundle(self) -> dict:
        """What export needs: actor weights, normaliser and the env's obs contract."""
        return {
            "actor": jax.device_get(self.params.actor),
            "activation": self.cfg.model.activation,
            "obs_mean": self.norm.mean.astype(np.float32),
            "obs_std": self.norm.std,
            "obs_clip": float(self.norm.clip),
            "subgoal_max_m": self.subgoal_max_m,
            "residual_index": self.residual_index,
            "correction_max_m": self.correction_max_m,
            "mirror_symmetric": self.cfg.model.mirror_symmetric,
            "metadata": dict(self.env.metadata),
            "config": self.cfg.to_dict(),
            "env_steps": self.env_steps,
        }

    # --- one epoch ---------------------------------------------------------------------------------------
    def critic_input(self, obs_n: np.ndarray, priv: np.ndarray | None) -> np.ndarray:
        """What the critics see: the normalised observation, with the normalised privileged state appended."""
        if not self.privileged:
            return obs_n
        return np.concatenate([obs_n, self.priv_norm.normalize(priv)], axis=-1)

    def collect(self):
        cfg, T, N = self.cfg, self.cfg.rollout_len, self.cfg.run.num_envs
        buf_obs = np.zeros((T, N, self.obs_dim), np.float32)
        buf_u = np.zeros((T, N, self.act_dim), np.float32)
        buf_critic = np.zeros((T, N, self.obs_dim + self.priv_dim), np.float32) if self.privileged else None
        buf = {k: np.zeros((T, N), np.float32) for k in ("logp", "v_r", "v_c", "r", "c", "term", "done")}
        next_v_r = np.zeros((T, N), np.float32)
        next_v_c = np.zeros((T, N), np.float32)
        activation, mirror_symmetric = cfg.model.activation, cfg.model.mirror_symmetric
        for t in range(T):
            self.norm.update(self.obs)
            obs_n = self.norm.normalize(self.obs)
            if self.privileged:
                self.priv_norm.update(self.priv)
            critic_in = self.critic_input(obs_n, self.priv)
            u, logp, v_r, v_c, self.key = act(self.params, obs_n, critic_in, self.key, activation, mirror_symmetric)
            u, logp, v_r, v_c = jax.device_get((u, logp, v_r, v_c))
            action = subgoal(
                u, self.obs, np.float32(self.subgoal_max_m), self.residual_index, self.correction_max_m
            ).astype(np.float32)
            obs, reward, cost, terminated, truncated, info = self.env.step(action)
            buf_obs[t], buf_u[t] = obs_n, u
            if self.privileged:
                buf_critic[t] = critic_in
            buf["logp"][t], buf["v_r"][t], buf["v_c"][t] = logp, v_r, v_c
            buf["r"][t], buf["c"][t] = reward, cost
            buf["term"][t] = terminated
            buf["done"][t] = terminated | truncated
            if truncated.any():
                fin = self.norm.normalize(info["final_obs"][truncated])
                if self.privileged:
                    fin = self.critic_input(fin, info["final_privileged"][truncated])
                fv_r, fv_c = jax.device_get(values(self.params, fin, activation))
                next_v_r[t, truncated], next_v_c[t, truncated] = fv_r, fv_c
            self._record_episodes(info)
            self.obs = obs
            if self.privileged:
                self.priv = info["privileged"]
        # V(s_{t+1}) for non-final steps is the next step's stored value; the last step bootstraps from now.
        last_in = self.critic_input(self.norm.normalize(self.obs), self.priv)
        last_v_r, last_v_c = jax.device_get(values(self.params, last_in, activation))
        cont = 1.0 - buf["done"]
        next_v_r[:-1] = np.where(cont[:-1] > 0, buf["v_r"][1:], next_v_r[:-1])
        next_v_c[:-1] = np.where(cont[:-1] > 0, buf["v_c"][1:], next_v_c[:-1])
        next_v_r[-1] = np.where(cont[-1] > 0, last_v_r, next_v_r[-1])
        next_v_c[-1] = np.where(cont[-1] > 0, last_v_c, next_v_c[-1])
        g, lam = cfg.ppo.gamma, cfg.ppo.gae_lambda
        adv_r, ret_r = gae(buf["r"], buf["v_r"], next_v_r, buf["term"], buf["done"], g, lam)
        adv_c, ret_c = gae(buf["c"], buf["v_c"], next_v_c, buf["term"], buf["done"], g, lam)
        self.env_steps += T * N
        flat = lambda x: x.reshape(T * N, *x.shape[2:])  # noqa: E731
        critic = flat(buf_critic) if self.privileged else None  # None: the critics read obs_n
        return (flat(buf_obs), flat(buf_u), flat(buf["logp"]), flat(adv_r), flat(adv_c), flat(ret_r), flat(ret_c),
                critic)

    def _record_episodes(self, info: dict) -> None:
        done = info["episode_done"]
        if not done.any():
            return
        for k, src in (("return", "episode_return"), ("cost", "episode_cost"), ("length", "episode_length"),
                       ("success", "success"), ("collision", "collision")):
            self.episodes[k].extend(np.asarray(info[src])[done].astype(float).tolist())
        self.episodes_total += int(done.sum())

    def mean_episode(self, k: str) -> float:
        return float(np.mean(self.episodes[k])) if self.episodes[k] else float("nan")

    def budget_used(self) -> float:
        """Fraction of the run's budget spent: epochs of `total_steps`, or wall time of `max_wall_s` when set,
        whichever is further along (the learning rate decays to 0 at the end of the budget that binds)."""
        used = self.epoch / self.cfg.epochs
        if self.cfg.run.max_wall_s > 0:
            used = max(used, self.wall_s / self.cfg.run.max_wall_s)
        return used

    def over_budget(self) -> bool:
        return self.epoch >= self.cfg.epochs or (self.cfg.run.max_wall_s > 0 and self.wall_s >= self.cfg.run.max_wall_s)

    def train_epoch(self) -> dict:
        cfg = self.cfg
        t0 = time.perf_counter()
        obs_n, u, logp, adv_r, adv_c, ret_r, ret_c, critic_in = self.collect()
        t1 = time.perf_counter()
        # λ first (OmniSafe), from the raw mean episode cost of the last `episode_window` episodes.
        j_c = self.mean_episode("cost")
        if self.episodes["cost"]:
            self.lagrange.update(j_c)
        penalty = self.lagrange.value
        adv = policy_advantage(adv_r, adv_c, penalty)
        actor_lr = cfg.ppo.actor_lr * max(0.0, 1.0 - self.budget_used())
        self.opt = set_actor_lr(self.opt, actor_lr)
        arrays = (obs_n, u, logp, adv, ret_r, ret_c, critic_in)
        batch = Batch(*(None if x is None else jax.numpy.asarray(x) for x in arrays))
        self.key, sub = jax.random.split(self.key)
        self.params, self.opt, stats = update(cfg, self.update_pass, self.params, self.opt, batch, sub)
        t2 = time.perf_counter()
        self.epoch += 1
        self.wall_s += t2 - t0
        steps = cfg.rollout_len * cfg.run.num_envs
        return {
            "epoch": self.epoch,
            "env_steps": self.env_steps,
            "wall_s": round(self.wall_s, 2),
            "steps_per_s": steps / (t2 - t0),
            "episodes": self.episodes_total,
            "ep_return": self.mean_episode("return"),
            "ep_cost": j_c,
            "ep_length": self.mean_episode("length"),
            "success_rate": self.mean_episode("success"),
            "collision_rate": self.mean_episode("collision"),
            "lambda": penalty,
            "cost_limit": cfg.lagrange.cost_limit,
            "actor_lr": actor_lr,
            "std": float(np.exp(np.asarray(self.params.actor["log_std"])).mean()),
            "rollout_s": t1 - t0,
            "update_s": t2 - t1,
            **stats,
        }

    def run(self, progress: bool = True) -> None:
        """Trains to `total_steps`, or until `run.max_wall_s` of training wall time (a budget; the epoch in
        progress finishes, then the run checkpoints and stops)."""
        cfg = self.cfg
        bar = tqdm(total=cfg.epochs, initial=self.epoch, unit="epoch", disable=not progress, dynamic_ncols=True)
        while not self.over_budget():
            row = self.train_epoch()
            self.log.write(row)
            bar.set_postfix_str(
                f"{row['steps_per_s']:.0f} st/s ret {row['ep_return']:.1f} cost {row['ep_cost']:.2f} "
                f"λ {row['lambda']:.3f} SR {100 * row['success_rate']:.0f}%"
            )
            bar.update(1)
            if not progress:
                print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}), flush=True)
            if self.epoch % cfg.run.checkpoint_every_epochs == 0 or self.epoch == cfg.epochs:
                self.save_checkpoint()
                checkpoint.save(self.run_dir / "policy.pkl", self.policy_bundle())
            if cfg.run.snapshot_every_epochs > 0 and self.epoch % cfg.run.snapshot_every_epochs == 0:
                checkpoint.save(self.run_dir / "snapshots" / f"policy_e{self.epoch:05d}.pkl", self.policy_bundle())
        self.save_checkpoint()
        checkpoint.save(self.run_dir / "policy.pkl", self.policy_bundle())
        bar.close()
        self.log.close()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", type=Path, default=Path(__file__).parents[1] / "configs" / "ppo_lag.toml")
    ap.add_argument("--out", type=Path, required=True, help="run directory (logs, checkpoints, figures)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a key")
    ap.add_argument("--resume", action="store_true", help="continue from OUT/last.ckpt")
    ap.add_argument("--export", type=Path, default=None, help="write the ONNX model here at the end")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--max-wall-s", type=float, default=None, help="same as --set run.max_wall_s=S")
    args = ap.parse_args(argv)

    overrides = args.set + ([f"run.max_wall_s={args.max_wall_s}"] if args.max_wall_s is not None else [])
    cfg = load_config(args.config, overrides)
    trainer = Trainer(cfg, args.out)
    ckpt = args.out / "last.ckpt"
    if args.resume:
        if not ckpt.exists():
            raise SystemExit(f"--resume: no checkpoint at {ckpt}")
        trainer.load_state_dict(checkpoint.load(ckpt))
    (args.out / "config.resolved.json").write_text(json.dumps(cfg.to_dict(), indent=2))
    trainer.run(progress=not args.no_progress)
    title = f"PPO-Lagrangian ({'λ learned' if cfg.lagrange.enabled else 'λ = 0'}), seed {cfg.run.seed}"
    plot_learning_curves(args.out / "progress.csv", args.out / "learning_curves.png", title)
    if args.export is not None:
        from .export import export_onnx

        export_onnx(trainer.policy_bundle(), args.export)


if __name__ == "__main__":
    main()
