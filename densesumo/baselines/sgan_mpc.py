"""SGAN+MPC (Bae et al., ACC 2020; docs/benchmark.md, "Baselines"): a Monte-Carlo MPC whose constraints come from a
learned,
cooperation-aware prediction of the neighbours.

Every step (0.2 s):

1. the vehicles of the frame are added to an 8-frame history (by their registry index: ids are never
   reused within an episode);
2. until the ego has 8 frames, it keeps its lane with IDM (the authors did the same);
3. 200 control sequences over 1 s (5 steps) are drawn within the ego's jerk and steering-rate limits
   (the authors drew accelerations up to ±10 m/s² per step; ours is jerk-controlled — a stated deviation)
   and rolled out with the ego's own bicycle model;
4. the predictor gives every neighbour within 15 m of the ego its future *for each candidate* (the
   candidate's states are the decoder's input: the neighbours react to the plan), in one batched forward
   pass; vehicles farther out are predicted at constant velocity;
5. a candidate is feasible if every predicted 3-circle distance stays > 0.3 m, it does not pass the
   deadend in lane 0 and stays on the road (the authors did not check the road; we do, as our MPC);
6. the cheapest feasible candidate's first control is applied; a full brake when none is feasible.

Cost (authors' weights): Σ_k λ_v(v−v_des)² + λ_div(|e_lat|+1)² + λ_δ δ² + λ_a a² + λ_Δδ Δδ² + λ_Δa Δa²,
1000, 10000, 500, 100, 10, 1, e_lat the offset from the target lane's centre — plus, a stated deviation,
the speed and lateral terms over a 2 s coast beyond the plan (``MCConfig.preview_s``; see there why).

Predictors (:class:`Prediction`): ``learned`` (the trained model), ``cv`` (constant velocity: a lower
bound on what prediction buys) and ``perfect`` (the drivers' true models stepped ahead with their
privileged parameters: IDM behind their leader or behind the candidate ego when the cooperation rule
says they yield — an upper bound on what a predictor can know; the per-step coin flip of p_c is not
knowable, so a perceived ego is yielded to when p_c ≥ 0.5).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass

import numpy as np

from densesumo.baselines.mpc import leaves_road
from densesumo.config import EgoConfig
from densesumo.drivers import idm_accel
from densesumo.ego import propagate_batch
from densesumo.geometry import circle_layout
from densesumo.net import RoadGeometry
from densesumo.prediction import samples as sm


@dataclass(frozen=True)
class MCConfig:
    candidates: int = 200
    steps: int = 5
    v_des: float = 5.0
    weights: tuple[float, float, float, float, float, float] = (1000.0, 10000.0, 500.0, 100.0, 10.0, 1.0)
    """λ_v, λ_div, λ_δ, λ_a, λ_Δδ, λ_Δa (authors)."""
    clearance_m: float = 0.3
    preview_s: float = 2.0
    """The stage cost's speed and lateral terms are also summed over this long a coast beyond the plan (its
    last state held at constant speed and heading). Our ego's heading changes at ≤ 0.4 rad/s, so within 1 s
    it cannot undo a heading that will overshoot the target lane, which the authors' point mass (lateral
    acceleration up to ±10 m/s² per step) could: without the preview, the authors' cost turns the ego in at
    ~40° and parks it diagonally across the line (measured). 0 gives the authors' cost exactly."""
    cv_range_m: float = 40.0
    """Vehicles within this distance along x (but beyond the predictor's 15 m) are checked at constant
    velocity."""


