"""Run (policy, cell, seed) episodes and append each finished one to ``episodes.csv``.

Episodes run in chunks of one (policy, cell) on the batched core: :class:`BatchRunner` plays a chunk's seeds on
K slots of one SUMO (``densesumo.rollout``), one batched forward pass of a neural policy per step for all
slots, and each seed's episode is the single-env runner's (:class:`EpisodeRunner`, ``--slots 1``) bit for bit.

Backends:
- ``local``: a pool of worker processes (one SUMO each, libsumo being one per process). A worker that
  dies loses only the episodes it had under way, which are retried on a fresh worker (twice at most).
- ``ray``: the same chunks as Ray tasks, each on the batched core (``pip install 'densesumo[ray]'``).

Rows are written by the parent process only, one line per finished episode, flushed at once; a rerun
with the same output folder reads the rows already there and runs only the missing episodes, so
nothing is lost or written twice.
"""

from __future__ import annotations

import csv
import io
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

import numpy as np

from densesumo.atomic import write_text
from densesumo.evaluation.experiments import Cell

INFO_COLUMNS = ["outcome", "strict_success", "paper_success", "relaxed_success", "time_to_merge",
                "time_to_success", "min_distance", "max_abs_jerk", "max_abs_accel", "steps", "max_yield_decel",
                "hard_brake", "n_yielders"]
ADDED_COLUMNS = ["collision_class", "ego_at_fault", "shield_intervention_rate", "authors_success",
                 "time_to_paper_success", "time_to_strict_success", "min_distance_paper", "min_distance_merge"]
"""Columns added after the first release (fault attribution; benchmark version 3: every rule from one run)."""
COLUMNS = ["policy", "experiment", "cell", "lanes", "n_vehicles", "drivers", "stop_and_go", "gap_min_m",
           "seed", *INFO_COLUMNS, "wall_s", *ADDED_COLUMNS]


@dataclass(frozen=True)
class Task:
    policy: str
    cell: Cell
    seed: int

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.policy, self.cell.id, str(self.seed))


class EpisodeRunner:
    """The single-env runner (``--slots 1``): episodes one at a time in this process, keeping one env per
    (control, cell) and one object per policy."""

    def __init__(self) -> None:
        self._env = None
        self._env_key: tuple | None = None
        self._policies: dict[str, Any] = {}

    def env_for(self, policy, cell: Cell):
        """The env for ``policy`` (its ``env_options``) and ``cell`` (the last one made is reused; libsumo: one at a
        time)."""
        from densesumo.evaluation.policy import env_options

        options = env_options(policy)
        key = (tuple(options.items()), cell)
        if key != self._env_key:
            from densesumo.env import DenseMergeEnv

            if self._env is not None:
                self._env.close()
            self._env = DenseMergeEnv(**options, **cell.env_kwargs())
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
        env = self.env_for(policy, task.cell)
        t0 = time.perf_counter()
        info = run_episode(policy, env, task.seed)
        return make_row(task.policy, task.cell, task.seed, info, policy, time.perf_counter() - t0)

    def run_chunk(self, tasks: list[Task]) -> Iterator[dict[str, Any]]:
        for t in tasks:
            yield self.run(t)

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None


class PolicyDriver:
    """A policy in every slot of a :class:`~densesumo.rollout.SlotRollout`, turning each ended episode into
    its ``episodes.csv`` row. A policy that is ``shared`` acts for all slots, in one call of its ``act_batch``
    where it has one (told by ``reset_slot(slot, seed)`` where it has one which slot begins an episode, so it
    can keep each slot's past); any other gets an instance per slot."""

    def __init__(self, spec: str, cell: Cell, policies: list[Any]) -> None:
        self.spec, self.cell, self.policies = spec, cell, policies
        self.shared = len(policies) == 1 and getattr(policies[0], "shared", False)
        self._t0: dict[int, float] = {}

    def _policy(self, slot: int):
        return self.policies[0] if self.shared else self.policies[slot]

    def start(self, slot: int, seed: int, obs, env) -> None:
        policy = self._policy(slot)
        if self.shared and hasattr(policy, "reset_slot"):
            policy.reset_slot(slot, seed)
        else:
            policy.reset(seed)
        self._t0[slot] = time.perf_counter()

    def actions(self, obs: dict[str, np.ndarray], envs) -> np.ndarray:
        if self.shared and hasattr(self.policies[0], "act_batch"):
            return self.policies[0].act_batch(obs, envs)
        return np.stack([np.asarray(self._policy(i).act({k: v[i] for k, v in obs.items()}, env), dtype=np.float32)
                         for i, env in enumerate(envs)])

    def observe(self, slot: int, obs, reward: float, done: bool, info: dict, env) -> bool:
        return False

    def finish(self, slot: int, seed: int, info: dict, env) -> dict[str, Any]:
        return make_row(self.spec, self.cell, seed, info, self._policy(slot), time.perf_counter() - self._t0[slot])


