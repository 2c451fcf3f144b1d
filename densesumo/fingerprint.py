"""The difficulty fingerprint (SPEC §13): how often the traffic offers the ego a gap it does not fight for.

A lane-keeping ego that never merges holds the centre of lane 0 and creeps up to 1 m behind whatever is
ahead of it (the queue or the lane end). Over seeded episodes (3 lanes, N = 60, gap_min 0.5, mixed
drivers) we measure, reading only the env's public :meth:`~densesumo.env.DenseMergeEnv.snapshot`:

- ``free_share``: the share of the 200 steps (0–40 s) in which a free target-lane interval ≥ 8 m
  (between two cars' bodies, or beyond the last car) overlaps the ego's body along the road;
- ``ever_free``: the share of episodes that get such an interval at least once;
- ``median_gap_10s_m``: the median target-lane bumper gap within ±15 m of the ego at 10 s;
- ``cars_ahead_t0``: target-lane cars whose centre is ahead of the ego's at t = 0.

``densesumo fingerprint`` prints them beside the authors' figures (measured with a re-implementation of
their simulator) and SPEC §13's tolerances.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from densesumo.errors import UserError
from densesumo.snapshot import Snapshot

FINGERPRINT_SEED_BASE = 1_700_000_000
"""Seeds of the fingerprint episodes: disjoint from training, tuning and evaluation (densesumo.seeds)."""
FREE_GAP_M = 8.0
STEPS = 200

AUTHORS = {
    "E1": {"free_share": 0.093, "ever_free": 0.49, "median_gap_10s_m": 4.0, "cars_ahead_t0": 5.7},
    "E2": {"free_share": 0.299, "ever_free": 0.91, "median_gap_10s_m": 2.8, "cars_ahead_t0": None},
}
BEFORE = {  # densesumo before the calibration (SPEC §13)
    "E1": {"free_share": 0.364, "ever_free": 0.98, "median_gap_10s_m": 6.4, "cars_ahead_t0": 1.9},
    "E2": {"free_share": 0.578, "ever_free": 0.99, "median_gap_10s_m": 7.5, "cars_ahead_t0": None},
}
SHARE_TOLERANCE = 0.30
"""free_share must be within ±30 % of the authors' figure."""
EVER_TOLERANCE = 0.15
"""ever_free must be within ±0.15 of the authors' figure."""


class LaneKeeper:
    """Holds the centre of its lane and creeps to ``stop_gap_m`` behind the obstacle ahead (direct control)."""

    def __init__(self, stop_gap_m: float = 1.0, creep_mps: float = 2.0, brake_mps2: float = 1.0) -> None:
        self.stop_gap_m, self.creep_mps, self.brake_mps2 = stop_gap_m, creep_mps, brake_mps2

    def act(self, snap: Snapshot) -> np.ndarray:
        e, veh, road = snap.ego, snap.vehicles, snap.road
        half = e.length / 2
        front = e.x + half * math.cos(e.heading)
        ahead = (veh.lane == e.lane) & (veh.x > e.x)
        obstacle = (veh.x[ahead] - veh.length[ahead] / 2).min() if ahead.any() else math.inf
        if e.lane == 0:
            obstacle = min(obstacle, road.lane_end_x)
        room = max(obstacle - front - self.stop_gap_m, 0.0)
        v_ref = min(self.creep_mps, math.sqrt(2.0 * self.brake_mps2 * room))
        accel = float(np.clip(2.0 * (v_ref - e.speed), -4.0, 2.0))
        if room <= 0.0:
            accel = -4.0
        y_ref = road.lane_centers[min(max(e.lane, 0), len(road.lane_centers) - 1)]
        heading_ref = float(np.clip(0.5 * (y_ref - e.y), -0.3, 0.3))
        steer = float(np.clip(2.0 * (heading_ref - e.heading), -0.6, 0.6))
        return np.array([accel, steer], dtype=np.float32)


def target_lane_intervals(snap: Snapshot) -> tuple[np.ndarray, np.ndarray]:
    """Free intervals [lo, hi] of the target lane along x, between bodies (and beyond the end cars)."""
    v = snap.vehicles
    k = v.lane == snap.road.target_lane
    order = np.argsort(v.x[k])
    x, half = v.x[k][order], v.length[k][order] / 2
    lo = np.concatenate([[-math.inf], x + half])
    hi = np.concatenate([x - half, [math.inf]])
    return lo, hi


def free_beside_ego(snap: Snapshot, gap_m: float = FREE_GAP_M) -> bool:
    """A free target-lane interval of at least ``gap_m`` overlaps the ego's body along the road."""
    lo, hi = target_lane_intervals(snap)
    e = snap.ego
    rear, front = e.x - e.length / 2, e.x + e.length / 2
    return bool(np.any((hi - lo >= gap_m) & (hi > rear) & (lo < front)))


def gaps_near_ego(snap: Snapshot, within_m: float = 15.0) -> np.ndarray:
    """Bumper gaps between consecutive target-lane cars whose middle is within ``within_m`` of the ego."""
    lo, hi = target_lane_intervals(snap)
    lo, hi = lo[1:-1], hi[1:-1]
    mid = 0.5 * (lo + hi)
    return (hi - lo)[np.abs(mid - snap.ego.x) <= within_m]


@dataclass
class EpisodeFingerprint:
    seed: int
    free_steps: int
    steps: int
    outcome: str | None
    gaps_10s_m: list[float]
    cars_ahead_t0: int


