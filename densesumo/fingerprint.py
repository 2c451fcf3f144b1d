"""The difficulty fingerprint (docs/benchmark.md, "Difficulty fingerprint"): how hard the traffic is,
measured beside the authors' own traffic.

A lane-keeping ego that never merges holds the centre of lane 0 and creeps up to 1 m behind whatever is
ahead of it (the queue or the lane end). Over seeded episodes (3 lanes, N = 60, gap_min 0.5, mixed
drivers) we measure, reading only the env's public :meth:`~densesumo.env.DenseMergeEnv.snapshot`:

- ``free_share``: the share of the 200 steps (0–40 s) in which a free target-lane interval ≥ 8 m
  (between two cars' bodies, or beyond the last car) overlaps the ego's body along the road;
- ``ever_free``: the share of episodes that get such an interval at least once;
- ``median_gap_10s_m``: the median target-lane bumper gap within ±15 m of the ego at 10 s;
- ``cars_ahead_t0``: target-lane cars whose centre is ahead of the ego's at t = 0;
- ``ceiling``: the dense-start ceiling (``densesumo.ceiling``): the share of seeds where braking as hard as
  jerk control allows from t = 0 still collides;
- ``no_room``: the share of those seeds whose ego starts too close to the lane end to merge even on an empty
  road (``densesumo.ceiling.merge_room``); no authors' figure (their start draws the same distances).

Each comes with its 95 % interval (Wilson for shares of episodes or seeds, the normal interval of the mean
over episodes for ``free_share``). ``densesumo fingerprint`` prints them beside the authors' figures —
measured with the same code on a re-implementation of their simulator (HighwayTraffic @ 4fb5a1d) on 600
episodes (the ceiling: 1,200 seeds E1, 600 E2) — and exits 1 when a figure is outside the tolerance:
``free_share`` within ±20 % of the authors', ``ever_free`` within ±0.10, the ceiling within ±1 point.
Seed sets differ more than one expects (the authors' own E1 share was 0.060, 0.094 and 0.098 on three sets),
so compare on ≥ 600 episodes and ≥ 1,000 seeds for the ceiling: the defaults. Everything runs on the batched
core (:class:`~densesumo.rollout.SlotRollout`, K scenarios per SUMO).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from densesumo.config import DRIVER_MODES
from densesumo.errors import UserError
from densesumo.experiments import TABLE_GAP_M, TABLE_N, stop_and_go
from densesumo.snapshot import Snapshot
from densesumo.stats import mean_interval, wilson

FINGERPRINT_SEED_BASE = 1_700_000_000
"""Seeds of the fingerprint episodes: disjoint from training, tuning and evaluation (densesumo.seeds)."""
FREE_GAP_M = 8.0
STEPS = 200

AUTHORS = {
    "E1": {"free_share": 0.098, "ever_free": 0.47, "median_gap_10s_m": 4.0, "cars_ahead_t0": 5.7, "ceiling": 0.050,
           "no_room": None},
    "E2": {"free_share": 0.305, "ever_free": 0.87, "median_gap_10s_m": 2.8, "cars_ahead_t0": None, "ceiling": 0.053,
           "no_room": None},
}
"""The authors' traffic with this module's measures: 600 episodes (median gap and cars ahead: 120), the
ceiling on 1,200 seeds (E1) and 600 (E2)."""
SHARE_TOLERANCE = 0.20
"""free_share must be within ±20 % of the authors' figure."""
EVER_TOLERANCE = 0.10
"""ever_free must be within ±0.10 of the authors' figure."""
CEILING_TOLERANCE = 0.01
"""The dense-start ceiling must be within ±1 point of the authors'."""
DEFAULT_EPISODES = 600
DEFAULT_CEILING_SEEDS = 1200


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


class FingerprintDriver:
    """The lane keeper in every slot of a :class:`~densesumo.rollout.SlotRollout`, measuring from snapshots."""

    def __init__(self, k: int) -> None:
        self.keeper = LaneKeeper()
        self._snap: list[Snapshot | None] = [None] * k
        self._ep: list[EpisodeFingerprint | None] = [None] * k

    def start(self, slot: int, seed: int, obs, env) -> None:
        snap = env.snapshot()
        ahead = int(np.sum((snap.vehicles.lane == snap.road.target_lane) & (snap.vehicles.x > snap.ego.x)))
        self._snap[slot] = snap
        self._ep[slot] = EpisodeFingerprint(seed, 0, 0, None, [], ahead)

    def actions(self, obs, envs) -> np.ndarray:
        return np.stack([self.keeper.act(s) for s in self._snap])

    def observe(self, slot: int, obs, reward: float, done: bool, info: dict, env) -> bool:
        snap = self._snap[slot] = env.snapshot()
        ep = self._ep[slot]
        ep.steps += 1
        ep.free_steps += free_beside_ego(snap)
        if ep.steps == round(10.0 / 0.2):
            ep.gaps_10s_m = gaps_near_ego(snap).tolist()
        if done:
            ep.outcome = info.get("outcome")
        return ep.steps >= STEPS

    def finish(self, slot: int, seed: int, info: dict, env) -> EpisodeFingerprint:
        return self._ep[slot]


