"""Run (policy, cell, seed) episodes and append each finished one to ``episodes.csv``.

Backends:
- ``local``: a pool of worker processes (one SUMO each, libsumo being one per process). A worker that
  dies loses only its current episode, which is retried on a fresh worker (twice at most).
- ``ray``: the same episodes as Ray tasks (``pip install 'densesumo[ray]'``).

Rows are written by the parent process only, one line per finished episode, flushed at once; a rerun
with the same output folder reads the rows already there and runs only the missing episodes, so
nothing is lost or written twice.
"""

from __future__ import annotations

import csv
import math
import multiprocessing as mp
import os
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any

from densesumo.evaluation.experiments import Cell

INFO_COLUMNS = ["outcome", "strict_success", "paper_success", "relaxed_success", "time_to_merge",
                "time_to_success", "min_distance", "max_abs_jerk", "max_abs_accel", "steps", "max_yield_decel",
                "hard_brake", "n_yielders"]
ADDED_COLUMNS = ["collision_class", "ego_at_fault", "shield_intervention_rate"]
"""Columns added after the calibration release; a file without them is widened (empty cells), not refused."""
COLUMNS = ["policy", "experiment", "cell", "lanes", "n_vehicles", "drivers", "stop_and_go", "gap_min_m",
           "seed", *INFO_COLUMNS, "wall_s", *ADDED_COLUMNS]
KEY = ("policy", "cell", "seed")


@dataclass(frozen=True)
class Task:
    policy: str
    cell: Cell
    seed: int

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.policy, self.cell.id, str(self.seed))


class EpisodeRunner:
    """Runs episodes in this process, keeping one env per (control, cell) and one object per policy."""

    def __init__(self) -> None:
        self._env = None
        self._env_key: tuple | None = None
        self._policies: dict[str, Any] = {}

    def env_for(self, control: str, cell: Cell):
        """The env for ``control`` and ``cell`` (the last one made is reused; libsumo: one at a time)."""
        key = (control, cell)
        if key != self._env_key:
            from densesumo.env import DenseMergeEnv

            if self._env is not None:
                self._env.close()
            self._env = DenseMergeEnv(control=control, **cell.env_kwargs())
            self._env_key = key
        return self._env

    def policy(self, spec: str):
        """The policy of ``spec``, made once."""
        from densesumo.evaluation.policy import make_policy

        if spec not in self._policies:
            self._policies[spec] = make_policy(spec)
        return self._policies[spec]

    def run(self, task: Task) -> dict[str, Any]:
        from densesumo.evaluation.policy import run_episode

        policy = self.policy(task.policy)
        env = self.env_for(policy.control, task.cell)
        t0 = time.perf_counter()
        info = run_episode(policy, env, task.seed)
        row = {"policy": task.policy, **{k: v for k, v in task.cell.to_dict().items() if k in COLUMNS},
               "seed": task.seed}
        stats = policy.episode_stats() if hasattr(policy, "episode_stats") else {}
        for k in (*INFO_COLUMNS, *ADDED_COLUMNS):
            row[k] = stats[k] if k in stats else info.get(k)
        row["wall_s"] = round(time.perf_counter() - t0, 4)
        return row

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None


# --- the output file ------------------------------------------------------------------------------
class IncompatibleResults(ValueError):
    """An ``episodes.csv`` written with other columns (an older densesumo): never rewritten."""


def read_rows(path: Path, repair: bool = True) -> list[dict[str, str]]:
    """Rows of ``episodes.csv``; a torn last line (a killed run) is dropped from the file (``repair``;
    only the process that holds the folder's lock may repair: a reader must not rewrite a file that
    another process is appending to).

    A file whose header is not this version's columns is refused (:class:`IncompatibleResults`) and
    left as it is: its rows were measured by another version and must not be mixed in or lost.
    """
    if not path.exists():
        return []
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    header = lines[0].rstrip("\r\n").split(",") if lines else COLUMNS
    older = len(COLUMNS) - len(ADDED_COLUMNS) <= len(header) < len(COLUMNS) and header == COLUMNS[:len(header)]
    if header != COLUMNS and not older:
        raise IncompatibleResults(
            f"{path} was written by another densesumo version (columns {lines[0].strip()!r}); it is left "
            f"untouched — evaluate into a new --out folder"
        )
    good = [ln for ln in lines if ln.endswith("\n")]
    rows = list(csv.DictReader(good))
    complete = [r for r in rows if None not in r.values() and len(r) == len(header)]
    if older:  # the columns added since: empty for these rows, which are kept as they are
        complete = [{**r, **{k: "" for k in COLUMNS if k not in r}} for r in complete]
    if repair and (older or len(good) != len(lines) or len(complete) != len(rows)):
        with path.open("w", newline="") as f:
            w = csv.DictWriter(f, COLUMNS)
            w.writeheader()
            w.writerows(complete)
    return complete


