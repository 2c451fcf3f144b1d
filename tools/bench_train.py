#!/usr/bin/env python3
"""Training throughput of the backends, side by side: env steps/s of ``densesumo train`` (update included).

    python tools/bench_train.py --backends batched ray --steps 16384 --repeats 3
    python tools/bench_train.py --base fb195d3 --backends batched --steps 16384 --repeats 5

``--base COMMIT`` adds a first side: ``--backend batched`` as that commit has it, run from a temporary git
worktree of it with this environment's packages (the ratios are then against that commit's code).

Each run is ``densesumo train --preset PRESET --total-steps STEPS`` in a fresh process and a temporary run
folder, without validation or periodic checkpoints, and reports the rate ``densesumo train`` prints for the
segment (SB3's learning loop from its first step to its last: rollouts and PPO updates; not the start-up of
the workers or of Ray). The backends run alternately, so a drift of this VM's speed hits each alike; the
median of each and its ratio to the first backend's are printed.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

RATE = re.compile(r"(\d+) steps, (\d+) env steps/s this segment")


def run(backend: str, preset: str, steps: int, extra: list[str], tree: str | None = None) -> float:
    with tempfile.TemporaryDirectory(prefix="densesumo_bench_train_") as tmp:
        cmd = [sys.executable, "-m", "densesumo", "train", "--preset", preset, "--total-steps", str(steps),
               "--eval-every", str(10**9), "--checkpoint-every", str(10**9), "--backend", backend,
               "--run-dir", str(Path(tmp) / "run"), *extra]
        out = subprocess.run(cmd, capture_output=True, text=True, cwd=tree)  # (-m: the tree's package first)
        m = RATE.findall(out.stdout)
        if out.returncode != 0 or not m:
            tail = out.stdout[-1500:] + out.stderr[-1500:]
            sys.exit(f"bench_train: {backend} failed (exit {out.returncode}):\n{tail}")
        return float(m[-1][1])


@contextlib.contextmanager
def worktree(commit: str):
    """A temporary detached git worktree of ``commit`` (removed after)."""
    root = Path(__file__).resolve().parents[1]
    path = Path(tempfile.mkdtemp(prefix="densesumo_bench_base_")) / "tree"
    made = subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(path), commit],
                          capture_output=True, text=True)
    if made.returncode != 0:
        sys.exit(f"bench_train: --base {commit}: {made.stderr.strip()}")
    try:
        yield str(path)
    finally:
        subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(path)], capture_output=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--backends", nargs="+", default=["batched", "ray"], choices=["batched", "ray"])
    p.add_argument("--preset", default="paper-e1")
    p.add_argument("--steps", type=int, default=16384)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--workers", type=int, default=2, help="--processes / --actors of each backend")
    p.add_argument("--variants", nargs="*", default=[], metavar="NAME=ARGS",
                   help="extra sides of the batched backend, e.g. 'threads2=--update-threads 2'")
    p.add_argument("--base", metavar="COMMIT", help="a first side: --backend batched at this commit (a git worktree)")
    args = p.parse_args(argv)
    sides: dict[str, tuple[str, list[str], str | None]] = {}
    with contextlib.ExitStack() as stack:
        if args.base:
            sides[args.base] = ("batched", ["--processes", str(args.workers)], stack.enter_context(worktree(args.base)))
        for b in args.backends:
            sides[b] = (b, {"batched": ["--processes", str(args.workers)], "ray": ["--actors", str(args.workers)]}[b],
                        None)
        for v in args.variants:
            name, _, more = v.partition("=")
            sides[name] = ("batched", ["--processes", str(args.workers), *more.split()], None)
        rates: dict[str, list[float]] = {name: [] for name in sides}
        for r in range(args.repeats):
            for name, (backend, extra, tree) in sides.items():
                rates[name].append(run(backend, args.preset, args.steps, extra, tree))
                print(f"round {r + 1}: {name} {rates[name][-1]:.0f} env steps/s", flush=True)
    first_name = next(iter(sides))
    first = statistics.median(rates[first_name])
    print(f"\n{args.preset}, {args.steps} steps a run, {args.repeats} runs each, alternating")
    print("| side | env steps/s (each run) | median | median / " + first_name + " |")
    print("|---|---|---|---|")
    for b, rs in rates.items():
        med = statistics.median(rs)
        print(f"| {b} | {' · '.join(f'{x:.0f}' for x in rs)} | {med:.0f} | {med / first:.2f}× |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
