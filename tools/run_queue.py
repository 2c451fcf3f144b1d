#!/usr/bin/env python3
"""Run a queue of training runs that spans sessions: start, resume or skip each, a few at a time.

    python tools/run_queue.py runs/queue.txt --parallel 2     # runs the queue; SIGTERM stops it, checkpointed
    python tools/run_queue.py runs/queue.txt --status         # each run: done / stopped at N steps / not started
    python tools/run_queue.py runs/queue.txt --files          # what to commit of each run (git add -f …)

The queue file has one run per line, ``<run folder> <densesumo train arguments>`` (``#`` starts a comment):

    runs/abl-paper-e1  --preset paper-e1 --seed 3 --init-from models/paper-e1/model.zip --total-steps 2000000

In order, each run is skipped if finished (its ``model.zip`` is there), resumed (``densesumo train --resume``)
if its folder has a ``config.json``, else started with its arguments; ``--parallel`` of them at once, each
logging to ``<run folder>.log`` (``.resume<k>.log`` for its k-th resumed segment, as ``runs/README.md`` has
them). A run whose folder another ``densesumo train`` holds is left to it. The file is read again whenever a
slot is free, so a run appended while the queue runs is taken in turn (each run starts at most once a call).
SIGTERM or Ctrl-C stops every run it started with a checkpoint (the trainer's own SIGTERM handling) and waits
for them, so a session's end loses at most the rollout under way; the next session runs the same command to go
on.
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from densesumo.errors import UserError
from densesumo.evaluation.lock import FolderLock
from training.train import _checkpoints

TRAIN = [sys.executable, "-m", "densesumo", "train"]


class QueueError(ValueError):
    """A queue file that cannot be run; the message names the file and the line."""


@dataclass
class Entry:
    run: Path
    args: list[str]


def read_queue(path: Path) -> list[Entry]:
    entries, seen = [], set()
    for n, line in enumerate(path.read_text().splitlines(), start=1):
        words = shlex.split(line, comments=True)
        if not words:
            continue
        run = Path(words[0])
        if run in seen:
            raise QueueError(f"{path}:{n}: {run} is queued twice")
        if "--run-dir" in words or "--resume" in words:
            raise QueueError(f"{path}:{n}: the first word is the run folder; drop --run-dir / --resume")
        seen.add(run)
        entries.append(Entry(run, words[1:]))
    return entries


def _steps(run: Path) -> int:
    """Steps of a run's newest checkpoint (0 if none)."""
    found = _checkpoints(run)
    return found[0][2] if found else 0


def _target(e: Entry) -> int | None:
    cfg = e.run / "config.json"
    if cfg.is_file():
        return int(json.loads(cfg.read_text())["config"]["total_steps"])
    if "--total-steps" in e.args:
        return int(e.args[e.args.index("--total-steps") + 1])
    return None


def status(e: Entry) -> str:
    if (e.run / "model.zip").is_file():
        return "done"
    if (e.run / "config.json").is_file():
        where = "running" if _held(e.run) else "stopped"
        return f"{where}, newest checkpoint {_steps(e.run):,} of {_target(e) or 0:,} steps"
    return "not started"


def _segment_log(run: Path) -> Path:
    """``<run>.log`` for the first segment, ``<run>.resume<k>.log`` for the k-th resumed one."""
    k = len(list(run.glob("resume*.json"))) if run.is_dir() else 0
    if not (run / "config.json").is_file():
        return run.with_name(run.name + ".log")
    return run.with_name(f"{run.name}.resume{k + 1}.log")


def _held(run: Path) -> bool:
    """Whether another process holds the run folder's lock (a ``densesumo train`` of it)."""
    if not (run / ".lock").is_file():
        return False
    try:
        FolderLock(run).acquire().release()
    except UserError:
        return True
    return False


def command(e: Entry) -> list[str]:
    if (e.run / "config.json").is_file():
        return [*TRAIN, "--resume", str(e.run)]
    return [*TRAIN, *e.args, "--run-dir", str(e.run)]


