"""Loading a training checkpoint without running code from it (docs/training.md, "What a model file may
contain").

A stable-baselines3 ``model.zip`` holds its weights as torch tensors (SB3 reads them with
``weights_only=True``) and, in its ``data`` entry, JSON in which some values are cloudpickled objects
(``:serialized:``): loading those runs whatever they were made to run. :func:`ppo_custom_objects` gives SB3 a
replacement for every such value a densesumo PPO model has (the policy class, the spaces, the schedules, the
rollout state), so none is ever unpickled, and refuses a file that holds any other. A reward normaliser
(``vecnormalize*.pkl``) is a pickle: :func:`load_normaliser` unpickles it with an allow-list of the classes a
``VecNormalize`` is made of (numpy arrays and generators, gymnasium spaces, SB3's running statistics), so a
crafted one is refused before anything in it runs.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

from densesumo.errors import UserError

ROLLOUT_STATE = ("_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer", "ep_success_buffer",
                 "rollout_buffer_class")
"""Serialized values SB3 rebuilds itself when they are None (the rollout state, the buffers)."""

NORMALISER_CLASSES = {
    ("stable_baselines3.common.vec_env.vec_normalize", "VecNormalize"),
    ("stable_baselines3.common.running_mean_std", "RunningMeanStd"),
    ("gymnasium.spaces.dict", "Dict"), ("gymnasium.spaces.box", "Box"),
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy.random._pickle", "__bit_generator_ctor"), ("numpy.random._pickle", "__generator_ctor"),
    ("numpy.random._pcg64", "PCG64"), ("numpy.random.bit_generator", "SeedSequence"),
    ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
    ("collections", "OrderedDict"),
}


def ppo_custom_objects(path: Path, known: dict[str, Any]) -> dict[str, Any]:
    """SB3 ``custom_objects`` for the model at ``path``: ``known`` values for its serialized entries, None for the
    rollout state; a :class:`UserError` for a file that holds any other serialized value."""
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
    except (OSError, KeyError, zipfile.BadZipFile, ValueError) as exc:
        raise UserError(f"{path}: not a stable-baselines3 model.zip ({type(exc).__name__}: {exc})") from None
    out = {}
    for key, value in data.items():
        if not (isinstance(value, dict) and ":serialized:" in value):
            continue
        if key in known:
            out[key] = known[key]
        elif key in ROLLOUT_STATE:
            out[key] = None
        else:
            raise UserError(f"{path}: holds a pickled {key!r}, which densesumo does not load (it could run code); "
                            f"only densesumo PPO models are resumed")
    return out


class _AllowList(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) not in NORMALISER_CLASSES:
            raise pickle.UnpicklingError(f"{module}.{name} is not part of a reward normaliser")
        return super().find_class(module, name)


def load_normaliser(path: Path, venv):
    """The ``VecNormalize`` saved at ``path``, over ``venv``; a :class:`UserError` for anything else."""
    norm = read_normaliser(path)
    norm.set_venv(venv)
    return norm


def read_normaliser(path: Path):
    """The ``VecNormalize`` saved at ``path``, without its env (allow-listed unpickling); a :class:`UserError`
    for anything else."""
    try:
        with open(path, "rb") as f:
            norm = _AllowList(f).load()
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ValueError, TypeError) as exc:
        raise UserError(f"{path}: not a reward normaliser densesumo loads ({exc})") from None
    from stable_baselines3.common.vec_env import VecNormalize

    if not isinstance(norm, VecNormalize):
        raise UserError(f"{path}: holds a {type(norm).__name__}, not a reward normaliser")
    return norm
