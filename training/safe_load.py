"""Loading a training checkpoint without running code from it (docs/training.md, "What a model file may
contain").

A stable-baselines3 ``model.zip`` holds its weights as torch tensors (SB3 reads them with
``weights_only=True``) and, in its ``data`` entry, JSON in which some values are cloudpickled objects
(``:serialized:``): loading those runs whatever they were made to run. :func:`ppo_custom_objects` gives SB3 a
replacement for every such value a densesumo PPO model has (the policy class, the spaces, the schedules, the
rollout state), so none is ever unpickled, and refuses a file that holds any other.

A reward normaliser is saved as plain JSON (``vecnormalize*.json``: its settings and running statistics, the
floats written exactly): :func:`save_normaliser`, :func:`load_normaliser`. SB3's own format is a pickle; one
(``vecnormalize*.pkl``, runs before this format) is read with an allow-list of the classes a ``VecNormalize`` is
made of (numpy arrays and generators, gymnasium spaces, SB3's running statistics), so a crafted one is refused
before anything in it runs; ``tools/convert_normaliser.py`` turns one into JSON.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from densesumo.atomic import write_text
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


NORMALISER_FORMAT = "densesumo-normaliser/1"
NORMALISER_SUFFIXES = (".json", ".pkl")
"""A normaliser's file name endings, the preferred first."""
_SETTINGS = {"norm_obs": bool, "norm_reward": bool, "clip_obs": float, "clip_reward": float, "gamma": float,
             "epsilon": float, "training": bool}


def _rms_state(rms) -> dict[str, Any]:
    return {"mean": np.asarray(rms.mean, dtype=np.float64).tolist(),
            "var": np.asarray(rms.var, dtype=np.float64).tolist(), "count": float(rms.count)}


def _rms(state: Any, where: str):
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    if not (isinstance(state, dict) and {"mean", "var", "count"} <= state.keys()):
        raise ValueError(f"{where}: wants mean, var and count")
    mean = np.asarray(state["mean"], dtype=np.float64)
    var = np.asarray(state["var"], dtype=np.float64)
    if mean.shape != var.shape or not (np.all(np.isfinite(mean)) and np.all(var >= 0)):
        raise ValueError(f"{where}: mean and var of one shape, finite, var ≥ 0")
    rms = RunningMeanStd(shape=mean.shape)
    rms.mean, rms.var, rms.count = mean, var, float(state["count"])
    return rms


def normaliser_state(norm) -> dict[str, Any]:
    """The plain (JSON) state of a ``VecNormalize``: its settings and running statistics."""
    obs = None
    if norm.norm_obs:
        obs = ({k: _rms_state(r) for k, r in norm.obs_rms.items()} if isinstance(norm.obs_rms, dict)
               else _rms_state(norm.obs_rms))
    return {"format": NORMALISER_FORMAT, **{k: _SETTINGS[k](getattr(norm, k)) for k in _SETTINGS},
            "norm_obs_keys": norm.norm_obs_keys, "ret_rms": _rms_state(norm.ret_rms), "obs_rms": obs}


def save_normaliser(norm, path: Path) -> None:
    """Write ``norm`` to ``path`` as JSON, atomically (a kill leaves the old file or the new one)."""
    write_state(normaliser_state(norm), path)


def write_state(state: dict[str, Any], path: Path) -> None:
    """Write a plain normaliser state (:func:`normaliser_state`) to ``path`` as JSON, atomically."""
    write_text(Path(path), json.dumps(state, indent=1))


def _read_state(path: Path) -> dict[str, Any]:
    try:
        state = json.loads(Path(path).read_text())
        if not isinstance(state, dict) or state.get("format") != NORMALISER_FORMAT:
            raise ValueError(f"not {NORMALISER_FORMAT}")
        for key, kind in _SETTINGS.items():
            if not isinstance(state.get(key), (bool, int, float)) or (kind is not bool and isinstance(
                    state[key], bool)):
                raise ValueError(f"{key}: wants a {kind.__name__}")
        state["ret_rms"] = _rms(state.get("ret_rms"), "ret_rms")
        obs = state.get("obs_rms")
        if isinstance(obs, dict) and "mean" not in obs:
            state["obs_rms"] = {k: _rms(v, f"obs_rms[{k}]") for k, v in obs.items()}
        elif obs is not None:
            state["obs_rms"] = _rms(obs, "obs_rms")
        keys = state.get("norm_obs_keys")
        if keys is not None and not (isinstance(keys, list) and all(isinstance(k, str) for k in keys)):
            raise ValueError("norm_obs_keys: wants a list of names")
    except (OSError, ValueError, TypeError) as exc:  # json.JSONDecodeError is a ValueError
        raise UserError(f"{path}: not a reward normaliser densesumo loads ({exc})") from None
    return state


def check_normaliser(path: Path) -> None:
    """A :class:`UserError` if ``path`` is no normaliser densesumo loads (nothing in it is run)."""
    if Path(path).suffix == ".json":
        _read_state(path)
    else:
        _read_pickle(path)


def load_normaliser(path: Path, venv):
    """The ``VecNormalize`` saved at ``path`` (JSON, or an allow-listed SB3 pickle), over ``venv``; a
    :class:`UserError` for anything else."""
    from stable_baselines3.common.vec_env import VecNormalize

    if Path(path).suffix != ".json":
        norm = _read_pickle(path)
        norm.set_venv(venv)
        return norm
    state = _read_state(path)
    norm = VecNormalize(venv, norm_obs=state["norm_obs"], norm_reward=state["norm_reward"],
                        clip_obs=state["clip_obs"], clip_reward=state["clip_reward"], gamma=state["gamma"],
                        epsilon=state["epsilon"], norm_obs_keys=state["norm_obs_keys"])
    norm.training = state["training"]
    norm.ret_rms = state["ret_rms"]
    if state["norm_obs"]:
        if state["obs_rms"] is None:
            raise UserError(f"{path}: normalises observations but holds no observation statistics")
        norm.obs_rms = state["obs_rms"]
    return norm


def _read_pickle(path: Path):
    """The ``VecNormalize`` pickled at ``path``, without its env (allow-listed unpickling); a :class:`UserError`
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


def pickled_normaliser_state(path: Path) -> dict[str, Any]:
    """The plain state of the allow-listed SB3 pickle at ``path`` (for converting it to JSON)."""
    return normaliser_state(_read_pickle(path))