def files(e: Entry) -> list[Path]:
    """What to commit of a run: the final model (or the newest checkpoint) with its normaliser, and the logs."""
    run = e.run
    out = [p for p in (run / "model.zip", run / "vecnormalize.json") if p.is_file()]
    found = _checkpoints(run) if not out else []
    if found:
        model, norm, _ = found[0]
        out = [p for p in (model, norm) if p.is_file()]
    logs = ["config.json", "progress.csv", "monitor.csv", "eval.csv", "resume*.json", "resume*.monitor.csv"]
    out += [p for pattern in logs for p in sorted(run.glob(pattern))]
    out += sorted(run.parent.glob(f"{run.name}.log")) + sorted(run.parent.glob(f"{run.name}.resume*.log"))
    return out


def run_queue(path: Path, parallel: int, poll_s: float = 5.0) -> int:
    running: dict[Path, tuple[subprocess.Popen, Entry]] = {}
    started: set[Path] = set()  # each run starts (or is skipped as held) at most once a call
    stopping, error = False, ""

    def stop(signum, frame):
        nonlocal stopping
        stopping = True
        for proc, _ in running.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)

    def pending() -> list[Entry]:
        """The queue's runs not finished and not yet started by this call, from the file as it is now."""
        nonlocal error
        try:
            entries = read_queue(path)
        except (QueueError, OSError) as exc:  # edited into a bad state while it runs: go on with the runs under way
            if str(exc) != error:
                print(f"{time.strftime('%H:%M:%S')} {exc}; no new run starts until the file is mended", flush=True)
            error = str(exc)
            return []
        error = ""
        return [e for e in entries if e.run not in started and status(e) != "done"]

    handlers = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    failed = 0
    try:
        while not stopping:
            for run, (proc, e) in list(running.items()):
                if proc.poll() is not None:
                    del running[run]
                    failed += proc.returncode != 0 and not stopping
                    print(f"{time.strftime('%H:%M:%S')} {e.run}: exit {proc.returncode} — {status(e)}", flush=True)
            todo = pending() if len(running) < parallel else []
            while todo and len(running) < parallel and not stopping:
                e = todo.pop(0)
                started.add(e.run)
                if _held(e.run):
                    print(f"{time.strftime('%H:%M:%S')} {e.run}: being trained by another process; skipped",
                          flush=True)
                    continue
                log = _segment_log(e.run)
                cmd = command(e)
                print(f"{time.strftime('%H:%M:%S')} {e.run}: {status(e)}; {shlex.join(cmd[2:])} > {log}", flush=True)
                with log.open("a") as f:
                    running[e.run] = (subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT), e)
            if not running and not todo:
                break
            time.sleep(poll_s)
        for proc, e in running.values():  # stopped: each run checkpoints on its SIGTERM; wait for them
            proc.wait()
            print(f"{time.strftime('%H:%M:%S')} {e.run}: exit {proc.returncode} — {status(e)}", flush=True)
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    return 1 if failed or error else 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("queue", type=Path)
    p.add_argument("--parallel", type=int, default=1, help="runs at once (default 1)")
    p.add_argument("--status", action="store_true", help="print each run's state and exit")
    p.add_argument("--files", action="store_true", help="print what to commit of each run and exit")
    a = p.parse_args(argv)
    if not a.queue.is_file():
        raise SystemExit(f"{a.queue}: not found")
    if a.parallel < 1:
        raise SystemExit(f"--parallel {a.parallel}: must be at least 1")
    try:
        entries = read_queue(a.queue)
    except QueueError as exc:
        raise SystemExit(str(exc)) from None
    if a.status:
        for e in entries:
            print(f"{e.run}: {status(e)}")
        return 0
    if a.files:
        print("\n".join(str(f) for e in entries for f in files(e)))
        return 0
    return run_queue(a.queue, a.parallel)


if __name__ == "__main__":
    sys.exit(main())
