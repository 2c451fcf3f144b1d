"""``densesumo record``: seeded episodes of densesumo traffic written as a trajectory dataset
(``densesumo.prediction.dataset`` has the format and :func:`~densesumo.prediction.dataset.load`).

Episode ``k`` of a recording has seed ``RECORD_SEED_BASE + k`` (disjoint from training, tuning, validation
and evaluation seeds: ``densesumo.seeds``), ego policy ``policies[k % P]`` and scenario cell
``cells[(k // shard_size) % C]``, so every shard is a pure function of the recording's configuration and
its index: a resumed recording writes the same bytes as an uninterrupted one.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from densesumo import BENCHMARK_VERSION
from densesumo.errors import UserError
from densesumo.evaluation.experiments import DRIVERS, Cell, paper_tables
from densesumo.evaluation.lock import FolderLock
from densesumo.prediction.dataset import (
    ACTION_COLUMNS,
    DT_S,
    EGO_ID,
    EPISODE_COLUMNS,
    SCHEMA,
    TABLES,
    VEHICLE_COLUMNS,
    _columns,
    _read_manifest,
    _write_manifest,
    sha256,
    shard_name,
    write_npz,
)
from densesumo.seeds import RECORD_SEED_BASE

DEFAULT_POLICIES = ("probe", "mpc:3,0.25,2", "ppo:models/paper-e1/model.zip", "ppo:models/paper-e2/model.zip")


@dataclass(frozen=True)
class RecordConfig:
    episodes: int
    policies: tuple[str, ...]
    cells: tuple[str, ...]
    """Cell ids (``E1/mixed/N60/gap0.5/L3``, as ``densesumo evaluate`` names them)."""
    shard_size: int = 20
    seed_base: int = RECORD_SEED_BASE

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise UserError(f"--episodes {self.episodes}: record at least one episode")
        if self.shard_size < 1:
            raise UserError(f"--shard-size {self.shard_size}: at least one episode per shard")
        if not self.policies:
            raise UserError("--policies: give at least one ego policy")
        if not self.cells:
            raise UserError("--cells: give at least one scenario cell")
        for c in self.cells:
            parse_cell(c)

    @property
    def n_shards(self) -> int:
        return -(-self.episodes // self.shard_size)

    def episode_plan(self, k: int) -> tuple[int, str, str]:
        """(seed, policy, cell id) of episode ``k``."""
        return (self.seed_base + k, self.policies[k % len(self.policies)],
                self.cells[(k // self.shard_size) % len(self.cells)])

    def to_dict(self) -> dict[str, Any]:
        return {"episodes": self.episodes, "policies": list(self.policies), "cells": list(self.cells),
                "shard_size": self.shard_size, "seed_base": self.seed_base}


def parse_cell(cell_id: str) -> Cell:
    """A :class:`~densesumo.evaluation.experiments.Cell` from its id, e.g. ``E2/mixed/N60/gap0.5/L3``."""
    parts = cell_id.split("/")
    try:
        e, d, n, g, lanes = parts
        if e not in ("E1", "E2") or d not in DRIVERS or not n.startswith("N") or not g.startswith("gap") \
                or not lanes.startswith("L"):
            raise ValueError
        return Cell(e, d, int(n[1:]), float(g[3:]), int(lanes[1:]))
    except ValueError:
        raise UserError(f"cell {cell_id!r}: expected EXPERIMENT/DRIVERS/N<n>/gap<m>/L<lanes>, "
                        f"e.g. E2/mixed/N60/gap0.5/L3 (drivers: {', '.join(DRIVERS)})") from None


def default_cells() -> tuple[str, ...]:
    return tuple(c.id for c in paper_tables())


class _Recorder:
    """Runs a shard's episodes in this process, with the evaluation runner's env and policy caches."""

    def __init__(self, cfg: RecordConfig) -> None:
        from densesumo.evaluation.runner import EpisodeRunner

        self.cfg = cfg
        self._runner = EpisodeRunner()

    def shard(self, index: int) -> dict[str, np.ndarray]:
        veh: dict[str, list] = {c: [] for c in VEHICLE_COLUMNS}
        act: dict[str, list] = {c: [] for c in ACTION_COLUMNS}
        eps: dict[str, list] = {c: [] for c in EPISODE_COLUMNS}
        cfg = self.cfg
        for k in range(index * cfg.shard_size, min((index + 1) * cfg.shard_size, cfg.episodes)):
            seed, spec, cell = cfg.episode_plan(k)
            policy = self._runner.policy(spec)
            env = self._runner.env_for(policy, parse_cell(cell))
            policy.reset(seed)
            obs, info = env.reset(seed=seed)
            codes: dict[str, int] = {}
            step = 0
            while True:
                snap = env.unwrapped.snapshot()
                self._add_vehicles(veh, k, step, snap, codes)
                action = policy.act(obs, env)
                if policy.control != "sumo":
                    u0, u1 = env.unwrapped.action_to_controls(np.asarray(action, dtype=np.float32))
                    for c, v in zip(ACTION_COLUMNS, (k, step, u0, u1), strict=True):
                        act[c].append(v)
                obs, _, term, trunc, info = env.step(action)
                step += 1
                if term or trunc:
                    break
            self._add_vehicles(veh, k, step, env.unwrapped.snapshot(), codes)
            road = snap.road
            row = (k, seed, spec, cell, policy.control, str(info.get("outcome")), step,
                   bool(info.get("strict_success")), bool(info.get("relaxed_success")), road.lane_width,
                   road.lane_centers[0], road.lane_end_x, road.target_lane)
            for c, v in zip(EPISODE_COLUMNS, row, strict=True):
                eps[c].append(v)
        return {**_columns("vehicles", veh), **_columns("actions", act), **_columns("episodes", eps)}

    @staticmethod
    def _add_vehicles(veh: dict[str, list], episode: int, step: int, snap, codes: dict[str, int]) -> None:
        v, e = snap.vehicles, snap.ego
        n = len(v)
        vid = np.fromiter((codes.setdefault(i, len(codes)) for i in v.id.tolist()), dtype=np.int32, count=n)
        cols = {
            "episode": np.full(n + 1, episode), "step": np.full(n + 1, step),
            "vid": np.append(np.int32(EGO_ID), vid), "x": np.append(e.x, v.x), "y": np.append(e.y, v.y),
            "heading": np.append(e.heading, v.heading), "speed": np.append(e.speed, v.speed),
            "lane": np.append(e.lane, v.lane), "yielding": np.append(False, v.yielding),
            "p_coop": np.append(np.nan, v.p_coop),
        }
        for c, a in cols.items():
            veh[c].append(a)

    def close(self) -> None:
        self._runner.close()


_WORKER: _Recorder | None = None


def _work(args: tuple[dict, int, str], recorder: _Recorder | None = None) -> tuple[int, str, int, int, float]:
    """Record one shard (in a pool worker, with the worker's own recorder, or with ``recorder``)."""
    global _WORKER
    cfg_dict, index, out = args
    if recorder is None:
        cfg = RecordConfig(**{**cfg_dict, "policies": tuple(cfg_dict["policies"]),
                              "cells": tuple(cfg_dict["cells"])})
        if _WORKER is None or _WORKER.cfg != cfg:
            _WORKER = _Recorder(cfg)
        recorder = _WORKER
    t0 = time.perf_counter()
    arrays = recorder.shard(index)
    path = Path(out) / shard_name(index)
    digest = write_npz(path, arrays)
    return index, digest, len(arrays["vehicles/x"]), len(arrays["episodes/seed"]), time.perf_counter() - t0


def record(cfg: RecordConfig, out: Path, workers: int = 1, log=print) -> dict:
    """Record (or finish recording) ``cfg`` into ``out``, holding its lock; returns the manifest."""
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: is a file, not a folder; choose a folder")
    out.mkdir(parents=True, exist_ok=True)
    with FolderLock(out, "densesumo record", "--out"):
        return _record(cfg, out, workers, log)


def _record(cfg: RecordConfig, out: Path, workers: int, log) -> dict:
    from densesumo.provenance import check_benchmark_version, git_commit, package_versions

    manifest = _read_manifest(out)
    if manifest is None:
        if any(p.name != ".lock" for p in out.iterdir()):
            raise UserError(f"{out} exists and holds files but no manifest.json: record into a new --out folder")
        manifest = {"schema": SCHEMA, "benchmark_version": BENCHMARK_VERSION, "config": cfg.to_dict(), "dt_s": DT_S,
                    "seeds": f"{cfg.seed_base} + k for episode k < {cfg.episodes}", "commit": git_commit(),
                    "versions": package_versions(), "columns": {t: c for t, c in TABLES.items()},
                    "shards": {}}
    else:
        check_benchmark_version(manifest.get("benchmark_version"), str(out), "record into a new --out folder")
    if manifest["config"] != cfg.to_dict():
        diff = sorted(k for k in cfg.to_dict() if manifest["config"].get(k) != cfg.to_dict()[k])
        raise UserError(f"{out} holds a recording with other settings ({', '.join(diff)} differ): resume it with "
                        f"the same options or record into a new --out folder")
    done = manifest["shards"]
    for name, meta in list(done.items()):  # a shard whose file is missing or changed is recorded again
        path = out / name
        if not path.exists() or sha256(path) != meta["sha256"]:
            log(f"{name}: missing or changed since it was recorded; recording it again")
            del done[name]
    todo = [i for i in range(cfg.n_shards) if shard_name(i) not in done]
    if not todo:
        log(f"{out}: all {cfg.n_shards} shards recorded ({cfg.episodes} episodes)")
        return manifest
    log(f"recording {len(todo)} of {cfg.n_shards} shards ({cfg.shard_size} episodes each) into {out} "
        f"with {workers} worker(s)")
    t0 = time.perf_counter()
    args = [(cfg.to_dict(), i, str(out)) for i in todo]
    local = pool = None
    if workers <= 1:  # in this process, closing its env at the end (libsumo: one simulation per process)
        local = _Recorder(cfg)
        results = (_work(a, local) for a in args)
    else:
        pool = mp.get_context("spawn").Pool(workers)
        results = pool.imap_unordered(_work, args)
    try:
        for n_done, (index, digest, rows, n_eps, wall) in enumerate(results, start=1):
            done[shard_name(index)] = {"sha256": digest, "rows": rows, "episodes": n_eps,
                                       "first_episode": index * cfg.shard_size, "wall_s": round(wall, 2)}
            manifest["shards"] = dict(sorted(done.items()))
            _write_manifest(out, manifest)
            elapsed = time.perf_counter() - t0
            eta = elapsed / n_done * (len(todo) - n_done)
            log(f"[{n_done}/{len(todo)}] {shard_name(index)}: {n_eps} episodes, {rows} rows, {wall:.0f} s "
                f"(elapsed {elapsed / 60:.1f} min, about {eta / 60:.1f} min left)")
    finally:
        if pool is not None:
            pool.terminate()
        if local is not None:
            local.close()
    return manifest


# --- the command ----------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="densesumo record", description=(
        "Record seeded episodes of densesumo traffic (every vehicle's state per step and the ego's actions) "
        "as NPZ shards with a manifest. Resumable: run the same command again to finish a recording."))
    p.add_argument("--out", type=Path, required=True, help="recording folder (created; resumed if it exists)")
    p.add_argument("--episodes", type=int, default=400)
    p.add_argument("--policies", nargs="+", default=list(DEFAULT_POLICIES),
                   help="ego policies, cycled over episodes (densesumo evaluate's specs; default: %(default)s)")
    p.add_argument("--cells", nargs="+", default=None,
                   help="scenario cells, cycled over shards (default: the six paper-tables cells)")
    p.add_argument("--shard-size", type=int, default=20, help="episodes per shard")
    p.add_argument("--workers", type=int, default=max(1, min(2, os.cpu_count() or 1)))
    p.add_argument("--trust-model-files", action="store_true",
                   help="let sb3:PATH unpickle a stable-baselines3 model file from elsewhere (densesumo evaluate)")
    args = p.parse_args(argv)
    if args.trust_model_files:
        from densesumo.evaluation.policy import TRUST_MODEL_FILES

        os.environ[TRUST_MODEL_FILES] = "1"  # inherited by the workers
    if args.workers < 1:
        raise UserError(f"--workers {args.workers}: must be at least 1")
    if args.out.exists() and not args.out.is_dir():
        raise UserError(f"--out {args.out}: is a file, not a folder; choose a folder")
    cfg = RecordConfig(args.episodes, tuple(args.policies), tuple(args.cells or default_cells()), args.shard_size)
    for spec in cfg.policies:  # fail here, not in a worker: a missing model, a typo
        from densesumo.evaluation.policy import make_policy

        make_policy(spec)
    t0 = time.perf_counter()
    manifest = record(cfg, args.out, args.workers, log=lambda s: print(s, file=sys.stderr, flush=True))
    rows = sum(m["rows"] for m in manifest["shards"].values())
    print(f"{args.out}: {cfg.episodes} episodes, {len(manifest['shards'])} shards, {rows} vehicle rows "
          f"({(time.perf_counter() - t0) / 60:.1f} min)")
    return 0
