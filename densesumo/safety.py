"""A safety shield for any policy (docs/benchmark.md, "Safety shield and fault attribution"): admit an action only if
the ego can still stop safely after it.

An action is *admissible* when, after taking it for one step, a **fallback** — jerk-limited braking to a
stop (jerk −4 m/s³ down to −4 m/s²) while steering back towards the centre of the lane that holds the
ego's centre — stays collision-free for the whole horizon against **worst-case neighbours**:

- a leader (ahead of the ego's centre) in any lane the ego's body overlaps brakes at 2.5 m/s² from now, or at
  the emergency deceleration (9 m/s²) if it is itself closer than 3 m (the IDM's largest minimum gap) to the
  car ahead of it: what the dense start's leaders do in its first step;
- a follower (behind it) in such a lane reacts 0.2 s after it first found itself behind the overlapping
  ego, then brakes at 2.5 m/s² (the reaction time is counted from that moment, so the model stays the
  same from one step to the next, which is what makes an admitted action keep the fallback admissible);
- everyone else keeps its velocity;
- across the road every car follows the drivers layer's lateral PD, over both ends of its random bias, and,
  while the ego moves, its heading may be anything the authors' heading rule gives it at any speed it may
  have: 0 at 0.4 m/s or less, the direction of its velocity above (a car crawling just above 0.4 m/s with some
  lateral speed turns up to ~1 rad off the road and swings its ends across: the dense start's slow cars); a car
  that turns into the stopped ego is at fault, and there only its motion at the worst-case speeds counts;

and the ego does not pass the end of lane 0 with its centre in it. If the policy's proposal is not
admissible, the admissible action nearest to it on a small grid is taken; if none is, the fallback's own
first control. Probing into the target lane stays allowed as long as the follower there could still stop
behind the ego: that is how a yielding follower lets the ego in. Everything is numpy over the candidate
actions at once; no SUMO here.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from densesumo import kernels
from densesumo.config import EgoConfig
from densesumo.ego import EgoState, propagate_batch
from densesumo.episode import OFFROAD_M
from densesumo.geometry import circle_layout, half_extent_y
from densesumo.net import RoadGeometry
from densesumo.state import Control


@dataclass
class Neighbours:
    """The vehicles around the ego (centres, headings, speeds, road lanes), for each how long it has been a
    follower behind the overlapping ego (s; 0 if it is not one) and its bumper gap to the car ahead of it in
    its lane (m; none given: no car ahead)."""

    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    v: np.ndarray
    lane: np.ndarray
    behind_for_s: np.ndarray
    gap_ahead_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.gap_ahead_m is None:
            self.gap_ahead_m = np.full(len(self.x), np.inf)

    def subset(self, keep: np.ndarray) -> Neighbours:
        return Neighbours(*(getattr(self, f)[keep] for f in self.FIELDS))


Neighbours.FIELDS = tuple(f.name for f in fields(Neighbours))


def gaps_ahead(x: np.ndarray, lane: np.ndarray, length_m: float) -> np.ndarray:
    """Each car's bumper gap to the next car ahead of it in its road lane (inf for a lane's first)."""
    order = np.lexsort((x, lane))
    xs, ls = x[order], lane[order]
    gap = np.full(len(x), np.inf)
    gap[order[:-1]] = np.where(ls[1:] == ls[:-1], xs[1:] - xs[:-1] - length_m, np.inf)
    return gap


@dataclass
class NeighbourMotion:
    """(M, H+1) worst-case motion of the neighbours at steps 1 … H+1: centre x; at the worst-case speeds along
    the road, y and heading (the middle over the PD's bias) and the half-spread of y over the bias; over every
    speed profile (:meth:`Shield.lateral_motion`), the range of y and of the heading."""

    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    spread: np.ndarray
    y_lo: np.ndarray
    y_hi: np.ndarray
    psi_lo: np.ndarray
    psi_hi: np.ndarray

    def circle_boxes(self, offset: float, every_speed: bool = True) -> tuple[np.ndarray, ...]:
        """(M, H+1, 3) centre x, y and half-extents along and across the road of where each of a car's three
        circles (at −offset, 0, +offset along its heading) may be: over every speed profile, or (``every_speed``
        false) at the worst-case speeds along the road only, its heading the middle one."""
        k = np.array([-offset, 0.0, offset])
        if not every_speed:
            c, s = np.cos(self.psi)[:, :, None], np.sin(self.psi)[:, :, None]
            zero = np.zeros((*self.x.shape, 3))
            return (self.x[:, :, None] + k * c, self.y[:, :, None] + k * s, zero,
                    self.spread[:, :, None] + zero)
        lo, hi = self.psi_lo[:, :, None], self.psi_hi[:, :, None]
        s_lo, s_hi = k * np.sin(lo), k * np.sin(hi)  # sin is monotone on the headings' range (|ψ| < π/2)
        c_lo, c_hi = np.cos(lo), np.cos(hi)
        c_max = np.where((lo <= 0.0) & (hi >= 0.0), 1.0, np.maximum(c_lo, c_hi))
        c_min = np.minimum(c_lo, c_hi)
        x_a, x_b = k * c_min, k * c_max
        y_mid, y_half = 0.5 * (self.y_lo + self.y_hi), 0.5 * (self.y_hi - self.y_lo)
        cx = self.x[:, :, None] + 0.5 * (x_a + x_b)
        cy = y_mid[:, :, None] + 0.5 * (s_lo + s_hi)
        sx = 0.5 * np.abs(x_b - x_a)
        sy = y_half[:, :, None] + 0.5 * np.abs(s_hi - s_lo)
        return cx, cy, sx, sy


@dataclass
class ShieldConfig:
    horizon_steps: int = 25
    """Fallback steps checked after the action (5 s: enough to stop from 8 m/s with the jerk limit)."""
    leader_decel_mps2: float = 2.5
    follower_decel_mps2: float = 2.5
    reaction_s: float = 0.2
    tight_gap_m: float = 3.0
    """A leader closer than this to the car ahead of it (the IDM's largest minimum gap) may stop at the
    emergency deceleration."""
    emergency_decel_mps2: float = 9.0
    accel_max_mps2: float = 3.5
    """The drivers' largest IDM acceleration: how fast a neighbour's speed may grow (its heading's range)."""
    heading_speed_floor_mps: float = 0.4
    """At or below this speed a car's heading is 0 (the authors' rule, ``drivers.lateral_step``)."""
    every_speed: bool = True
    """Neighbours' lateral motion and heading over every speed profile (:meth:`Shield.lateral_motion`); False:
    at the worst-case speeds along the road only, the first shield's model (an admitted action then always
    keeps the fallback admissible; with the profiles, whose set is not closed from one step to the next, in
    all but ~0.1 % of cases: ``tests/test_safety.py``)."""
    ahead_only: bool = False
    """Watch only the cars whose centre is ahead of the ego's (the ``shield-ahead:`` policy, with
    ``every_speed`` false): the ego is kept off the leaders of every lane, the dead end and the road's edges;
    cars behind it, the target lane's follower included, are not its concern. Not safe against a cut-in in front
    of a follower, but it never freezes the ego beside a car behind it."""
    steer_in_emergency: bool = True
    """When nothing is admissible, brake fully with the steering that keeps the predicted clearance largest
    (:meth:`Shield.emergency_control`); False: the fallback's own control (the first shield's)."""
    margin_m: float = 0.05
    """Smallest 3-circle distance that counts as safe."""
    jerks: tuple[float, ...] = (-4.0, -2.0, 0.0, 1.0, 2.0)
    steer_rates: tuple[float, ...] = (-0.4, -0.2, 0.0, 0.2, 0.4)
    accels: tuple[float, ...] = (-4.0, -2.0, 0.0, 1.0, 2.0)
    steers: tuple[float, ...] = (-0.3, -0.1, 0.0, 0.1, 0.3)
    """The grid of alternatives: (jerk, steering rate) for jerk control, (acceleration, steering) for direct."""
    heading_gain: float = 0.3
    steer_gain: float = 1.0
    lateral_kp: float = 3.0
    lateral_kd: float = 2.0
    lateral_bias_m: float = 0.2
    lateral_accel_max_mps2: float = 1.034
    """The background cars' lateral PD (``ScenarioConfig.lateral_*``, docs/benchmark.md, "Background drivers"): the
    others' lateral motion
    is predicted with it, over both ends of its random bias (U = 0 and U = 1), and the check allows for
    the spread between the two."""


@dataclass
class Shield:
    road: RoadGeometry
    ego: EgoConfig = field(default_factory=EgoConfig)
    cfg: ShieldConfig = field(default_factory=ShieldConfig)
    dt: float = 0.2
    length_m: float = 4.0
    width_m: float = 1.8

    def __post_init__(self) -> None:
        self.radius, self.offset = circle_layout(self.length_m, self.width_m)

    # --- the ego's side -------------------------------------------------------------------------
    def first_step(self, ego: EgoState, controls: np.ndarray, mode: str) -> tuple[np.ndarray, ...]:
        """States (x, y, psi, v, a, delta) after one step of each control row ((jerk, rate) or (a, δ))."""
        e = self.ego
        if mode == Control.JERK:
            a = np.clip(ego.a + np.clip(controls[:, 0], *e.jerk_mps3) * self.dt, *e.accel_mps2)
            d = np.clip(ego.delta + np.clip(controls[:, 1], *e.steer_rate_radps) * self.dt, *e.steer_rad)
        elif mode == Control.DIRECT:
            a, d = np.clip(controls[:, 0], *e.accel_mps2), np.clip(controls[:, 1], *e.steer_rad)
        else:
            raise ValueError(f"mode={mode!r}: the shield takes 'jerk' or 'direct' controls")
        n = len(controls)
        x, y, psi, v = propagate_batch(np.full(n, ego.x), np.full(n, ego.y), np.full(n, ego.psi), np.full(n, ego.v),
                                       a, d, self.dt, e)
        return x, y, psi, v, a, d

    def _fallback_limits(self) -> tuple[float, ...]:
        """The fallback's constants, as ``kernels.fallback_step`` takes them after (y, ψ, a, δ, home, dt)."""
        e, c = self.ego, self.cfg
        return (float(e.jerk_mps3[0]), float(e.accel_mps2[0]), float(c.heading_gain), float(c.steer_gain),
                float(e.steer_rad[0]), float(e.steer_rad[1]), float(e.steer_rate_radps[0]),
                float(e.steer_rate_radps[1]))

    def ego_paths(self, ego: EgoState, controls: np.ndarray, mode: str,
                  held_rates: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """(C, H+1) x, y, psi of each control followed by the fallback (step 1 = after the control), or, given
        ``held_rates`` (C,), by full braking with each row's steering rate held."""
        x, y, psi, v, a, d = self.first_step(ego, controls, mode)
        lane_y = np.asarray(self.road.lane_center_y)
        home = lane_y[np.clip(self.road.lane_of_y(y), 0, len(lane_y) - 1)]
        hold = np.full(len(x), held_rates is not None)
        rate = np.zeros(len(x)) if held_rates is None else np.asarray(held_rates, dtype=np.float64)
        return kernels.braking_paths(x, y, psi, v, a, d, home, rate, hold, int(self.cfg.horizon_steps),
                                     float(self.dt), float(self.ego.l_rear_m), float(self.ego.l_front_m),
                                     *self._fallback_limits())

    # --- the others' side -----------------------------------------------------------------------
    def overlapped_lanes(self, y: float, psi: float) -> tuple[int, int]:
        hy = half_extent_y(psi, self.length_m, self.width_m)
        lo, hi = self.road.lane_of_y(np.array([y - hy, y + hy]))
        return int(lo), int(hi)

    def neighbour_paths(self, ego_x: float, ego_y: float, ego_psi: float, nb: Neighbours) -> tuple[np.ndarray, ...]:
        """(M, H+1) worst-case x, y of the neighbours at steps 1 … H+1 (y: the middle of the lateral
        spread, :meth:`neighbour_motion` has the rest)."""
        m = self.neighbour_motion(ego_x, ego_y, ego_psi, nb)
        return m.x, m.y

    def neighbour_motion(self, ego_x: float, ego_y: float, ego_psi: float, nb: Neighbours) -> NeighbourMotion:
        """The neighbours' worst-case motion at steps 1 … H+1.

        Along the road as SUMO steps them, with the worst-case speeds; across it by the drivers layer's
        lateral PD (a stopped car too slides towards its lane centre, up to 2 cm a step), from the offset
        and heading it has now, for both ends of the PD's random bias (:meth:`lateral_motion`).
        """
        cfg = self.cfg
        t = np.arange(1, cfg.horizon_steps + 2) * self.dt  # (H+1,)
        lo, hi = self.overlapped_lanes(ego_y, ego_psi)
        in_lanes = (nb.lane >= lo) & (nb.lane <= hi)
        leader = in_lanes & (nb.x > ego_x)
        follower = in_lanes & ~leader
        leader_decel = np.where(nb.gap_ahead_m < cfg.tight_gap_m, cfg.emergency_decel_mps2, cfg.leader_decel_mps2)
        decel = np.where(leader, leader_decel, np.where(follower, cfg.follower_decel_mps2, 0.0))
        delay = np.where(follower, np.maximum(cfg.reaction_s - nb.behind_for_s, 0.0), 0.0)
        tb = np.maximum(t[None, :] - delay[:, None], 0.0)  # braking time up to the end of each step
        # SUMO's ballistic update (``sim.base_options``): a car moves by the mean of its speeds at the start
        # and the end of the step × dt, v·dt/2 in the step it stops in
        v_steps = np.maximum(nb.v[:, None] - decel[:, None] * tb, 0.0)
        v_before = np.concatenate([nb.v[:, None], v_steps[:, :-1]], axis=1)
        x = nb.x[:, None] + np.cumsum(0.5 * (v_before + v_steps), axis=1) * self.dt
        return self.lateral_motion(nb, v_steps, x)

    def lateral_motion(self, nb: Neighbours, v_steps: np.ndarray, x: np.ndarray | None = None) -> NeighbourMotion:
        """The neighbours' motion across the road at steps 1 … H+1, their speeds along it at steps 1 … H+1
        being ``v_steps`` (M, H+1) in the worst case and their centres ``x`` (default: where they are now).

        By the drivers layer's lateral PD from the offset and heading each car has now, for both ends of its
        random bias and for five speed profiles, since the authors' heading rule ties a car's heading to its
        speed (0 at ≤ 0.4 m/s, where its lateral speed restarts from 0; above, the direction of its velocity,
        so a car crawling just above 0.4 m/s turns far off the road): ``v_steps``; braking at the emergency
        deceleration down to a crawl just above 0.4 m/s; stopping at once, then crawling; speeding up at the
        drivers' largest IDM acceleration; stopping at the emergency deceleration. ``y`` and ``spread`` are
        the middle and half-range of where the centre may be, ``psi`` the PD's heading at ``v_steps`` (the
        middle over the bias), ``psi_lo``…``psi_hi`` the heading's range over all of them. On real dense starts
        this range holds a car's heading 1–7 steps on but for ~0.3 % of cases, by ≤ 0.11 rad, and the boxes of
        its circles hold them but for a few mm (``tests/test_safety.py``).
        """
        cfg, dt, floor = self.cfg, self.dt, self.cfg.heading_speed_floor_mps
        centre = np.asarray(self.road.lane_center_y)[np.clip(nb.lane, 0, len(self.road.lane_center_y) - 1)]
        n, h = len(nb.x), cfg.horizon_steps + 1
        # the drivers layer uses the last step's speed: now's, then those of steps 1 … H
        base = np.concatenate([nb.v[None, :], v_steps[:, :-1].T], axis=0)  # (H+1, M)
        t0 = np.arange(h)[:, None] * dt  # the start of each step
        stop = np.maximum(nb.v[None, :] - cfg.emergency_decel_mps2 * t0, 0.0)
        crawl = np.maximum(stop, floor + 0.01)
        restart = np.vstack([base[:1], np.zeros((1, n)), np.full((h - 2, n), floor + 0.01)])
        accel = nb.v[None, :] + cfg.accel_max_mps2 * t0
        profiles = (base, crawl, restart, accel, stop)
        speeds = np.concatenate([p for p in profiles for _ in (0, 1)], axis=1)  # (H+1, 8M): profile, then U
        rows = 2 * len(profiles)
        crawling = np.repeat([p is crawl or p is restart for p in profiles], 2 * n)  # kept just above the floor
        offs, heads = kernels.lateral_envelope(
            np.tile(nb.y - centre, rows), np.tile(nb.psi, rows), np.ascontiguousarray(speeds),
            np.tile(np.repeat([0.0, 1.0], n), len(profiles)), crawling, dt, cfg.lateral_kp, cfg.lateral_kd,
            cfg.lateral_bias_m, cfg.lateral_accel_max_mps2, floor)
        offs, heads = offs.reshape(rows, n, h), heads.reshape(rows, n, h)
        return NeighbourMotion(nb.x[:, None] + np.zeros((1, h)) if x is None else x,
                               centre[:, None] + 0.5 * (offs[0] + offs[1]), 0.5 * (heads[0] + heads[1]),
                               0.5 * np.abs(offs[0] - offs[1]), centre[:, None] + offs.min(axis=0),
                               centre[:, None] + offs.max(axis=0), heads.min(axis=0), heads.max(axis=0))

    # --- the check ------------------------------------------------------------------------------
    def admissible(self, ego: EgoState, controls: np.ndarray, mode: str, nb: Neighbours) -> np.ndarray:
        """Which control rows leave the fallback collision-free against the worst case (bool per row)."""
        return self.first_contact(ego, controls, mode, nb) > self.cfg.horizon_steps

    def first_contact(self, ego: EgoState, controls: np.ndarray, mode: str, nb: Neighbours) -> np.ndarray:
        """For each control row, the first of the steps 1 … H+1 (counted from 0) at which its path — the
        control, then the fallback — meets the worst case: a neighbour, the deadend or the road's edge; H+1 if
        none (the row is admissible)."""
        controls = np.atleast_2d(np.asarray(controls, dtype=np.float64))
        ex, ey, ep = self.ego_paths(ego, controls, mode)  # (C, K)
        first = self._edge_contact(ex, ey, ep)
        nb = self._near(ego, nb)
        if len(nb.x):
            first = np.minimum(first, self._first_touch(ego, ex, ey, ep, nb))
        return first

    def _edge_contact(self, ex, ey, ep) -> np.ndarray:
        """The first step of each path at which the ego passes the deadend or leaves the road (K if never)."""
        # the deadend: no front bumper past the end of lane 0 while the centre is in it
        front = ex + 0.5 * self.length_m * np.cos(ep)
        bad = (self.road.lane_of_y(ey) <= 0) & (front > self.road.deadend_x)
        # the road's edges, as the env's offroad rule has them (past the deadend lane 1 is the lowest)
        lane_y = self.road.lane_center_y
        low = np.where(ex <= self.road.deadend_x, lane_y[0], lane_y[1])
        bad |= (ey < low - OFFROAD_M) | (ey > lane_y[-1] + OFFROAD_M)
        return np.where(bad.any(axis=1), np.argmax(bad, axis=1), ex.shape[1])

    def _near(self, ego: EgoState, nb: Neighbours) -> Neighbours:
        """The neighbours the check considers: within 60 m along the road and 8 m across (ahead of the ego's
        centre only, with ``ahead_only``)."""
        near = (np.abs(nb.x - ego.x) < 60.0) & (np.abs(nb.y - ego.y) < 8.0)
        return nb.subset(near & (nb.x > ego.x) if self.cfg.ahead_only else near)

    def _by_lanes(self, ego: EgoState, ex, ey, ep, nb: Neighbours):
        """The paths grouped by the lanes the ego's body overlaps after their first step, which set the worst
        case: (rows, the ego's circles (R, K, 3) x and y, whether it moves at each step (R, K), the motion)."""
        # a neighbour's swing at a speed off the worst case along the road counts while the ego moves: a car that
        # turns into the stopped ego is at fault, and the ego could not get out of its way
        px = np.concatenate([np.full((len(ex), 1), ego.x), ex], axis=1)
        py = np.concatenate([np.full((len(ex), 1), ego.y), ey], axis=1)
        moving = np.hypot(np.diff(px, axis=1), np.diff(py, axis=1)) > 1e-6
        x1, y1, p1 = ex[:, 0], ey[:, 0], ep[:, 0]
        keys = [self.overlapped_lanes(float(y), float(p)) for y, p in zip(y1, p1, strict=True)]
        k = np.array([-self.offset, 0.0, self.offset])
        for key in sorted(set(keys)):
            rows = np.array([i for i, kk in enumerate(keys) if kk == key])
            r = rows[0]
            motion = self.neighbour_motion(float(x1[r]), float(y1[r]), float(p1[r]), nb)
            gx = ex[rows][:, :, None] + k * np.cos(ep[rows])[:, :, None]  # (R, K, 3)
            gy = ey[rows][:, :, None] + k * np.sin(ep[rows])[:, :, None]
            yield rows, gx, gy, moving[rows], motion

    def _first_touch(self, ego: EgoState, ex, ey, ep, nb: Neighbours) -> np.ndarray:
        first = np.empty(len(ex), dtype=np.int64)
        reach = (2.0 * self.radius + self.cfg.margin_m) ** 2  # a neighbour's circle anywhere in its box:
        for rows, gx, gy, moving, motion in self._by_lanes(ego, ex, ey, ep, nb):
            narrow = motion.circle_boxes(self.offset, False)
            wide = motion.circle_boxes(self.offset) if self.cfg.every_speed else narrow
            first[rows] = kernels.paths_first_contact(gx, gy, moving, *wide, *narrow, reach)  # every pair, step
        return first

    def clearance(self, ego: EgoState, ex, ey, ep, nb: Neighbours) -> np.ndarray:
        """Each path's smallest clearance while the ego moves (m between the circles' rims, negative where
        they overlap, −2r inside a box; inf if it never moves or nobody is near) to the neighbours' motion at the
        worst-case speeds along the road (:meth:`NeighbourMotion.circle_boxes`, not over every speed)."""
        out = np.full(len(ex), np.inf)
        nb = self._near(ego, nb)
        if len(nb.x):
            for rows, gx, gy, moving, motion in self._by_lanes(ego, ex, ey, ep, nb):
                out[rows] = kernels.paths_clearance(gx, gy, moving, *motion.circle_boxes(self.offset, False))
        return out - 2.0 * self.radius

    def grid(self, mode: str) -> np.ndarray:
        a, b = (self.cfg.jerks, self.cfg.steer_rates) if mode == Control.JERK else (self.cfg.accels, self.cfg.steers)
        return np.array([(u, w) for u in a for w in b], dtype=np.float64)

    def scale(self, mode: str) -> np.ndarray:
        e = self.ego
        lim = (e.jerk_mps3, e.steer_rate_radps) if mode == Control.JERK else (e.accel_mps2, e.steer_rad)
        return np.array([lim[0][1] - lim[0][0], lim[1][1] - lim[1][0]])

    def fallback_control(self, ego: EgoState, mode: str) -> np.ndarray:
        """The fallback's own first control from the current state."""
        e = self.ego
        lane_y = np.asarray(self.road.lane_center_y)
        home = float(lane_y[min(max(int(self.road.lane_of_y(ego.y)), 0), len(lane_y) - 1)])
        a, d = kernels.fallback_step(float(ego.y), float(ego.psi), float(ego.a), float(ego.delta), home,
                                     float(self.dt), *self._fallback_limits())
        if mode == Control.DIRECT:
            return np.array([a, d])
        return np.array([(a - ego.a) / self.dt, np.clip((d - ego.delta) / self.dt, *e.steer_rate_radps)])

    def filter(self, ego: EgoState, proposal: np.ndarray, mode: str, nb: Neighbours) -> tuple[np.ndarray, bool]:
        """The control to apply, and whether the shield changed the proposal."""
        proposal = np.asarray(proposal, dtype=np.float64)
        if self.admissible(ego, proposal[None], mode, nb)[0]:
            return proposal, False
        cands = self.grid(mode)
        ok = self.admissible(ego, cands, mode, nb)
        if ok.any():
            dist = np.linalg.norm((cands[ok] - proposal) / self.scale(mode), axis=1)
            return cands[ok][int(np.argmin(dist))], True
        return self.emergency_control(ego, mode, nb), True

    def emergency_plans(self, ego: EgoState, mode: str) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """The plans for when nothing is admissible: the fallback, then full braking with each steering rate
        of the grid held (jerk control) or each steering of the grid (direct): their first controls (P, 2) and
        paths ((P, H+1) x, y, ψ; step 1 = after the first control)."""
        e = self.ego
        fallback = self.fallback_control(ego, mode)
        if mode == Control.JERK:
            rates = np.asarray(self.cfg.steer_rates, dtype=np.float64)
            first = np.column_stack([np.full(len(rates), e.jerk_mps3[0]), rates])
        else:
            first = np.column_stack([np.full(len(self.cfg.steers), e.accel_mps2[0]), self.cfg.steers])
            rates = np.zeros(len(first))
        paths = zip(self.ego_paths(ego, fallback[None], mode), self.ego_paths(ego, first, mode, rates), strict=True)
        return np.vstack([fallback, first]), tuple(np.vstack(p) for p in paths)

    def emergency_control(self, ego: EgoState, mode: str, nb: Neighbours) -> np.ndarray:
        """Nothing is admissible: the first control of the emergency plan (:meth:`emergency_plans`) that keeps the
        largest clearance while the ego moves (:meth:`clearance`) and stays on the road longest; the fallback
        where they tie (``ShieldConfig.steer_in_emergency`` false: the fallback always)."""
        if not self.cfg.steer_in_emergency:
            return self.fallback_control(ego, mode)
        controls, (ex, ey, ep) = self.emergency_plans(ego, mode)
        edge = self._edge_contact(ex, ey, ep)
        score = np.where(edge < ex.shape[1], -1e6 + edge, self.clearance(ego, ex, ey, ep, nb))
        return controls[int(np.argmax(score))]  # the first of the best: the fallback where it ties


def followers_behind(shield: Shield, ego: EgoState, x: np.ndarray, lane: np.ndarray) -> np.ndarray:
    """Which of these vehicles are followers behind the ego in a lane its body overlaps."""
    lo, hi = shield.overlapped_lanes(ego.y, ego.psi)
    return (lane >= lo) & (lane <= hi) & (x <= ego.x)


class ShieldFilter:
    """The shield over an episode: it remembers since when each follower has been behind the
    overlapping ego (its reaction time counts from then) and counts its interventions."""

    def __init__(self, shield: Shield) -> None:
        self.shield = shield
        self.reset()

    @classmethod
    def for_env(cls, env, cfg: ShieldConfig | None = None) -> ShieldFilter:
        """A shield with the road, ego limits, step and car size of a ``DenseMergeEnv``."""
        scn = env.scenario
        cfg = replace(cfg or ShieldConfig(), lateral_kp=scn.lateral_kp, lateral_kd=scn.lateral_kd,
                      lateral_bias_m=scn.lateral_bias_m, lateral_accel_max_mps2=scn.lateral_accel_max_mps2,
                      tight_gap_m=scn.idm_min_gap_m[1], emergency_decel_mps2=scn.emergency_decel_mps2,
                      accel_max_mps2=scn.idm_accel_mps2[1])
        return cls(Shield(env.road, env.ego_cfg, cfg, dt=scn.dt_s, length_m=scn.vehicle_length_m,
                          width_m=scn.vehicle_width_m))

    def reset(self) -> None:
        self._since: dict[int, float] = {}
        self.steps = self.interventions = 0

    def __call__(self, frame, controls: np.ndarray, mode: str) -> tuple[np.ndarray, bool]:
        """Filter the physical ``controls`` the ego would take in ``frame`` (a ``world.Frame``)."""
        behind = followers_behind(self.shield, frame.ego, frame.x, frame.lane)
        now = frame.time_s
        self._since = {int(i): self._since.get(int(i), now) for i in frame.idx[behind]}
        behind_for = np.array([now - self._since.get(int(i), now) for i in frame.idx])
        nb = Neighbours(frame.x, frame.y, frame.psi, frame.v, frame.lane, behind_for,
                        gaps_ahead(frame.x, frame.lane, self.shield.length_m))
        out, changed = self.shield.filter(frame.ego, np.asarray(controls, dtype=np.float64), mode, nb)
        self.steps += 1
        self.interventions += bool(changed)
        return out, changed

    @property
    def intervention_rate(self) -> float:
        return self.interventions / max(self.steps, 1)