class RowWriter:
    def __init__(self, path: Path) -> None:
        new = not path.exists() or path.stat().st_size == 0
        self.f = path.open("a", newline="")
        self.w = csv.DictWriter(self.f, COLUMNS)
        if new:
            self.w.writeheader()
            self.f.flush()

    def write(self, row: dict[str, Any]) -> None:
        self.w.writerow({k: _fmt(row.get(k)) for k in COLUMNS})
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self) -> None:
        self.f.close()


def _fmt(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return v


# --- backends -------------------------------------------------------------------------------------
def _worker(conn) -> None:
    runner = EpisodeRunner()
    try:
        while True:
            task = conn.recv()
            if task is None:
                break
            try:
                conn.send(("ok", runner.run(task)))
            except Exception:  # a bad policy spec, a SUMO error: report it, do not die
                conn.send(("error", traceback.format_exc()))
    except (EOFError, KeyboardInterrupt):
        pass
    finally:
        runner.close()


def run_local(tasks: list[Task], workers: int, on_row: Callable[[dict], None], max_retries: int = 2,
              on_event: Callable[[str], None] = print) -> None:
    """Run ``tasks`` on ``workers`` processes; ``on_row`` gets each finished row in the parent."""
    if workers <= 1:
        runner = EpisodeRunner()
        try:
            for t in tasks:
                on_row(runner.run(t))
        finally:
            runner.close()
        return
    ctx = mp.get_context("forkserver")
    pending = list(reversed(tasks))
    retries: dict[tuple, int] = {}
    slots: list[dict] = []

    def spawn() -> dict:
        parent, child = ctx.Pipe()
        p = ctx.Process(target=_worker, args=(child,), daemon=True)
        p.start()
        child.close()
        return {"proc": p, "conn": parent, "task": None}

    def feed(slot: dict) -> None:
        if pending:
            slot["task"] = pending.pop()
            slot["conn"].send(slot["task"])
        else:
            slot["task"] = None

    try:
        for _ in range(min(workers, len(tasks))):
            s = spawn()
            slots.append(s)
            feed(s)
        while any(s["task"] is not None for s in slots):
            busy = [s for s in slots if s["task"] is not None]
            ready = wait([s["conn"] for s in busy] + [s["proc"].sentinel for s in busy])
            for s in busy:
                if s["conn"] in ready:
                    try:
                        status, payload = s["conn"].recv()
                    except (EOFError, ConnectionResetError):
                        status, payload = "died", None
                    if status == "ok":
                        on_row(payload)
                        feed(s)
                        continue
                    if status == "error":
                        raise RuntimeError(f"episode {s['task'].key} failed:\n{payload}")
                elif s["proc"].sentinel not in ready:
                    continue
                # the worker died with a task in hand: retry it on a fresh worker
                task = s["task"]
                n = retries.get(task.key, 0) + 1
                retries[task.key] = n
                on_event(f"worker {s['proc'].pid} died (exit {s['proc'].exitcode}) during {task.key}; "
                         f"retry {n}/{max_retries}")
                if n > max_retries:
                    raise RuntimeError(f"episode {task.key} killed its worker {n} times; giving up")
                s["conn"].close()
                s["proc"].join(timeout=1)
                pending.append(task)
                new = spawn()
                s.update(new)
                feed(s)
    finally:
        for s in slots:
            try:
                s["conn"].send(None)
            except (OSError, BrokenPipeError):
                pass
        for s in slots:
            s["proc"].join(timeout=5)
            if s["proc"].is_alive():
                s["proc"].kill()


def run_ray(tasks: list[Task], on_row: Callable[[dict], None], address: str | None = None,
            num_cpus: int | None = None, chunk: int = 10) -> None:
    """The same episodes as Ray tasks, one chunk of tasks per Ray task (one SUMO per Ray worker)."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("the ray backend needs Ray: pip install 'densesumo[ray]'") from exc
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"address": address} if address else {"num_cpus": num_cpus}
        ray.init(include_dashboard=False, log_to_driver=False, **kwargs)

    @ray.remote(max_retries=2)
    def run_chunk(chunk_tasks: list[Task]) -> list[dict]:
        runner = EpisodeRunner()
        try:
            return [runner.run(t) for t in chunk_tasks]
        finally:
            runner.close()

    refs = [run_chunk.remote(tasks[i:i + chunk]) for i in range(0, len(tasks), chunk)]
    while refs:
        done, refs = ray.wait(refs, num_returns=1)
        for row in ray.get(done[0]):
            on_row(row)


def plan_tasks(policies: Iterable[str], cells: Iterable[Cell], seeds: Iterable[int]) -> Iterator[Task]:
    seeds = list(seeds)
    for cell in cells:
        for p in policies:
            for s in seeds:
                yield Task(p, cell, s)