class History:
    """The last ``HISTORY`` frames of every vehicle near the ego, keyed by registry index."""

    def __init__(self) -> None:
        self.frames: deque = deque(maxlen=sm.HISTORY)

    def reset(self) -> None:
        self.frames.clear()

    def push(self, frame) -> None:
        order = np.argsort(frame.idx, kind="stable")
        e = frame.ego
        self.frames.append((frame.idx[order], np.stack([frame.x, frame.y, frame.psi, frame.v], axis=1)[order],
                            np.array([e.x, e.y, e.psi, e.v]), order))

    @property
    def ready(self) -> bool:
        return len(self.frames) == sm.HISTORY

    def scene(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(hist (A, 8, 4) with the ego in slot 0 and the others by distance along x, the target slots (T,),
        the rows of the targets in the current frame (T,))."""
        idx_now, st_now, ego_now, order_now = self.frames[-1]
        hist_all = np.empty((len(idx_now), sm.HISTORY, 4))
        have = np.ones(len(idx_now), dtype=bool)
        for k, (idx, st, _, _) in enumerate(self.frames):
            pos = np.searchsorted(idx, idx_now)
            pos_c = np.minimum(pos, max(len(idx) - 1, 0))
            found = (pos < len(idx)) & (idx[pos_c] == idx_now) if len(idx) else np.zeros(len(idx_now), bool)
            have &= found
            hist_all[:, k] = st[pos_c] if len(idx) else 0.0
        dx = np.abs(st_now[:, 0] - ego_now[0])
        key = np.where(have & (dx <= sm.SCENE_RANGE_M), dx, np.inf)
        slot = np.argsort(key, kind="stable")[: sm.MAX_AGENTS - 1]
        slot = slot[key[slot] < np.inf]
        ego_hist = np.stack([f[2] for f in self.frames])
        hist = np.concatenate([ego_hist[None], hist_all[slot]])
        dist = np.hypot(st_now[slot, 0] - ego_now[0], st_now[slot, 1] - ego_now[1])
        targets = np.flatnonzero(dist <= sm.TARGET_RANGE_M)[: sm.MAX_TARGETS] + 1
        return hist, targets, order_now[slot[targets - 1]]


class Prediction(ABC):
    """Future positions of the target vehicles for every candidate: ``(C, T, H, 2)`` absolute x, y."""

    name = "base"
    dt = 0.2
    """Step length (s); :class:`SganMPC` sets it to its own."""

    @abstractmethod
    def __call__(self, hist, targets, road, ego_future, frame, target_rows) -> np.ndarray:
        """``hist`` (A, 8, 4) the scene's histories (ego first), ``targets`` (T,) their slots, ``ego_future``
        (C, H, 4) the candidates' ego states, ``frame`` the current frame, ``target_rows`` (T,) the targets'
        rows in it."""


class ConstantVelocity(Prediction):
    name = "cv"

    def __call__(self, hist, targets, road, ego_future, frame, target_rows):
        ref = hist[targets, -1]  # (T, 4)
        disp = sm.constant_velocity(ref, ego_future.shape[1], self.dt)
        return np.broadcast_to(ref[None, :, None, :2] + disp[None], (ego_future.shape[0], *disp.shape))


class Learned(Prediction):
    name = "learned"

    def __init__(self, model) -> None:
        import torch

        torch.set_num_threads(1)  # one decision is small: more threads only contend (7× slower beside other work)
        self.model = model
        self.torch = torch

    def __call__(self, hist, targets, road, ego_future, frame, target_rows):
        torch = self.torch
        from densesumo.prediction.model import most_likely

        a = len(hist)
        is_ego = np.zeros(a, dtype=bool)
        is_ego[0] = True
        feats = sm.history_features(hist, hist[:1], is_ego, np.full(a, road.deadend_x),
                                    np.full(a, road.lane_center_y[0]), np.full(a, road.lane_width_m))
        cells = sm.pool_cells(hist[None, :, -1, 0], hist[None, :, -1, 1], np.ones((1, a), bool), targets[None],
                              np.array([road.lane_width_m]))
        ref = hist[targets, -1]  # (T, 4)
        c, h = ego_future.shape[:2]
        plan = sm.plan_features(ego_future[:, None], ref[None], self.dt)  # (C, T, H, 4)
        with torch.inference_mode():
            state = self.model.encode(torch.from_numpy(feats[None]), torch.ones(1, a), torch.from_numpy(targets[None]),
                                      torch.from_numpy(cells))[0]  # (T, D)
            n_t = len(targets)
            res, logits = self.model.decode(state.repeat(c, 1), torch.from_numpy(plan.reshape(c * n_t, h, 4)))
            disp = most_likely(res, logits).numpy().reshape(c, n_t, h, 2)
        cv = sm.constant_velocity(ref, h, self.dt)
        return ref[None, :, None, :2] + cv[None] + disp


class Perfect(Prediction):
    """The drivers' true IDM models and cooperation rule, stepped ahead for each candidate."""

    name = "perfect"

    def __init__(self, env) -> None:
        self.env = env

    def __call__(self, hist, targets, road, ego_future, frame, target_rows):
        env = self.env
        cfg = env.scenario
        p = env.driver_models(frame.idx[target_rows])
        ref = hist[targets, -1]  # (T, 4)
        c, h = ego_future.shape[:2]
        # each target's same-lane leader now, held at constant velocity
        lane = frame.lane[target_rows]
        ahead = (frame.lane[None, :] == lane[:, None]) & (frame.x[None, :] > ref[:, :1] + 0.1)  # (T, N)
        lead_x = np.where(ahead, frame.x[None, :], np.inf)
        k = lead_x.argmin(axis=1)
        lead_gap = lead_x[np.arange(len(k)), k] - ref[:, 0] - cfg.vehicle_length_m if len(frame.x) \
            else np.full(len(targets), np.inf)
        lead_v = np.where(np.isfinite(lead_gap), frame.v[k] if len(frame.x) else 0.0, 0.0)
        half_w = cfg.vehicle_width_m / 2
        lane_y = np.asarray(road.lane_center_y)[np.clip(lane, 0, len(road.lane_center_y) - 1)]
        x = np.broadcast_to(ref[:, 0], (c, len(targets))).copy()
        v = np.broadcast_to(ref[:, 3], (c, len(targets))).copy()
        lx = np.broadcast_to(ref[:, 0] + cfg.vehicle_length_m + lead_gap, (c, len(targets))).copy()
        out = np.empty((c, len(targets), h, 2))
        for k in range(h):
            ex, ey, epsi = ego_future[:, k, 0][:, None], ego_future[:, k, 1][:, None], ego_future[:, k, 2][:, None]
            hy = 0.5 * cfg.vehicle_length_m * np.abs(np.sin(epsi)) + 0.5 * cfg.vehicle_width_m * np.abs(np.cos(epsi))
            overlap = (ey + hy > ref[:, 1] - half_w) & (ey - hy < ref[:, 1] + half_w)
            reach = 0.5 * road.lane_width_m + p["percept_m"]
            perceived = (ey + hy > lane_y - reach) & (ey - hy < lane_y + reach)
            yields = (ex > x) & (overlap | (perceived & (p["p_coop"] >= 0.5)))
            gap_ego = ex - x - cfg.vehicle_length_m
            gap_lead = lx - x - cfg.vehicle_length_m
            use_ego = yields & (gap_ego < gap_lead)
            gap = np.where(use_ego, gap_ego, gap_lead)
            vl = np.where(use_ego, ego_future[:, k, 3][:, None], lead_v)
            acc = idm_accel(v, p["v0"], np.maximum(gap, 0.1), vl, p["delta"], p["headway_s"], p["min_gap_m"],
                            p["accel"], p["decel"])
            acc = np.clip(np.where(np.isfinite(gap), acc, p["accel"] * (1 - (v / np.maximum(p["v0"], 0.05)) ** 4)),
                          -cfg.emergency_decel_mps2, p["accel"])
            dt = self.dt
            x = x + np.maximum(v * dt + 0.5 * acc * dt * dt, 0.0)
            v = np.maximum(v + acc * dt, 0.0)
            lx = lx + lead_v * dt
            out[:, :, k, 0] = x
            out[:, :, k, 1] = ref[:, 1]
        return out


class SganMPC:
    """The Monte-Carlo MPC over a :class:`Prediction`; ``act(frame)`` returns (jerk, steering rate)."""

    def __init__(self, road: RoadGeometry, prediction: Prediction, ego: EgoConfig | None = None,
                 length_m: float = 4.0, width_m: float = 1.8, dt: float = 0.2, cfg: MCConfig | None = None) -> None:
        self.road, self.prediction = road, prediction
        prediction.dt = dt
        self.ego_cfg = ego or EgoConfig()
        self.cfg = cfg or MCConfig()
        self.length, self.width, self.dt = length_m, width_m, dt
        self.radius, self.offset = circle_layout(length_m, width_m)
        self.history = History()
        self.rng = np.random.default_rng(0)
        self.last_feasible = 0
        self.last_mode = "idm"

    def reset(self, seed: int) -> None:
        self.history.reset()
        self.rng = np.random.default_rng(seed)

    # --- candidates -------------------------------------------------------------------------------
    def candidates(self, ego) -> tuple[np.ndarray, ...]:
        """(jerk, steer rate) sequences (C, H, 2) and their rollouts: x, y, psi, v, a, δ each (C, H)."""
        c, h, e = self.cfg.candidates, self.cfg.steps, self.ego_cfg
        u = np.empty((c, h, 2))
        u[..., 0] = self.rng.uniform(*e.jerk_mps3, (c, h))
        u[..., 1] = self.rng.uniform(*e.steer_rate_radps, (c, h))
        u[0] = 0.0  # keep the current acceleration and steering
        u[1, :, 0], u[1, :, 1] = e.jerk_mps3[0], 0.0  # brake
        x, y, psi, v = (np.full(c, float(s)) for s in (ego.x, ego.y, ego.psi, ego.v))
        a, d = np.full(c, float(ego.a)), np.full(c, float(ego.delta))
        out = np.empty((6, c, h))
        for k in range(h):
            a = np.clip(a + u[:, k, 0] * self.dt, *e.accel_mps2)
            d = np.clip(d + u[:, k, 1] * self.dt, *e.steer_rad)
            x, y, psi, v = propagate_batch(x, y, psi, v, a, d, self.dt, e)
            out[:, :, k] = (x, y, psi, v, a, d)
        return u, *out

    def cost(self, ego, y, v, a, d, psi=None) -> np.ndarray:
        wv, wdiv, wd, wa, wdd, wda = self.cfg.weights
        y_t = self.road.target_y
        da = np.diff(np.concatenate([np.full((len(a), 1), ego.a), a], axis=1), axis=1)
        dd = np.diff(np.concatenate([np.full((len(d), 1), ego.delta), d], axis=1), axis=1)
        cost = (wv * (v - self.cfg.v_des) ** 2 + wdiv * (np.abs(y - y_t) + 1.0) ** 2 + wd * d ** 2 + wa * a ** 2
                + wdd * dd ** 2 + wda * da ** 2).sum(axis=1)
        n_prev = round(self.cfg.preview_s / self.dt)
        if n_prev and psi is not None:
            t = np.arange(1, n_prev + 1) * self.dt
            y_prev = y[:, -1:] + (v[:, -1] * np.sin(psi[:, -1]))[:, None] * t
            cost += (wv * (v[:, -1] - self.cfg.v_des) ** 2)[:] * n_prev \
                + (wdiv * (np.abs(y_prev - y_t) + 1.0) ** 2).sum(axis=1)
        return cost

    def off_road(self, x, y, psi) -> np.ndarray:
        """(C,) whether a candidate passes the deadend or leaves the road (as our MPC checks it)."""
        return leaves_road(self.road, x, y, psi, self.length).any(axis=1)

    def clear(self, x, y, psi, ox, oy, opsi) -> np.ndarray:
        """(C,) whether candidate states (C, H) keep > clearance from vehicles at (C or 1, M, H) (psi: (M,)).

        Only pairs whose centres come within reach (2·offset + 2r + clearance) get the 3 × 3 circle test.
        """
        c = len(x)
        if ox.shape[1] == 0:
            return np.ones(c, dtype=bool)
        reach = 2.0 * self.offset + 2.0 * self.radius + self.cfg.clearance_m
        dxc = ox - x[:, None, :]
        dyc = oy - y[:, None, :]
        ci, mi, hi = np.nonzero(dxc * dxc + dyc * dyc < reach * reach)  # (C, M, H) broadcast
        ok = np.ones(c, dtype=bool)
        if not len(ci):
            return ok
        k = np.array([-self.offset, 0.0, self.offset])
        ex = x[ci, hi][:, None] + k * np.cos(psi[ci, hi])[:, None]  # (n, 3)
        ey = y[ci, hi][:, None] + k * np.sin(psi[ci, hi])[:, None]
        oc = ci if ox.shape[0] == c else np.zeros_like(ci)
        cx = ox[oc, mi, hi][:, None] + k * np.cos(opsi[mi])[:, None]
        cy = oy[oc, mi, hi][:, None] + k * np.sin(opsi[mi])[:, None]
        dx = cx[:, :, None] - ex[:, None, :]
        dy = cy[:, :, None] - ey[:, None, :]
        hit = ((dx * dx + dy * dy) <= (2.0 * self.radius + self.cfg.clearance_m) ** 2).any(axis=(1, 2))
        ok[ci[hit]] = False
        return ok

    # --- the decision ------------------------------------------------------------------------------
    def act(self, frame) -> tuple[float, float]:
        self.history.push(frame)
        ego = frame.ego
        if not self.history.ready:
            self.last_mode = "idm"
            return self.lane_keep(frame)
        u, x, y, psi, v, a, d = self.candidates(ego)
        hist, targets, t_rows = self.history.scene()
        ego_future = np.stack([x, y, psi, v], axis=-1)  # (C, H, 4)
        ok = ~self.off_road(x, y, psi)
        # the predictor decodes the neighbours the ego can reach within the horizon (its lane and the next:
        # a vehicle two lanes away is > a lane width from anything the ego does in 1 s); the others, as
        # every vehicle beyond 15 m, are checked at constant velocity
        reach = np.abs(hist[targets, -1, 1] - ego.y) < self.road.lane_width_m + 1.5
        targets, t_rows = targets[reach], t_rows[reach]
        if len(targets):
            pred = self.prediction(hist, targets, self.road, ego_future, frame, t_rows)  # (C, T, H, 2)
            ok &= self.clear(x, y, psi, pred[..., 0], pred[..., 1], frame.psi[t_rows])
        rest = np.ones(len(frame.x), dtype=bool)
        rest[t_rows] = False
        rest &= (np.abs(frame.x - ego.x) < self.cfg.cv_range_m) & (np.abs(frame.y - ego.y) < 8.0)
        if rest.any():
            t = np.arange(1, self.cfg.steps + 1) * self.dt
            r = np.flatnonzero(rest)
            ox = frame.x[r, None] + (frame.v[r] * np.cos(frame.psi[r]))[:, None] * t
            oy = frame.y[r, None] + (frame.v[r] * np.sin(frame.psi[r]))[:, None] * t
            ok &= self.clear(x, y, psi, ox[None], oy[None], frame.psi[r])
        self.last_feasible = int(ok.sum())
        if not ok.any():
            self.last_mode = "brake"
            return self.brake(ego)
        cost = np.where(ok, self.cost(ego, y, v, a, d, psi), np.inf)
        best = int(np.argmin(cost))
        self.last_mode = "mpc"
        return float(u[best, 0, 0]), float(u[best, 0, 1])

    def brake(self, ego) -> tuple[float, float]:
        e = self.ego_cfg
        return e.jerk_mps3[0], float(np.clip(-ego.delta / self.dt, *e.steer_rate_radps))

    def lane_keep(self, frame) -> tuple[float, float]:
        """IDM behind the car ahead in the ego's lane (or the lane end), steering to the lane centre."""
        ego, road, e = frame.ego, self.road, self.ego_cfg
        lane = int(np.clip(frame.ego_lane, 0, len(road.lane_center_y) - 1))
        gap, v_lead = math.inf, ego.v
        same = (frame.lane == lane) & (frame.x > ego.x)
        if same.any():
            k = np.flatnonzero(same)[np.argmin(frame.x[same])]
            gap, v_lead = frame.x[k] - ego.x - self.length, float(frame.v[k])
        if lane == 0:
            end = road.deadend_x - (ego.x + self.length / 2)
            if end < gap:
                gap, v_lead = end, 0.0
        a_des = float(idm_accel(np.asarray(ego.v), np.asarray(self.cfg.v_des), np.asarray(max(gap - 1.0, 0.1)),
                                v_lead, 4.0, 1.5, 2.0, 2.0, 2.0)) if math.isfinite(gap) else 1.0
        jerk = float(np.clip((a_des - ego.a) / self.dt, *e.jerk_mps3))
        heading_ref = float(np.clip(0.6 * (road.lane_center_y[lane] - ego.y), -0.3, 0.3))
        d_ref = float(np.clip(2.0 * (heading_ref - ego.psi), *e.steer_rad))
        return jerk, float(np.clip((d_ref - ego.delta) / self.dt, *e.steer_rate_radps))
