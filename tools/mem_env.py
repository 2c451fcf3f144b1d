#!/usr/bin/env python3
"""One env's memory over many episodes (issue 3 §8): RSS should stay flat (within 20 MB).

    python tools/mem_env.py --episodes 1000 --steps 50

Each episode is a full reset (libsumo load + insertion) followed by ``--steps`` random steps.
"""

from __future__ import annotations

import argparse

import numpy as np


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--n", type=int, default=60)
    args = p.parse_args(argv)
    from densesumo.env import DenseMergeEnv

    env = DenseMergeEnv(n_vehicles=args.n)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    base = None
    print("episode  rss_MB  growth_MB")
    for ep in range(1, args.episodes + 1):
        env.reset(seed=ep)
        for _ in range(args.steps):
            _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 2))
            if term or trunc:
                break
        if ep == 10:
            base = rss_mb()  # after warm-up (allocator pools, lazy imports)
        if ep % 100 == 0 or ep == args.episodes:
            now = rss_mb()
            print(f"{ep:7d}  {now:6.1f}  {now - base:+9.1f}", flush=True)
    growth = rss_mb() - base
    env.close()
    print(f"growth over episodes 10..{args.episodes}: {growth:+.1f} MB ({'flat' if abs(growth) < 20 else 'NOT flat'})")
    return 0 if abs(growth) < 20 else 1


if __name__ == "__main__":
    raise SystemExit(main())