def summarise(episodes: list[EpisodeFingerprint]) -> dict[str, float]:
    gaps = [g for e in episodes for g in e.gaps_10s_m]
    shares = [e.free_steps / STEPS for e in episodes]
    ever = sum(e.free_steps > 0 for e in episodes)
    return {
        "free_share": float(np.mean(shares)),
        "free_share_ci95": list(mean_interval(shares)),
        "ever_free": ever / len(episodes),
        "ever_free_ci95": list(wilson(ever, len(episodes))),
        "median_gap_10s_m": float(np.median(gaps)) if gaps else math.nan,
        "cars_ahead_t0": float(np.mean([e.cars_ahead_t0 for e in episodes])),
        "episodes": len(episodes),
        "ended_early": int(sum(e.steps < STEPS for e in episodes)),
        # per episode, in seed order: what a test replays to tell that a committed fingerprint is this code's
        "free_steps": [e.free_steps for e in episodes],
    }


def env_kwargs(experiment: str, drivers: str = "mixed") -> dict:
    """The fingerprint's scenario: 3 lanes, N = 60, gap_min 0.5 m, ``experiment``'s stop-and-go share."""
    return dict(lanes=3, n_vehicles=TABLE_N, gap_min=TABLE_GAP_M, drivers=drivers, stop_and_go=stop_and_go(experiment))


def measure(experiment: str, episodes: int, drivers: str = "mixed", seed_base: int = FINGERPRINT_SEED_BASE,
            ceiling_seeds: int = 0, k: int = 16, progress: bool = False) -> dict[str, float]:
    """The fingerprint of ``experiment`` (E1 or E2) over ``episodes`` seeded episodes, and the dense-start
    ceiling over ``ceiling_seeds`` seeds (0: not measured), on K slots of one SUMO."""
    from densesumo.ceiling import dense_start_ceiling
    from densesumo.rollout import SlotRollout

    kwargs = env_kwargs(experiment, drivers)
    seeds = [seed_base + i for i in range(episodes)]
    k = max(1, min(k, episodes))
    out, t0 = [], time.time()
    with SlotRollout(k, control="direct", **kwargs) as roll:
        for _, ep in roll.run(seeds, FingerprintDriver(k)):
            out.append(ep)
            if progress and len(out) % 100 == 0:
                print(f"  {experiment}: {len(out)}/{episodes} episodes ({time.time() - t0:.0f} s)",
                      file=sys.stderr, flush=True)
    res = summarise(sorted(out, key=lambda e: e.seed))
    if ceiling_seeds:
        c = dense_start_ceiling([seed_base + i for i in range(ceiling_seeds)], k=k, **kwargs)
        res.update(ceiling=c.share, ceiling_ci95=list(wilson(len(c.collided), c.episodes)),
                   ceiling_seeds=c.episodes, ceiling_classes=c.classes, ceiling_lost=c.collided,
                   no_room=c.no_room_share, no_room_ci95=list(wilson(len(c.no_room), c.episodes)),
                   no_room_seeds=c.no_room)
    return res


def within_tolerance(experiment: str, figures: dict[str, float]) -> dict[str, bool]:
    """Which figures are within the tolerance (the module docstring); a figure not measured is left out."""
    a = AUTHORS[experiment]
    ok = {
        "free_share": abs(figures["free_share"] - a["free_share"]) <= SHARE_TOLERANCE * a["free_share"],
        "ever_free": abs(figures["ever_free"] - a["ever_free"]) <= EVER_TOLERANCE,
    }
    if figures.get("ceiling") is not None and a["ceiling"] is not None:
        ok["ceiling"] = abs(figures["ceiling"] - a["ceiling"]) <= CEILING_TOLERANCE + 1e-12
    return ok


