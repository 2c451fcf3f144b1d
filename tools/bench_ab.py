#!/usr/bin/env python3
"""A/B of the vector env's speed: a git commit against the working tree, in interleaved runs.

    python tools/bench_ab.py --base 9dcbf39                 # K = 16, 12 runs of each, 9600 scenario-steps
    python tools/bench_ab.py --base main~5 --k 1 --runs 8   # K = 1: the single env's path

This VM's speed drifts by up to 2× within minutes, so one run of each side says little: the two sides run
alternately in fresh processes (``--base`` from a temporary ``git worktree``, the working tree as it is),
each timing ``DenseMergeVec-v0`` with random actions (``time.process_time``, after 50 warm-up steps), and
the minimum and the median of each side are compared. ``--k 0`` times the single env instead.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_TIMER = """
import sys, time
import numpy as np
k, steps = int(sys.argv[1]), int(sys.argv[2])
rng = np.random.default_rng(0)
if k == 0:
    from densesumo.env import DenseMergeEnv
    env = DenseMergeEnv()
    env.reset(seed=0)
    def step(a):
        *_, te, tr, _ = env.step(a[0])
        if te or tr:
            env.reset()
    n, width = steps, 1
else:
    from densesumo.vector import DenseMergeVecEnv
    env = DenseMergeVecEnv(k)
    env.reset(seed=0)
    step = env.step
    n, width = steps // k, k
acts = rng.uniform(-1, 1, (n + 50, max(width, 1), 2)).astype(np.float32)
for a in acts[:50]:
    step(a)
t0 = time.process_time()
for a in acts[50:]:
    step(a)
print(1e6 * (time.process_time() - t0) / (n * width))
"""


def run(tree: Path, k: int, steps: int) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", _TIMER, str(k), str(steps)], cwd=tree, env=env, check=True,
                         capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--base", required=True, help="the commit to compare the working tree against")
    p.add_argument("--k", type=int, default=16, help="scenarios per SUMO (0: the single env)")
    p.add_argument("--steps", type=int, default=9600,
                   help="scenario-steps timed per run (600 per slot at K = 16: shorter runs drift as much as a "
                        "5 %% gain)")
    p.add_argument("--runs", type=int, default=12, help="runs of each side, alternating")
    args = p.parse_args(argv)
    if args.k < 0 or args.steps < max(args.k, 1) or args.runs < 1:
        p.error(f"--k {args.k}, --steps {args.steps}, --runs {args.runs}: need k ≥ 0, steps ≥ k, runs ≥ 1")
    with tempfile.TemporaryDirectory(prefix="densesumo_ab_") as tmp:
        base = Path(tmp) / "base"
        made = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), args.base],
                              capture_output=True, text=True)
        if made.returncode:
            p.error(f"--base {args.base}: {made.stderr.strip()}")
        try:
            times: dict[str, list[float]] = {"base": [], "new": []}
            for i in range(args.runs):
                for side, tree in (("base", base), ("new", ROOT)) if i % 2 == 0 else (("new", ROOT), ("base", base)):
                    times[side].append(run(tree, args.k, args.steps))
                print(f"run {i + 1}/{args.runs}: base {times['base'][-1]:.1f} µs, new {times['new'][-1]:.1f} µs",
                      flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], capture_output=True)
    what = "single env" if args.k == 0 else f"vector env, K = {args.k}"
    b, n = times["base"], times["new"]
    print(f"\n| µs per scenario-step ({what}, {args.runs} runs each) | min | median |\n|---|---|---|")
    print(f"| {args.base} | {min(b):.1f} | {statistics.median(b):.1f} |")
    print(f"| working tree | {min(n):.1f} | {statistics.median(n):.1f} |")
    print(f"| new / base | {min(n) / min(b):.3f} | {statistics.median(n) / statistics.median(b):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