def make_row(spec: str, cell: Cell, seed: int, info: dict, policy: Any, wall_s: float) -> dict[str, Any]:
    """The ``episodes.csv`` row of an episode that ended with ``info``."""
    row = {"policy": spec, **{k: v for k, v in cell.to_dict().items() if k in COLUMNS}, "seed": seed}
    stats = policy.episode_stats() if hasattr(policy, "episode_stats") else {}
    for k in (*INFO_COLUMNS, *ADDED_COLUMNS):
        row[k] = stats[k] if k in stats else info.get(k)
    row["wall_s"] = round(wall_s, 4)
    return row


class BatchRunner:
    """Runs chunks of tasks (one policy, one cell each) on ``slots`` scenarios of one SUMO, keeping the last
    rollout (one SUMO) and each policy's instances for the next chunk."""

    def __init__(self, slots: int = 16) -> None:
        self.slots = slots
        self._roll = None
        self._roll_key: tuple | None = None
        self._policies: dict[str, list[Any]] = {}

    def policies(self, spec: str, k: int) -> list[Any]:
        from densesumo.evaluation.policy import make_policy

        have = self._policies.setdefault(spec, [make_policy(spec)])
        if getattr(have[0], "shared", False):
            return have[:1]
        while len(have) < k:
            have.append(make_policy(spec))
        return have[:k]

    def rollout(self, policy, cell: Cell, k: int):
        """``k`` slots of one SUMO for ``policy`` (its ``env_options``) and ``cell``, the last one made reused."""
        from densesumo.evaluation.policy import env_options
        from densesumo.rollout import SlotRollout

        options = env_options(policy)
        key = (tuple(options.items()), cell, k)
        if key != self._roll_key:
            self.close()
            self._roll = SlotRollout(k, **options, **cell.env_kwargs())
            self._roll_key = key
        return self._roll

    def run_chunk(self, tasks: list[Task]) -> Iterator[dict[str, Any]]:
        """The rows of ``tasks`` (all of one policy and one cell), as each episode ends."""
        if not tasks:
            return
        spec, cell = tasks[0].policy, tasks[0].cell
        if any(t.policy != spec or t.cell != cell for t in tasks):
            raise ValueError("a chunk holds tasks of one policy and one cell")
        k = max(1, min(self.slots, len(tasks)))
        policies = self.policies(spec, k)
        roll = self.rollout(policies[0], cell, k)
        for _, row in roll.run([t.seed for t in tasks], PolicyDriver(spec, cell, policies)):
            yield row

    def close(self) -> None:
        if self._roll is not None:
            self._roll.close()
            self._roll, self._roll_key = None, None


def chunks(tasks: list[Task], size: int) -> list[list[Task]]:
    """``tasks`` in chunks of at most ``size`` of one (policy, cell) each, in the tasks' order."""
    groups: dict[tuple[str, Cell], list[Task]] = {}
    for t in tasks:
        groups.setdefault((t.policy, t.cell), []).append(t)
    return [g[i:i + size] for g in groups.values() for i in range(0, len(g), size)]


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
        # a new file beside it, then one rename: a kill during the repair leaves the old file whole
        buf = io.StringIO(newline="")
        w = csv.DictWriter(buf, COLUMNS)
        w.writeheader()
        w.writerows(complete)
        write_text(path, buf.getvalue())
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
def make_runner(slots: int) -> EpisodeRunner | BatchRunner:
    """The batched runner on ``slots`` scenarios per SUMO, or the single-env runner for ``slots == 1``."""
    return EpisodeRunner() if slots <= 1 else BatchRunner(slots)


def _worker(conn, slots: int) -> None:
    runner = make_runner(slots)
    try:
        while True:
            chunk = conn.recv()
            if chunk is None:
                break
            try:
                for row in runner.run_chunk(chunk):
                    conn.send(("row", row))
                conn.send(("done", None))
            except Exception:  # a bad policy spec, a SUMO error: report it, do not die
                conn.send(("error", traceback.format_exc()))
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        pass
    finally:
        runner.close()


