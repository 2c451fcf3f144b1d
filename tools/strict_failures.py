#!/usr/bin/env python3
"""Why a policy's paper-rule successes fail the strict rule: the ego's pose at the success step.

    python tools/strict_failures.py --policy ppo:runs/calibrated-e1-s1/checkpoints/model_1600000_steps.zip

Runs evaluation seeds (mixed drivers, N = 60) and, for every episode that ends in success, prints whether it
is strict, the lateral offset from the target-lane centre, the heading and the speed at that step, then
counts the non-strict ones by cause (offset > 0.5 m, heading > 10°, body across the lane line).
"""

from __future__ import annotations

import argparse
import math


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", required=True)
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--experiment", choices=("E1", "E2"), default="E1")
    a = p.parse_args()
    from densesumo.env import DenseMergeEnv
    from densesumo.episode import STRICT_HEADING_RAD, STRICT_OFFSET_M
    from densesumo.evaluation.policy import make_policy, run_episode
    from densesumo.geometry import half_extent_y
    from densesumo.seeds import eval_seeds

    pol = make_policy(a.policy)
    env = DenseMergeEnv(control=pol.control, drivers="mixed", stop_and_go=0.5 if a.experiment == "E2" else 0.0)
    rows = []
    try:
        for seed in eval_seeds(a.episodes):
            info = run_episode(pol, env, seed)
            if info["outcome"] == "success":
                snap = env.snapshot()
                e = snap.ego
                rows.append((seed, bool(info["strict_success"]), e.lateral_offset, e.heading, e.speed, e,
                             snap.road.lane_width / 2))
    finally:
        env.close()
    print(f"{'seed':>10} strict offset(m) heading(°) speed(m/s)")
    for seed, strict, t, psi, v, *_ in rows:
        print(f"{seed:>10} {str(strict):>6} {t:9.2f} {math.degrees(psi):10.1f} {v:10.2f}")
    bad = [r for r in rows if not r[1]]
    offset = sum(abs(r[2]) > STRICT_OFFSET_M for r in bad)
    heading = sum(abs(r[3]) > STRICT_HEADING_RAD for r in bad)
    across = sum(abs(r[2]) + half_extent_y(r[3], r[5].length, r[5].width) > r[6] for r in bad)
    print(f"{len(rows)} successes, {len(bad)} not strict: offset > {STRICT_OFFSET_M} m {offset}, heading > "
          f"{math.degrees(STRICT_HEADING_RAD):.0f}° {heading}, body across the line {across} (causes overlap)")


if __name__ == "__main__":
    main()