ROWS = (("free_share", "share of 0–40 s with a free target-lane interval ≥ 8 m beside the ego", "{:.3f}", 1),
        ("ever_free", "episodes that ever get such a gap", "{:.2f}", 1),
        ("ceiling", "dense-start ceiling: seeds where full jerk-limited braking from t = 0 still collides",
         "{:.1f} %", 100),
        ("no_room", "no room to merge: seeds whose ego starts too close to the lane end to merge on an empty road",
         "{:.1f} %", 100),
        ("median_gap_10s_m", "median target-lane bumper gap within ±15 m at 10 s (m)", "{:.1f}", 1),
        ("cars_ahead_t0", "target-lane cars ahead of the ego at t = 0", "{:.1f}", 1))


def _fmt(fmt: str, scale: float, v) -> str:
    return "" if v is None else fmt.format(scale * v)


def table(results: dict[str, dict[str, float]]) -> str:
    """The fingerprint beside the authors' figures (markdown), each of ours with its 95 % interval."""
    exps = list(results)
    head = "| measure | " + " | ".join(f"authors {e} | densesumo {e}" for e in exps) + " |"
    lines = [head, "|---|" + "---|---|" * len(exps)]
    for key, label, fmt, scale in ROWS:
        cells = []
        for e in exps:
            r = results[e]
            a = AUTHORS[e][key]
            mine = _fmt(fmt, scale, r.get(key))
            ci = r.get(f"{key}_ci95")
            if mine and ci:
                mine += f" [{_fmt(fmt, scale, ci[0]).removesuffix(' %')}–{_fmt(fmt, scale, ci[1])}]"
            ok = within_tolerance(e, r).get(key)
            mark = "" if ok is None else (" ✓" if ok else " ✗")
            cells += [_fmt(fmt, scale, a), mine + mark if mine else ""]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    n = "; ".join(f"{e}: {r['episodes']} episodes ({r['ended_early']} ended early)"
                  + (f", the ceiling on {r['ceiling_seeds']} seeds" if r.get("ceiling_seeds") else "")
                  for e, r in results.items())
    lines.append(f"\n{n}; seeds {FINGERPRINT_SEED_BASE} + k. Brackets: 95 % intervals. ✓/✗: within the tolerance "
                 f"(share ±{SHARE_TOLERANCE:.0%}, ever ±{EVER_TOLERANCE:.2f}, ceiling ±{100 * CEILING_TOLERANCE:.0f} "
                 f"point of the authors').")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="densesumo fingerprint", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=DEFAULT_EPISODES, help="seeded episodes per experiment")
    p.add_argument("--ceiling-seeds", type=int, default=DEFAULT_CEILING_SEEDS,
                   help="seeds of the dense-start ceiling per experiment (0: skip it)")
    p.add_argument("--experiments", nargs="+", default=["E1", "E2"], choices=sorted(AUTHORS))
    p.add_argument("--drivers", default="mixed", choices=DRIVER_MODES)
    p.add_argument("--slots", type=int, default=16, help="scenarios per SUMO (1–16)")
    p.add_argument("--json", type=Path, help="also write the figures to this JSON file (must not exist)")
    args = p.parse_args(argv)
    if args.episodes < 1:
        raise UserError(f"--episodes {args.episodes}: must be at least 1")
    if args.ceiling_seeds < 0:
        raise UserError(f"--ceiling-seeds {args.ceiling_seeds}: must be 0 or more")
    if not 1 <= args.slots <= 16:
        raise UserError(f"--slots {args.slots}: must be from 1 to 16")
    if args.json is not None and args.json.exists():
        raise UserError(f"--json {args.json}: exists already; choose a new file")
    results, t0 = {}, time.time()
    for e in args.experiments:
        results[e] = measure(e, args.episodes, args.drivers, ceiling_seeds=args.ceiling_seeds, k=args.slots,
                             progress=True)
    print(table(results))
    wall = time.time() - t0
    print(f"{wall:.0f} s")
    if args.json is not None:
        from densesumo import BENCHMARK_VERSION
        from densesumo.atomic import write_text
        from densesumo.provenance import git_commit

        write_text(args.json, json.dumps({
            "command": "densesumo fingerprint " + " ".join(sys.argv[1:] if argv is None else argv),
            "benchmark_version": BENCHMARK_VERSION, "git_commit": git_commit(), "wall_s": round(wall, 1),
            "drivers": args.drivers, "seed_base": FINGERPRINT_SEED_BASE, "results": results,
            "authors": {e: AUTHORS[e] for e in results},
            "within_tolerance": {e: within_tolerance(e, r) for e, r in results.items()}}, indent=2) + "\n")
    return 0 if all(all(within_tolerance(e, r).values()) for e, r in results.items()) else 1


if __name__ == "__main__":
    sys.exit(main())