def run_local(tasks: list[Task], workers: int, on_row: Callable[[dict], None], max_retries: int = 2,
              on_event: Callable[[str], None] = print, slots: int = 16, chunk: int | None = None) -> None:
    """Run ``tasks`` on ``workers`` processes, in chunks of one (policy, cell) of ``chunk`` tasks (default: four
    waves of ``slots``) on ``slots`` scenarios per SUMO; ``on_row`` gets each finished row in the parent as
    the episode ends. A worker that dies loses the chunk's episodes under way: they run again on a fresh worker."""
    size = chunk or max(1, 4 * slots)
    if workers <= 1:
        runner = make_runner(slots)
        try:
            for c in chunks(tasks, size):
                for row in runner.run_chunk(c):
                    on_row(row)
        finally:
            runner.close()
        return
    ctx = mp.get_context("forkserver")
    pending = list(reversed(chunks(tasks, size)))
    retries: dict[tuple, int] = {}
    procs: list[dict] = []

    def spawn() -> dict:
        parent, child = ctx.Pipe()
        p = ctx.Process(target=_worker, args=(child, slots), daemon=True)
        p.start()
        child.close()
        return {"proc": p, "conn": parent, "chunk": None, "left": set()}

    def feed(w: dict) -> None:
        if pending:
            w["chunk"] = pending.pop()
            w["left"] = {t.key for t in w["chunk"]}
            w["conn"].send(w["chunk"])
        else:
            w["chunk"] = None

    try:
        for _ in range(min(workers, len(pending))):
            w = spawn()
            procs.append(w)
            feed(w)
        while any(w["chunk"] is not None for w in procs):
            busy = [w for w in procs if w["chunk"] is not None]
            ready = wait([w["conn"] for w in busy] + [w["proc"].sentinel for w in busy])
            for w in busy:
                died = False
                if w["conn"] in ready:
                    try:
                        while True:  # every message already there
                            status, payload = w["conn"].recv()
                            if status == "row":
                                on_row(payload)
                                w["left"].discard((payload["policy"], payload["cell"], str(payload["seed"])))
                            elif status == "done":
                                feed(w)
                                break
                            else:
                                raise RuntimeError(f"chunk {w['chunk'][0].key}… failed:\n{payload}")
                            if not w["conn"].poll():
                                break
                    except (EOFError, ConnectionResetError):
                        died = True
                elif w["proc"].sentinel in ready:
                    died = not w["conn"].poll()
                if not died:
                    continue
                # the worker died with episodes under way: run those again on a fresh worker
                left = [t for t in w["chunk"] if t.key in w["left"]]
                key = w["chunk"][0].key
                n = retries.get(key, 0) + 1
                retries[key] = n
                on_event(f"worker {w['proc'].pid} died (exit {w['proc'].exitcode}) with {len(left)} episodes of "
                         f"{key[0]} / {key[1]} under way; retry {n}/{max_retries}")
                if n > max_retries:
                    raise RuntimeError(f"episodes {key}… killed their worker {n} times; giving up")
                w["conn"].close()
                w["proc"].join(timeout=1)
                if left:
                    pending.append(left)
                w.update(spawn())
                feed(w)
    finally:
        for w in procs:
            try:
                w["conn"].send(None)
            except (OSError, BrokenPipeError):
                pass
        for w in procs:
            w["proc"].join(timeout=5)
            if w["proc"].is_alive():
                w["proc"].kill()


def run_ray(tasks: list[Task], on_row: Callable[[dict], None], address: str | None = None,
            num_cpus: int | None = None, slots: int = 16, chunk: int | None = None) -> None:
    """The same chunks as Ray tasks, each on the batched core (one SUMO of ``slots`` scenarios per Ray task)."""
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("the ray backend needs Ray: pip install 'densesumo[ray]'") from exc
    if not ray.is_initialized():
        # no address: a new cluster on this machine ("local"), not one a `ray start` may have left running
        kwargs: dict[str, Any] = {"address": address} if address else {"address": "local", "num_cpus": num_cpus}
        from densesumo.evaluation.policy import TRUST_MODEL_FILES

        if os.environ.get(TRUST_MODEL_FILES) == "1":  # --trust-model-files reaches the cluster's workers too
            kwargs["runtime_env"] = {"env_vars": {TRUST_MODEL_FILES: "1"}}
        ray.init(include_dashboard=False, log_to_driver=False, **kwargs)

    @ray.remote(max_retries=2)
    def run_chunk(chunk_tasks: list[Task]) -> list[dict]:
        runner = make_runner(slots)
        try:
            return list(runner.run_chunk(chunk_tasks))
        finally:
            runner.close()

    refs = [run_chunk.remote(c) for c in chunks(tasks, chunk or max(1, 4 * slots))]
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
