#!/usr/bin/env python3
"""One env's memory over many episodes: RSS should stay flat (within ±5 MB after warm-up, issue 13).

    python tools/mem_env.py --episodes 5000 --steps 50          # the single env
    python tools/mem_env.py --slots 16 --episodes 5000 --steps 50   # the batched core
    python tools/mem_env.py --bare --episodes 3000 --steps 10 [--restart-every 250]

Each episode is a reset followed by ``--steps`` random steps. ``--bare`` runs as many libsumo loads, insertions
and steps without densesumo (what SUMO itself keeps per load), ``--restart-every`` closing and starting libsumo
afresh instead of loading every that many episodes (docs/performance.md, "Memory").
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
    p.add_argument("--bare", action="store_true", help="libsumo alone: load, add the cars, step")
    p.add_argument("--slots", type=int, default=0,
                   help="the batched core instead: K scenarios on one SUMO (densesumo/DenseMergeVec-v0, autoreset)")
    p.add_argument("--restart-every", type=int, default=0,
                   help="--bare: close and start libsumo afresh every this many episodes instead of loading")
    args = p.parse_args(argv)
    if args.bare:
        return bare(args)
    if args.slots:
        return batched(args)
    from densesumo.env import DenseMergeEnv

    env = DenseMergeEnv(n_vehicles=args.n)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    base = None
    print("episode  rss_MB  growth_MB")
    for ep in range(1, args.episodes + 1):
        env.reset(seed=ep)
        for _ in range(args.steps):
            _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            if term or trunc:
                break
        if ep == 10:
            base = rss_mb()  # after warm-up (allocator pools, lazy imports)
        if ep % 500 == 0 or ep == args.episodes:
            now = rss_mb()
            print(f"{ep:7d}  {now:6.1f}  {now - base:+9.1f}", flush=True)
    growth = rss_mb() - base
    env.close()
    flat = abs(growth) <= 5.0
    print(f"growth over episodes 10..{args.episodes}: {growth:+.1f} MB ({'flat' if flat else 'NOT flat'})")
    return 0 if flat else 1


def batched(args) -> int:
    """K slots of one SUMO, random actions, each episode cut at ``--steps`` steps (its timeout)."""
    from densesumo.vector import DenseMergeVecEnv

    venv = DenseMergeVecEnv(args.slots, n_vehicles=args.n, timeout_s=0.2 * args.steps)
    rng = np.random.default_rng(0)
    venv.reset(seed=0)
    episodes, base, shown = 0, None, 0
    print(f"episode  rss_MB  growth_MB  ({args.slots} slots on one SUMO)")
    while episodes < args.episodes:
        _, _, term, trunc, _ = venv.step(rng.uniform(-1, 1, (args.slots, 2)).astype(np.float32))
        episodes += int(np.sum(term | trunc))
        if base is None and episodes >= 10 * args.slots:
            base, start = rss_mb(), episodes
        if base is not None and episodes // 500 > shown:
            shown = episodes // 500
            now = rss_mb()
            print(f"{episodes:7d}  {now:6.1f}  {now - base:+9.1f}", flush=True)
    growth = rss_mb() - base
    venv.close()
    print(f"growth over episodes {start}..{episodes}: {growth:+.1f} MB ({'flat' if abs(growth) <= 5 else 'NOT flat'})")
    return 0 if abs(growth) <= 5.0 else 1


def bare(args) -> int:
    import os
    import tempfile

    import libsumo as traci

    from densesumo.config import EgoConfig, ScenarioConfig
    from densesumo.net import load_geometry
    from densesumo.sim import vtypes_xml

    road = load_geometry(3)
    types = os.path.join(tempfile.mkdtemp(prefix="densesumo_mem_"), "types.add.xml")
    with open(types, "w") as f:
        f.write(vtypes_xml(ScenarioConfig(), EgoConfig()))
    opts = ["-n", road.path, "-a", types, "--step-length", "0.2", "--no-step-log", "true", "--no-warnings", "true"]
    traci.start(["sumo", *opts])
    base = None
    print("episode  rss_MB  growth_MB  (libsumo alone)")
    for ep in range(1, args.episodes + 1):
        if args.restart_every and ep % args.restart_every == 0:
            traci.close()
            traci.start(["sumo", *opts, "--seed", str(ep)])
        else:
            traci.load([*opts, "--seed", str(ep)])
        traci.route.add("r", ["approach", "exit"])
        for i in range(args.n - 1):
            traci.vehicle.add(f"v{i}", "r", typeID="bg0", departSpeed="1.5")
            traci.vehicle.moveTo(f"v{i}", f"approach_{1 + i % 2}", 700.0 + 5.0 * i)
        for _ in range(args.steps):
            traci.simulationStep()
        if ep == 10:
            base = rss_mb()
        if ep % 500 == 0 or ep == args.episodes:
            now = rss_mb()
            print(f"{ep:7d}  {now:6.1f}  {now - base:+9.1f}", flush=True)
    traci.close()
    os.remove(types)
    os.rmdir(os.path.dirname(types))
    print(f"growth over loads 10..{args.episodes}: {rss_mb() - base:+.1f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
