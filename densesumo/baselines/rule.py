"""The rule-based baseline (paper §IV-A): IDM along the lane, MOBIL-like gap acceptance, a gradual lane change.

The ego drives like a careful human model: IDM behind whatever is ahead in its lane (the queue or the lane
end), edging over to the lane line with ``nose_m`` of its body in the target lane, as a driver signals a
merge; each step it asks MOBIL's safety question of the target lane — would the new follower, taking the
ego as its leader, have to brake harder than ``safe_decel``, and would the ego itself behind the new
leader? — and the lane change being mandatory (its lane ends), it needs no incentive beyond that. Once
the gap is accepted it steers into the target lane over a few seconds, so its body enters the lane
gradually and the drivers there see it (docs/benchmark.md, "Background drivers"): a cooperative follower yields as
soon as it perceives
the ego, an aggressive one only when the ego's body overlaps its own. While its centre is still in the
old lane it re-checks the gap every step and aborts (steers back to the edge) if the follower now has
to brake harder than ``abort_decel``.

It reads only the env's public :meth:`~densesumo.env.DenseMergeEnv.snapshot` and returns direct controls
(acceleration, steering angle) within the ego's limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from densesumo.drivers import idm_accel
from densesumo.snapshot import Snapshot


@dataclass
class IDM:
    """The IDM parameters the ego drives with and assumes for the others."""

    v0: float = 5.0
    headway_s: float = 1.5
    min_gap_m: float = 2.0
    accel: float = 2.0
    decel: float = 2.0
    delta: float = 4.0

    def accel_behind(self, v: float, gap_m: float, v_lead: float) -> float:
        return float(idm_accel(np.asarray(v, float), np.asarray(self.v0, float), np.asarray(gap_m, float), v_lead,
                               self.delta, self.headway_s, self.min_gap_m, self.accel, self.decel))


@dataclass
class RuleEgo:
    idm: IDM
    safe_decel: float = 3.0
    """MOBIL's b_safe: the most the new follower (and the ego) may have to brake for the change."""
    abort_decel: float = 6.0
    """While still in the old lane, abort when the follower would have to brake harder than this."""
    nose_m: float = 0.3
    """How far its body reaches into the target lane while it waits for a gap (a signalled merge)."""
    lateral_gain: float = 0.6
    max_heading_rad: float = 0.35
    stop_gap_m: float = 1.0

    def __post_init__(self) -> None:
        self.changing = False

    def reset(self) -> None:
        self.changing = False

    @staticmethod
    def _neighbours(snap: Snapshot, lane: int) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
        """(gap, speed) of the nearest car ahead and behind in ``lane`` (bumper gaps to the ego's body)."""
        e, v = snap.ego, snap.vehicles
        k = v.lane == lane
        half = e.length / 2
        ahead = k & (v.x >= e.x)
        behind = k & (v.x < e.x)
        lead = fol = None
        if ahead.any():
            j = np.flatnonzero(ahead)[np.argmin(v.x[ahead])]
            lead = (v.x[j] - v.length[j] / 2 - (e.x + half), float(v.speed[j]))
        if behind.any():
            j = np.flatnonzero(behind)[np.argmax(v.x[behind])]
            fol = ((e.x - half) - (v.x[j] + v.length[j] / 2), float(v.speed[j]))
        return lead, fol

    def act(self, snap: Snapshot) -> np.ndarray:
        e, road = snap.ego, snap.road
        target = road.target_lane
        own = min(max(e.lane, 0), len(road.lane_centers) - 1)
        lead_t, fol_t = self._neighbours(snap, target)
        if e.lane != target:
            safe = self._safe(e.speed, lead_t, fol_t, self.safe_decel)
            if not self.changing and safe:
                self.changing = True
            elif self.changing and not self._safe(e.speed, lead_t, fol_t, self.abort_decel):
                self.changing = False
        # longitudinal: IDM behind the nearest obstacle of every lane the ego is in or entering
        leads = [self._neighbours(snap, own)[0]]
        if self.changing or e.lane == target:
            leads.append(lead_t)
        gap, v_lead = math.inf, e.speed
        for lead in leads:
            if lead is not None and lead[0] < gap:
                gap, v_lead = lead
        if e.lane == 0:
            end_gap = road.lane_end_x - (e.x + e.length / 2)
            if end_gap < gap:
                gap, v_lead = end_gap, 0.0
        accel = float(self.idm.accel_behind(e.speed, max(gap - self.stop_gap_m, 0.0) + 0.1, v_lead)) \
            if math.isfinite(gap) else float(self.idm.accel_behind(e.speed, 1e9, e.speed))
        # lateral: to the target lane centre once committed, else wait at the lane line, nose in
        if self.changing or e.lane == target:
            y_ref = road.lane_centers[target]
        else:
            line = road.lane_centers[own] + road.lane_width / 2
            y_ref = line + self.nose_m - e.width / 2
        heading_ref = float(np.clip(self.lateral_gain * (y_ref - e.y), -self.max_heading_rad, self.max_heading_rad))
        steer = float(np.clip(2.0 * (heading_ref - e.heading), -0.6, 0.6))
        return np.array([np.clip(accel, -4.0, 3.5), steer], dtype=np.float32)

    def _safe(self, v: float, lead, fol, decel: float) -> bool:
        if lead is not None and (lead[0] < 0.5 or self.idm.accel_behind(v, lead[0], lead[1]) < -decel):
            return False
        if fol is not None and (fol[0] < 0.5 or self.idm.accel_behind(fol[1], fol[0], v) < -decel):
            return False
        return True


@dataclass
class ProbingEgo(RuleEgo):
    """The rule ego with random probing, for recording trajectory datasets (``densesumo record``).

    Every 1–3 s it draws how far its body reaches into the target lane while it waits (0–1.2 m, so some
    probes overlap a follower's footprint and make even an aggressive driver yield), and once per episode
    how much braking it accepts to impose on the new follower (1.5–6 m/s²): the data then holds yielding
    and non-yielding drivers, accepted and refused gaps, and merges of every kind.
    """

    rng: np.random.Generator | None = None

    def reset(self, seed: int = 0) -> None:
        super().reset()
        self.rng = np.random.default_rng(seed)
        self.safe_decel = float(self.rng.uniform(1.5, 6.0))
        self.abort_decel = self.safe_decel + 3.0
        self._redraw_in = 0

    def act(self, snap: Snapshot) -> np.ndarray:
        if self.rng is None:
            self.reset()
        if self._redraw_in <= 0:
            self.nose_m = float(self.rng.uniform(0.0, 1.2))
            self._redraw_in = int(self.rng.integers(5, 16))
        self._redraw_in -= 1
        return super().act(snap)
