"""Trajectory datasets of densesumo traffic: the format (NPZ shards with a manifest) and :func:`load`.

``densesumo record`` (``densesumo.evaluation.record``) writes them; this module holds what a reader needs.

Episode ``k`` of a recording has seed ``RECORD_SEED_BASE + k`` (disjoint from training, tuning, validation
and evaluation seeds: ``densesumo.seeds``), ego policy ``policies[k % P]`` and scenario cell
``cells[(k // shard_size) % C]``, so every shard is a pure function of the recording's configuration and
its index: a resumed recording writes the same bytes as an uninterrupted one. Shards are written to a
temporary name and renamed, and the manifest lists only finished ones (with their SHA-256), so a killed
recording loses at most the shards in flight.

Everything is read from the env's public :meth:`~densesumo.env.DenseMergeEnv.snapshot` at every step
(step 0 is the state after reset). A shard ``shard_00012.npz`` holds three tables, each a set of
equal-length columns named ``<table>/<column>``:

- ``vehicles``: one row per vehicle and step — the ego has ``vid = -1`` (:data:`VEHICLE_COLUMNS`; :func:`load`
  adds ``t`` = step × the manifest's ``dt_s``, the time in the episode);
- ``actions``: the ego's physical controls applied after each step (``u0, u1`` = jerk, steering rate for
  ``control = jerk``; acceleration, steering angle for ``direct``; nothing for ``sumo``);
- ``episodes``: one row per episode (seed, policy, cell, outcome, the road's lane geometry).

:func:`load` reads a recording back (every shard verified against the manifest's hash and schema).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from densesumo.errors import UserError

SCHEMA = "densesumo-trajectories/1"
VEHICLE_COLUMNS: dict[str, str] = {
    "episode": "int32", "step": "int16", "vid": "int32", "x": "float32", "y": "float32", "heading": "float32",
    "speed": "float32", "lane": "int8", "yielding": "bool", "p_coop": "float32",
}
"""Per vehicle and step: centre x, y (m), heading (rad), speed (m/s), road lane, yielded to the ego in
that step, the driver's p_c (privileged; NaN for the ego)."""
ACTION_COLUMNS: dict[str, str] = {"episode": "int32", "step": "int16", "u0": "float32", "u1": "float32"}
EPISODE_COLUMNS: dict[str, str] = {
    "episode": "int32", "seed": "int64", "policy": "str", "cell": "str", "control": "str", "outcome": "str",
    "steps": "int16", "strict_success": "bool", "relaxed_success": "bool", "lane_width": "float32",
    "lane0_y": "float32", "lane_end_x": "float32", "target_lane": "int8",
}
TABLES = {"vehicles": VEHICLE_COLUMNS, "actions": ACTION_COLUMNS, "episodes": EPISODE_COLUMNS}
EGO_ID = -1
DT_S = 0.2
"""The step of every recorded episode (the cells keep the scenario default)."""


# --- shard files ----------------------------------------------------------------------------------
def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> str:
    """Write ``arrays`` as a deflated .npz with fixed timestamps (same arrays → same bytes), atomically.

    Returns the file's SHA-256.
    """
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, buf.getvalue())
    digest = sha256(tmp)
    os.replace(tmp, path)
    return digest


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _columns(table: str, rows: dict[str, list]) -> dict[str, np.ndarray]:
    out = {}
    for col, dtype in TABLES[table].items():
        values = rows[col]
        if dtype == "str":
            out[f"{table}/{col}"] = np.array(values, dtype=str) if values else np.zeros(0, dtype="<U1")
        elif values and isinstance(values[0], np.ndarray):
            out[f"{table}/{col}"] = np.concatenate(values).astype(dtype)
        else:
            out[f"{table}/{col}"] = np.array(values, dtype=dtype)
    return out


def shard_name(index: int) -> str:
    return f"shard_{index:05d}.npz"


# --- the recording as a whole -----------------------------------------------------------------------
def _read_manifest(out: Path) -> dict | None:
    path = out / "manifest.json"
    if not path.exists():
        return None
    try:
        m = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise UserError(f"{path} is not valid JSON ({exc}); it is left as it is — record into a new --out") from None
    if m.get("schema") != SCHEMA:
        raise UserError(f"{path}: schema {m.get('schema')!r}, this densesumo reads {SCHEMA!r}")
    return m


def _write_manifest(out: Path, manifest: dict) -> None:
    tmp = out / "manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=1) + "\n")
    os.replace(tmp, out / "manifest.json")


@dataclass(frozen=True)
class Recording:
    manifest: dict
    vehicles: dict[str, np.ndarray]
    actions: dict[str, np.ndarray]
    episodes: dict[str, np.ndarray]


def load_shard(path: Path) -> dict[str, dict[str, np.ndarray]]:
    """The three tables of one shard, checked against the schema."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise UserError(f"{path} is not a readable densesumo shard ({type(exc).__name__}: {exc})") from None
    tables: dict[str, dict[str, np.ndarray]] = {}
    for table, cols in TABLES.items():
        tables[table] = {}
        for col, dtype in cols.items():
            key = f"{table}/{col}"
            if key not in arrays:
                raise UserError(f"{path} has no column {key!r}: not a {SCHEMA} shard")
            a = arrays[key]
            if (dtype == "str" and a.dtype.kind != "U") or (dtype != "str" and a.dtype != np.dtype(dtype)):
                raise UserError(f"{path}: column {key!r} is {a.dtype}, the schema says {dtype}")
            tables[table][col] = a
        lengths = {len(a) for a in tables[table].values()}
        if len(lengths) > 1:
            raise UserError(f"{path}: the columns of {table!r} have different lengths {sorted(lengths)}")
    return tables


def load(out: Path, verify: bool = True) -> Recording:
    """A whole recording (the shards listed in its manifest), each shard's hash checked (``verify``)."""
    out = Path(out)
    manifest = _read_manifest(out)
    if manifest is None:
        raise UserError(f"{out} has no manifest.json: not a densesumo recording (make one with densesumo record)")
    parts: dict[str, list] = {t: [] for t in TABLES}
    for name, meta in manifest["shards"].items():
        path = out / name
        if not path.exists():
            raise UserError(f"{path} is listed in the manifest but missing: run densesumo record again to restore it")
        if verify and sha256(path) != meta["sha256"]:
            raise UserError(f"{path} differs from the file that was recorded (SHA-256 mismatch)")
        for t, cols in load_shard(path).items():
            parts[t].append(cols)
    tables = {t: {c: np.concatenate([p[c] for p in ps]) if ps else np.zeros(0, dtype=_np_dtype(d))
                  for c, d in TABLES[t].items()} for t, ps in parts.items()}
    tables["vehicles"]["t"] = (tables["vehicles"]["step"] * manifest.get("dt_s", DT_S)).astype(np.float32)
    return Recording(manifest, tables["vehicles"], tables["actions"], tables["episodes"])


def _np_dtype(d: str):
    return "<U1" if d == "str" else d