def run_episode(env, seed: int) -> EpisodeFingerprint:
    """One episode of the lane keeper on ``env`` (control="direct"), measured from snapshots."""
    keeper = LaneKeeper()
    env.reset(seed=seed)
    snap = env.unwrapped.snapshot()
    ahead = int(np.sum((snap.vehicles.lane == snap.road.target_lane) & (snap.vehicles.x > snap.ego.x)))
    free, gaps, outcome, steps = 0, [], None, 0
    for step in range(1, STEPS + 1):
        _, _, term, trunc, info = env.step(keeper.act(snap))
        snap = env.unwrapped.snapshot()
        steps = step
        free += free_beside_ego(snap)
        if step == round(10.0 / 0.2):
            gaps = gaps_near_ego(snap).tolist()
        if term or trunc:
            outcome = info.get("outcome")
            break
    return EpisodeFingerprint(seed, free, steps, outcome, gaps, ahead)


def summarise(episodes: list[EpisodeFingerprint]) -> dict[str, float]:
    gaps = [g for e in episodes for g in e.gaps_10s_m]
    return {
        "free_share": float(np.mean([e.free_steps / STEPS for e in episodes])),
        "ever_free": float(np.mean([e.free_steps > 0 for e in episodes])),
        "median_gap_10s_m": float(np.median(gaps)) if gaps else math.nan,
        "cars_ahead_t0": float(np.mean([e.cars_ahead_t0 for e in episodes])),
        "episodes": len(episodes),
        "ended_early": int(sum(e.steps < STEPS for e in episodes)),
    }


def measure(experiment: str, episodes: int, drivers: str = "mixed", seed_base: int = FINGERPRINT_SEED_BASE,
            progress: bool = False) -> dict[str, float]:
    """The fingerprint of ``experiment`` (E1 or E2) over ``episodes`` seeded episodes."""
    from densesumo.env import DenseMergeEnv

    if experiment not in AUTHORS:
        raise ValueError(f"experiment {experiment!r}: E1 or E2")
    env = DenseMergeEnv(lanes=3, n_vehicles=60, gap_min=0.5, drivers=drivers,
                        stop_and_go=0.5 if experiment == "E2" else 0.0, control="direct")
    out = []
    try:
        for k in range(episodes):
            out.append(run_episode(env, seed_base + k))
            if progress and (k + 1) % 20 == 0:
                print(f"  {experiment}: {k + 1}/{episodes} episodes", file=sys.stderr, flush=True)
    finally:
        env.close()
    return summarise(out)


def within_tolerance(experiment: str, figures: dict[str, float]) -> dict[str, bool]:
    a = AUTHORS[experiment]
    return {
        "free_share": abs(figures["free_share"] - a["free_share"]) <= SHARE_TOLERANCE * a["free_share"],
        "ever_free": abs(figures["ever_free"] - a["ever_free"]) <= EVER_TOLERANCE,
    }


def table(results: dict[str, dict[str, float]]) -> str:
    rows = [("free_share", "share of 0–40 s with a free target-lane interval ≥ 8 m beside the ego", "{:.3f}"),
            ("ever_free", "episodes that ever get such a gap", "{:.2f}"),
            ("median_gap_10s_m", "median target-lane bumper gap within ±15 m at 10 s (m)", "{:.1f}"),
            ("cars_ahead_t0", "target-lane cars ahead of the ego at t = 0", "{:.1f}")]
    exps = list(results)
    head = "| measure | " + " | ".join(f"authors {e} | densesumo {e} | before {e}" for e in exps) + " |"
    lines = [head, "|---|" + "---|---|---|" * len(exps)]
    for key, label, fmt in rows:
        cells = []
        for e in exps:
            a, b = AUTHORS[e][key], BEFORE[e][key]
            ok = within_tolerance(e, results[e]).get(key)
            mark = "" if ok is None else (" ✓" if ok else " ✗")
            cells += ["" if a is None else fmt.format(a), fmt.format(results[e][key]) + mark,
                      "" if b is None else fmt.format(b)]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    n = ", ".join(f"{e}: {results[e]['episodes']} episodes ({results[e]['ended_early']} ended early)" for e in exps)
    lines.append(f"\n{n}. ✓/✗: within SPEC §13's tolerance (±30 % on the first row, ±0.15 on the second).")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="densesumo fingerprint", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=120, help="seeded episodes per experiment (authors: 120)")
    p.add_argument("--experiments", nargs="+", default=["E1", "E2"], choices=sorted(AUTHORS))
    p.add_argument("--drivers", default="mixed", choices=("cooperative", "mixed", "aggressive"))
    p.add_argument("--json", type=Path, help="also write the figures to this JSON file (must not exist)")
    args = p.parse_args(argv)
    if args.episodes < 1:
        raise UserError(f"--episodes {args.episodes}: must be at least 1")
    if args.json is not None and args.json.exists():
        raise UserError(f"--json {args.json}: exists already; choose a new file")
    results = {}
    for e in args.experiments:
        results[e] = measure(e, args.episodes, args.drivers, progress=True)
    print(table(results))
    if args.json is not None:
        args.json.write_text(json.dumps({"drivers": args.drivers, "results": results,
                                         "authors": {e: AUTHORS[e] for e in results}}, indent=2) + "\n")
    return 0 if all(all(within_tolerance(e, r).values()) for e, r in results.items()) else 1


if __name__ == "__main__":
    sys.exit(main())



