#!/usr/bin/env python3
"""Random lane changes of the background drivers, per vehicle-minute (docs/benchmark.md, "Background drivers").

    python tools/lane_changes.py --episodes 50

Counts, over the vehicles near the ego (its context radius), lane-change requests and the changes SUMO
(LC2013, only when safe) actually made, with a parked ego.
"""

from __future__ import annotations

import argparse
import dataclasses


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--n", type=int, default=60)
    p.add_argument("--stop-and-go", type=float, default=0.0)
    args = p.parse_args(argv)
    from densesumo.config import ScenarioConfig
    from densesumo.world import World

    w = World(ScenarioConfig(n_vehicles=args.n, stop_and_go=args.stop_and_go))
    requests = changes = 0
    vehicle_steps = 0
    for seed in range(args.episodes):
        f = w.reset(seed)
        w.ego = dataclasses.replace(w.ego, y=w.road.lane_center_y[0], psi=0.0, v=0.0)
        last = dict(zip(f.idx.tolist(), f.lane.tolist(), strict=True))
        for _ in range(200):
            f = w.step((0.0, 0.0), "direct")
            now = dict(zip(f.idx.tolist(), f.lane.tolist(), strict=True))
            changes += sum(1 for i, k in now.items() if i in last and last[i] != k and k >= 1 and last[i] >= 1)
            vehicle_steps += sum(1 for k in now.values() if k >= 1)
            last = now
            if f.outcome:
                break
        requests += w.lane_changes
    w.close()
    minutes = vehicle_steps * w.cfg.dt_s / 60.0
    print(f"{args.episodes} episodes, N={args.n}, stop_and_go={args.stop_and_go}: "
          f"{requests / minutes:.2f} requests and {changes / minutes:.3f} changes per vehicle-minute "
          f"({changes} changes in {minutes:.0f} vehicle-minutes of through-lane traffic near the ego)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
