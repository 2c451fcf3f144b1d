"""A safety shield for any policy (docs/benchmark.md, "Safety shield and fault attribution"): admit an action only if
the ego can still stop safely after it.

An action is *admissible* when, after taking it for one step, a **fallback** — jerk-limited braking to a
stop (jerk −4 m/s³ down to −4 m/s²) while steering back towards the centre of the lane that holds the
ego's centre — stays collision-free for the whole horizon against **worst-case neighbours**:

- a leader (ahead of the ego's centre) in any lane the ego's body overlaps brakes at 2.5 m/s² from now;
- a follower (behind it) in such a lane reacts 0.2 s after it first found itself behind the overlapping
  ego, then brakes at 2.5 m/s² (the reaction time is counted from that moment, so the model stays the
  same from one step to the next, which is what makes an admitted action keep the fallback admissible);
- everyone else keeps its velocity;

and the ego does not pass the end of lane 0 with its centre in it. If the policy's proposal is not
admissible, the admissible action nearest to it on a small grid is taken; if none is, the fallback's own
first control. Probing into the target lane stays allowed as long as the follower there could still stop
behind the ego: that is how a yielding follower lets the ego in. Everything is numpy over the candidate
actions at once; no SUMO here.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from densesumo import kernels
from densesumo.config import EgoConfig
from densesumo.drivers import lateral_step
from densesumo.ego import EgoState, propagate_batch
from densesumo.geometry import circle_layout, half_extent_y
from densesumo.net import RoadGeometry
from densesumo.state import Control


@dataclass
class Neighbours:
    """The vehicles around the ego (centres, headings, speeds, road lanes) and, for each, how long it has
    been a follower behind the overlapping ego (s; 0 if it is not one)."""

    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    v: np.ndarray
    lane: np.ndarray
    behind_for_s: np.ndarray


@dataclass
class ShieldConfig:
    horizon_steps: int = 25
    """Fallback steps checked after the action (5 s: enough to stop from 8 m/s with the jerk limit)."""
    leader_decel_mps2: float = 2.5
    follower_decel_mps2: float = 2.5
    reaction_s: float = 0.2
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

    def ego_paths(self, ego: EgoState, controls: np.ndarray, mode: str) -> tuple[np.ndarray, ...]:
        """(C, H+1) x, y, psi of each control followed by the fallback (step 1 = after the control)."""
        x, y, psi, v, a, d = self.first_step(ego, controls, mode)
        lane_y = np.asarray(self.road.lane_center_y)
        home = lane_y[np.clip(self.road.lane_of_y(y), 0, len(lane_y) - 1)]
        return kernels.fallback_paths(x, y, psi, v, a, d, home, int(self.cfg.horizon_steps), float(self.dt),
                                      float(self.ego.l_rear_m), float(self.ego.l_front_m), *self._fallback_limits())

    # --- the others' side -----------------------------------------------------------------------
    def overlapped_lanes(self, y: float, psi: float) -> tuple[int, int]:
        hy = half_extent_y(psi, self.length_m, self.width_m)
        lo, hi = self.road.lane_of_y(np.array([y - hy, y + hy]))
        return int(lo), int(hi)

    def neighbour_paths(self, ego_x: float, ego_y: float, ego_psi: float, nb: Neighbours) -> tuple[np.ndarray, ...]:
        """(M, H+1) worst-case x, y of the neighbours at steps 1 … H+1 (y: the middle of the lateral
        spread, :meth:`neighbour_motion` has the rest)."""
        x, y, _, _ = self.neighbour_motion(ego_x, ego_y, ego_psi, nb)
        return x, y

    def neighbour_motion(self, ego_x: float, ego_y: float, ego_psi: float, nb: Neighbours) -> tuple[np.ndarray, ...]:
        """(M, H+1) worst-case x, y, heading and lateral half-spread (m) of the neighbours at steps 1 … H+1.

        Along the road as SUMO steps them, with the worst-case speeds; across it by the drivers layer's
        lateral PD (a stopped car too slides towards its lane centre, up to 2 cm a step), from the offset
        and heading it has now, for both ends of the PD's random bias: y is the middle of the two, the
        half-spread the distance from it to either.
        """
        cfg = self.cfg
        t = np.arange(1, cfg.horizon_steps + 2) * self.dt  # (H+1,)
        lo, hi = self.overlapped_lanes(ego_y, ego_psi)
        in_lanes = (nb.lane >= lo) & (nb.lane <= hi)
        leader = in_lanes & (nb.x > ego_x)
        follower = in_lanes & ~leader
        decel = np.where(leader, cfg.leader_decel_mps2, np.where(follower, cfg.follower_decel_mps2, 0.0))
        delay = np.where(follower, np.maximum(cfg.reaction_s - nb.behind_for_s, 0.0), 0.0)
        tb = np.maximum(t[None, :] - delay[:, None], 0.0)  # braking time up to the end of each step
        # SUMO's ballistic update (``sim.base_options``): a car moves by the mean of its speeds at the start
        # and the end of the step × dt, v·dt/2 in the step it stops in
        v_steps = np.maximum(nb.v[:, None] - decel[:, None] * tb, 0.0)
        v_before = np.concatenate([nb.v[:, None], v_steps[:, :-1]], axis=1)
        x = nb.x[:, None] + np.cumsum(0.5 * (v_before + v_steps), axis=1) * self.dt
        return (x, *self.lateral_motion(nb, v_steps))

    def lateral_motion(self, nb: Neighbours, v_steps: np.ndarray) -> tuple[np.ndarray, ...]:
        """(M, H+1) y, heading and half-spread of the neighbours across the road, their speeds at steps
        1 … H+1 being ``v_steps`` (see :meth:`neighbour_motion`)."""
        cfg = self.cfg
        # across: the PD from the lateral offset and heading each car has now (its lane: the road lane)
        centre = np.asarray(self.road.lane_center_y)[np.clip(nb.lane, 0, len(self.road.lane_center_y) - 1)]
        n = len(nb.x)
        off = np.concatenate([nb.y - centre, nb.y - centre])  # bias U = 0, then U = 1
        head = np.concatenate([nb.psi, nb.psi])
        u = np.concatenate([np.zeros(n), np.ones(n)])
        # the drivers layer uses the last step's speed: now's, then those of steps 1 … H
        speeds = np.concatenate([nb.v[None, :], v_steps[:, :-1].T], axis=0)  # (H+1, M)
        speeds = np.concatenate([speeds, speeds], axis=1)  # (H+1, 2M), row k contiguous
        offs, heads = [], []
        for k in range(cfg.horizon_steps + 1):
            off, head = lateral_step(off, head, speeds[k], u, self.dt, cfg.lateral_kp, cfg.lateral_kd,
                                     cfg.lateral_bias_m, cfg.lateral_accel_max_mps2)
            offs.append(off)
            heads.append(head)
        offs, heads = np.stack(offs, 1), np.stack(heads, 1)  # (2M, H+1)
        y = centre[:, None] + 0.5 * (offs[:n] + offs[n:])
        spread = 0.5 * np.abs(offs[:n] - offs[n:])
        return y, 0.5 * (heads[:n] + heads[n:]), spread

    # --- the check ------------------------------------------------------------------------------
    def admissible(self, ego: EgoState, controls: np.ndarray, mode: str, nb: Neighbours) -> np.ndarray:
        """Which control rows leave the fallback collision-free against the worst case (bool per row)."""
        controls = np.atleast_2d(np.asarray(controls, dtype=np.float64))
        ex, ey, ep = self.ego_paths(ego, controls, mode)  # (C, K)
        ok = np.ones(len(controls), dtype=bool)
        # the deadend: no front bumper past the end of lane 0 while the centre is in it
        front = ex + 0.5 * self.length_m * np.cos(ep)
        ok &= ~np.any((self.road.lane_of_y(ey) <= 0) & (front > self.road.deadend_x), axis=1)
        # the road's edges, as the env's offroad rule has them (past the deadend lane 1 is the lowest)
        lane_y = self.road.lane_center_y
        low = np.where(ex <= self.road.deadend_x, lane_y[0], lane_y[1])
        ok &= ~np.any((ey < low - 1.5) | (ey > lane_y[-1] + 1.5), axis=1)
        if len(nb.x):
            near = (np.abs(nb.x - ego.x) < 60.0) & (np.abs(nb.y - ego.y) < 8.0)
            if near.any():
                sub = Neighbours(*(getattr(nb, f)[near] for f in ("x", "y", "psi", "v", "lane", "behind_for_s")))
                ok &= self._clear(ego, ex, ey, ep, sub)
        return ok

    def _clear(self, ego: EgoState, ex, ey, ep, nb: Neighbours) -> np.ndarray:
        # the worst case is set by the lanes the ego's body overlaps after each control: group by them
        x1, y1, p1 = ex[:, 0], ey[:, 0], ep[:, 0]
        keys = [self.overlapped_lanes(float(y), float(p)) for y, p in zip(y1, p1, strict=True)]
        ok = np.ones(len(ex), dtype=bool)
        k = np.array([-self.offset, 0.0, self.offset])
        for key in set(keys):
            rows = np.array([i for i, kk in enumerate(keys) if kk == key])
            r = rows[0]
            ox, oy, opsi, spread = self.neighbour_motion(float(x1[r]), float(y1[r]), float(p1[r]), nb)  # (M, K)
            cx = ox[:, :, None] + k * np.cos(opsi)[:, :, None]  # (M, K, 3)
            cy = oy[:, :, None] + k * np.sin(opsi)[:, :, None]
            gx = ex[rows][:, :, None] + k * np.cos(ep[rows])[:, :, None]  # (R, K, 3)
            gy = ey[rows][:, :, None] + k * np.sin(ep[rows])[:, :, None]
            reach = (2.0 * self.radius + self.cfg.margin_m) ** 2  # a neighbour anywhere within its spread:
            ok[rows] = kernels.paths_clear(gx, gy, cx, cy, spread, reach)  # every circle pair, every step
        return ok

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
        return self.fallback_control(ego, mode), True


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
                      lateral_bias_m=scn.lateral_bias_m, lateral_accel_max_mps2=scn.lateral_accel_max_mps2)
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
        nb = Neighbours(frame.x, frame.y, frame.psi, frame.v, frame.lane, behind_for)
        out, changed = self.shield.filter(frame.ego, np.asarray(controls, dtype=np.float64), mode, nb)
        self.steps += 1
        self.interventions += bool(changed)
        return out, changed

    @property
    def intervention_rate(self) -> float:
        return self.interventions / max(self.steps, 1)
