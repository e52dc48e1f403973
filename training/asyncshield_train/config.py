"""Typed training configuration: one TOML file, unknown keys rejected, single keys overridable by flags.

A run is reproducible from its config alone, so every hyperparameter lives here and the resolved config is
written next to the run's logs and checkpoints.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class RunConfig:
    seed: int = 0
    total_steps: int = 2_000_000
    num_envs: int = 16
    steps_per_epoch: int = 20_000
    checkpoint_every_epochs: int = 5
    # Every this many epochs the deployable policy is also kept as snapshots/policy_e<epoch>.pkl (0: never),
    # for model selection on validation seeds (`asyncshield_train.select`).
    snapshot_every_epochs: int = 0
    # Training wall-time budget, s (0: none). The run stops after the epoch that crosses it, and the actor's
    # learning rate decays over whichever of `total_steps` and this budget runs out first.
    max_wall_s: float = 0.0


@dataclass
class EnvConfig:
    scenario: str = "paper-train"
    threads: int = 2
    # Core's braking-distance governor behind the controller in every training world (the daemon's default).
    governor: bool = False


@dataclass
class ModelConfig:
    hidden_sizes: list[int] = field(default_factory=lambda: [64, 64])
    activation: str = "tanh"
    init_log_std: float = -0.5
    # The sub-goal is a correction added to the re-projected intent's last look-ahead point (what
    # re-projection + pure pursuit would execute) instead of a sub-goal from scratch, so training starts
    # from a policy that tracks the intent and learns where to deviate from it.
    residual_on_lookahead: bool = True
    # Radius of the residual's correction disc, m (the radial tanh squash's R). Twice the sub-goal disc:
    # every sub-goal is then reachable from any look-ahead point (see networks.subgoal).
    correction_max_m: float = 2.0
    # Average the actor with its mirror image (networks.actor_mean), so it cannot prefer a side.
    mirror_symmetric: bool = False
    # Asymmetric actor-critic (Pinto et al. 2018): the two critics also see the env's privileged ground truth
    # (goal, step budget left, the nearest obstacles' true positions and velocities). Training only: the
    # exported policy is the actor alone, on the observation alone.
    privileged_critic: bool = False


@dataclass
class PpoConfig:
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_ratio: float = 0.2
    minibatch_size: int = 64
    update_iters: int = 40
    target_kl: float = 0.02
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    max_grad_norm: float = 40.0
    entropy_coef: float = 0.0
    min_std: float = 0.0
    obs_clip: float = 5.0


@dataclass
class LagrangeConfig:
    enabled: bool = True
    cost_limit: float = 5.0
    multiplier_init: float = 0.001
    lambda_lr: float = 0.035
    episode_window: int = 100


@dataclass
class TrainConfig:
    run: RunConfig = field(default_factory=RunConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    ppo: PpoConfig = field(default_factory=PpoConfig)
    lagrange: LagrangeConfig = field(default_factory=LagrangeConfig)

    @property
    def rollout_len(self) -> int:
        """Steps per world per epoch: steps_per_epoch rounded up to a multiple of num_envs."""
        return -(-self.run.steps_per_epoch // self.run.num_envs)

    @property
    def epochs(self) -> int:
        per_epoch = self.rollout_len * self.run.num_envs
        return max(1, -(-self.run.total_steps // per_epoch))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class ConfigError(ValueError):
    """A config file or override names an unknown key or holds a value of the wrong type."""


def _build(cls: type, table: dict[str, Any], where: str) -> Any:
    known = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in table.items():
        if key not in known:
            raise ConfigError(f"unknown key '{where}{key}' (known: {', '.join(sorted(known))})")
        default = getattr(cls(), key)
        if dataclasses.is_dataclass(default):
            if not isinstance(value, dict):
                raise ConfigError(f"'{where}{key}' must be a table")
            kwargs[key] = _build(type(default), value, f"{where}{key}.")
        else:
            kwargs[key] = _coerce(value, default, f"{where}{key}")
    return cls(**kwargs)


def _coerce(value: Any, default: Any, name: str) -> Any:
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"'{name}' must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"'{name}' must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"'{name}' must be a number, got {value!r}")
        return float(value)
    if isinstance(default, list):
        if not isinstance(value, list) or not all(isinstance(v, int) for v in value):
            raise ConfigError(f"'{name}' must be a list of integers, got {value!r}")
        return value
    if not isinstance(value, str):
        raise ConfigError(f"'{name}' must be a string, got {value!r}")
    return value


def load_config(path: Path | None, overrides: list[str] = ()) -> TrainConfig:
    """Loads `path` (defaults where None) and applies `section.key=value` overrides (TOML values)."""
    table: dict[str, Any] = {}
    if path is not None:
        with open(path, "rb") as f:
            table = tomllib.load(f)
        # A scenario file named in the config is relative to the config (overrides: to the working directory).
        scenario = table.get("env", {}).get("scenario")
        if isinstance(scenario, str) and scenario.endswith(".toml") and not Path(scenario).is_absolute():
            table["env"]["scenario"] = str((Path(path).parent / scenario).resolve())
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override '{item}' is not of the form section.key=value")
        dotted, raw = item.split("=", 1)
        parts = dotted.strip().split(".")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw  # a bare string such as a scenario path
        node = table
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    cfg = _build(TrainConfig, table, "")
    if not cfg.ppo.min_std >= 0.0:
        raise ConfigError(f"'ppo.min_std' must be >= 0 (0: no floor), got {cfg.ppo.min_std!r}")
    return cfg
