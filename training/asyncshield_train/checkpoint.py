"""Checkpoints: everything needed to resume a run bit-for-bit in its logic (parameters, optimiser states, λ
and its optimiser, the observation normaliser, RNG key, counters, episode window) in one pickle of numpy
arrays. Written atomically so a run killed mid-write keeps its previous checkpoint.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import jax
import jax.numpy as jnp


def save(path: Path, state: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(jax.device_get(state), f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)


def load(path: Path) -> dict:
    with open(path, "rb") as f:
        return pickle.load(f)


def to_device(tree):
    return jax.tree_util.tree_map(jnp.asarray, tree)
