#!/usr/bin/env python3
"""Average the weights of trained Beta policies into one model (a "model soup"; stochastic weight averaging).

    python tools/average_policies.py runs/soup-e1 models/paper-e1/model.zip runs/v3-e1-s3-20m/model.zip
    python tools/average_policies.py OUT A.zip B.zip --weights 0.75 0.25

Policies that share a start and differ by more training (the end of one learning-rate schedule and the end of
the next, as in stochastic weight averaging) may lie in one basin of the loss, where the average of their
weights can act better than either; they need not (docs/ablation.md, "The two schedules' ends as one policy":
the shipped E1 seed's two ends do, and their average acts as they do; the E2 seed's do not, and theirs is far
worse). OUT is a new folder holding ``model.zip`` like the first input's — its
``policy.pth`` the weighted mean of the inputs' (every tensor, the value net's too), the rest (SB3's ``data``,
Adam's moments) the first input's — so ``ppo:OUT/model.zip`` evaluates it and ``densesumo train --init-from
OUT/model.zip`` starts from it; the first input's reward normaliser beside it (``vecnormalize.json``), and
``SOURCE.json``: each input's path, weight and SHA-256.

Only the inputs' ``policy.pth`` is read as weights (``densesumo.actor.load_state``: nothing in them runs); the
inputs must have the same tensors of the same shapes. OUT must not exist or be empty: nothing is overwritten.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import sys
import zipfile
from pathlib import Path

import torch as th

from densesumo.actor import ModelFileError, load_state
from densesumo.atomic import write_bytes, write_text
from densesumo.errors import UserError
from training.train import normaliser_beside


def average_states(states: list[dict[str, th.Tensor]], weights: list[float]) -> dict[str, th.Tensor]:
    """The weighted mean of ``states`` (state dicts of the same tensors), each tensor in float64 then cast back to
    its dtype; ``weights`` are normalised to sum to 1."""
    if len(states) < 2:
        raise UserError("give at least two policies to average")
    if len(weights) != len(states):
        raise UserError(f"{len(weights)} weights for {len(states)} policies")
    if any(w < 0 for w in weights) or sum(weights) <= 0:
        raise UserError(f"weights {weights}: each must be ≥ 0 and their sum > 0")
    first = states[0]
    for i, state in enumerate(states[1:], start=2):
        if state.keys() != first.keys():
            odd = sorted(state.keys() ^ first.keys())
            raise UserError(f"policy {i} has other tensors than policy 1 ({', '.join(odd[:3])}…): not the same net")
        for key, tensor in state.items():
            if tensor.shape != first[key].shape:
                raise UserError(f"policy {i}: {key} is {tuple(tensor.shape)}, policy 1's {tuple(first[key].shape)}")
    shares = _shares(weights)
    return {key: sum(w * s[key].double() for w, s in zip(shares, states, strict=True)).to(first[key].dtype)
            for key in first}


def _shares(weights: list[float]) -> list[float]:
    """``weights`` normalised to sum to 1."""
    total = float(sum(weights))
    return [w / total for w in weights]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_average(out: Path, models: list[Path], weights: list[float] | None = None) -> Path:
    """Write the average of ``models`` into the new folder ``out`` (``model.zip``, ``vecnormalize.json`` where the
    first model has one, ``SOURCE.json``); returns the ``model.zip``."""
    weights = weights if weights is not None else [1.0] * len(models)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise UserError(f"{out} exists and is not an empty folder; densesumo does not overwrite it: choose another")
    try:
        states = [load_state(m) for m in models]
    except ModelFileError as exc:
        raise UserError(str(exc)) from None
    if not zipfile.is_zipfile(models[0]):
        raise UserError(f"{models[0]}: the first policy must be a model.zip (the average takes its layout)")
    mean = average_states(states, weights)
    buf = io.BytesIO()
    th.save(mean, buf)
    packed = io.BytesIO()
    with zipfile.ZipFile(models[0]) as src, zipfile.ZipFile(packed, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            dst.writestr(item, buf.getvalue() if item.filename == "policy.pth" else src.read(item.filename))
    out.mkdir(parents=True, exist_ok=True)
    write_bytes(out / "model.zip", packed.getvalue())
    norm = normaliser_beside(models[0])
    if norm is not None:
        write_bytes(out / f"vecnormalize{norm.suffix}", norm.read_bytes())
    inputs = [{"model": str(m), "weight": w, "sha256": _sha256(m)}
              for m, w in zip(models, _shares(weights), strict=True)]
    write_text(out / "SOURCE.json", json.dumps({
        "averaged": inputs,
        "layout_and_normaliser_from": str(models[0]),
    }, indent=2) + "\n")
    return out / "model.zip"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", type=Path, help="the new folder for the averaged model")
    p.add_argument("models", type=Path, nargs="+", help="the policies' model.zip files (two or more)")
    p.add_argument("--weights", type=float, nargs="+", help="one weight each (default: equal)")
    a = p.parse_args(argv)
    try:
        out = write_average(a.out, a.models, a.weights)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out} (the mean of {len(a.models)} policies; {out.parent / 'SOURCE.json'} says which)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
