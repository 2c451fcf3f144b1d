"""MPC(s, c_f, c_m): the paper's trajectory-generation baseline (§IV-A; Howard & Kelly 2007; docs/benchmark.md,
"Baselines").

Each call plans a 6 s trajectory (30 steps of 0.2 s) of the ego's own bicycle model to a goal state
on the target-lane centre line ``s`` vehicle lengths ahead, heading 0, speed 0 (authors' code).
Acceleration and steering are each 4 knots at t = 0, 2, 4, 6 s, interpolated piecewise-quadratically
(through knots 0-1-2 on [0, 4] s and 1-2-3 on [4, 6] s), so every control sample is linear in the knots.
Gauss–Newton on the terminal-state error (central finite-difference Jacobian, step 0.1), with a line
search and the knots clamped to the ego's acceleration and steering limits; the knots start at 0 on
every call (no warm start), as the authors did.

The first ``c_f`` of the trajectory (states 1 … max(1, ceil(c_f·30)); c_f = 0 checks the first state
only) is checked against the other vehicles predicted static (``c_m = 1``) or at constant velocity
(``c_m = 2``), and against the deadend (the authors ignored it). If it is free, the first control is
applied; otherwise a full brake (a = −4, δ = 0). All rollouts of an iteration run as one numpy batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from densesumo.config import EgoConfig
from densesumo.errors import UserError
from densesumo.geometry import circle_layout
from densesumo.net import RoadGeometry

SPACING_KNOTS_S = (0.0, 2.0, 4.0, 6.0)
S_VALUES = (1, 2, 3, 4, 5)
CF_VALUES = (0.0, 0.1, 0.25, 0.5, 1.0)
CM_VALUES = (1, 2)
ALL_VARIANTS = tuple(f"mpc:{s},{cf:g},{cm}" for s in S_VALUES for cf in CF_VALUES for cm in CM_VALUES)


def knot_basis(n_steps: int, dt: float) -> np.ndarray:
    """(n_steps, 4) matrix: control at the start of step k = basis[k] @ knots."""
    t = np.arange(n_steps) * dt
    knots = np.array(SPACING_KNOTS_S)
    basis = np.zeros((n_steps, 4))
    for k, tk in enumerate(t):
        idx = (0, 1, 2) if tk <= knots[2] else (1, 2, 3)
        ts = knots[list(idx)]
        for a, i in enumerate(idx):  # Lagrange weights of the quadratic through the three knots
            others = [ts[b] for b in range(3) if b != a]
            basis[k, i] = np.prod([(tk - o) / (ts[a] - o) for o in others])
    return basis


def rollout(x0: float, y0: float, psi0: float, v0: float, accel: np.ndarray, steer: np.ndarray, dt: float,
            l_front: float, l_rear: float) -> tuple[np.ndarray, ...]:
    """Batch of bicycle rollouts. ``accel``/``steer``: (batch, n). Returns x, y, psi, v of shape (batch, n+1).

    The same exact-arc model as :func:`densesumo.ego.propagate`, vectorised over the batch: only the
    speed is a reflected cumulative sum, headings and positions cumulative sums of the arcs.
    """
    b, n = accel.shape
    # v_{k+1} = max(v_k + a_k·dt, 0) is a random walk reflected at 0: v = S − min(0, running min of S)
    walk = np.empty((b, n + 1))
    walk[:, 0] = v0
    np.cumsum(accel * dt, axis=1, out=walk[:, 1:])
    walk[:, 1:] += v0
    v = walk - np.minimum.accumulate(np.minimum(walk, 0.0), axis=1)
    vk = v[:, :-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(vk + accel * dt < 0.0, vk * vk / (-2.0 * accel), vk * dt + 0.5 * accel * dt * dt)
    beta = np.arctan(l_rear / (l_front + l_rear) * np.tan(steer))
    sin_b = np.sin(beta)
    straight = np.abs(sin_b) < 1e-9
    inv_r = np.where(straight, 0.0, sin_b / l_rear)
    dpsi = s * inv_r
    psi = np.empty((b, n + 1))
    psi[:, 0] = psi0
    np.cumsum(dpsi, axis=1, out=psi[:, 1:])
    psi[:, 1:] += psi0
    course = psi[:, :-1] + beta
    e0 = np.exp(1j * course)
    arc = (np.exp(1j * (course + dpsi)) - e0) / (1j * np.where(straight, 1.0, inv_r))
    dz = np.where(straight, s * e0, arc)
    z = np.empty((b, n + 1), dtype=np.complex128)
    z[:, 0] = complex(x0, y0)
    np.cumsum(dz, axis=1, out=z[:, 1:])
    z[:, 1:] += complex(x0, y0)
    return z.real, z.imag, psi, v


@dataclass
class PlanResult:
    knots: np.ndarray
    """(8,): acceleration knots then steering knots."""
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    v: np.ndarray
    error: float
    """Terminal-state error norm (x, y in m; ψ in rad; v in m/s)."""
    iterations: int


class TrajectoryPlanner:
    """Gauss–Newton knot optimisation to a terminal state."""

    def __init__(self, ego: EgoConfig | None = None, dt: float = 0.2, horizon_s: float = 6.0,
                 max_iter: int = 50, fd_step: float = 0.1,
                 line_search: tuple[float, ...] = (1.0, 0.5, 0.25, 1.5, 2.0), tolerance: float = 1e-6) -> None:
        self.ego = ego or EgoConfig()
        self.dt = dt
        self.n = round(horizon_s / dt)
        self.basis = knot_basis(self.n, dt)
        self.max_iter, self.fd_step, self.line_search = max_iter, fd_step, np.array(line_search)
        self.tolerance = tolerance
        """Stop when the squared terminal error is below this (1e-6: a millimetre)."""
        e = self.ego
        self.lo = np.array([e.accel_mps2[0]] * 4 + [e.steer_rad[0]] * 4)
        self.hi = np.array([e.accel_mps2[1]] * 4 + [e.steer_rad[1]] * 4)

    def _roll(self, start, params: np.ndarray):
        accel = params[:, :4] @ self.basis.T
        steer = params[:, 4:] @ self.basis.T
        return rollout(*start, accel, steer, self.dt, self.ego.l_front_m, self.ego.l_rear_m)

    def _terminal_error(self, traj, goal: np.ndarray) -> np.ndarray:
        x, y, psi, v = traj
        return np.stack([x[:, -1], y[:, -1], psi[:, -1], v[:, -1]], axis=1) - goal

    def plan(self, start: tuple[float, float, float, float], goal: tuple[float, float, float, float],
             knots: np.ndarray | None = None) -> PlanResult:
        """Knots taking ``start`` (x, y, ψ, v) to ``goal`` (x, y, ψ, v) at the end of the horizon."""
        goal_arr = np.asarray(goal, dtype=np.float64)
        p = np.zeros(8) if knots is None else np.clip(np.asarray(knots, float), self.lo, self.hi)
        h = self.fd_step
        eye = np.eye(8) * h
        err = self._terminal_error(self._roll(start, p[None]), goal_arr)[0]
        cost = float(err @ err)
        iterations = 0
        while iterations < self.max_iter and cost > self.tolerance:
            iterations += 1
            probe = np.concatenate([p + eye, p - eye])
            e_probe = self._terminal_error(self._roll(start, probe), goal_arr)
            jac = (e_probe[:8] - e_probe[8:]).T / (2 * h)  # (4, 8)
            step = -np.linalg.pinv(jac) @ err
            cand = np.clip(p[None] + self.line_search[:, None] * step[None], self.lo, self.hi)
            e_cand = self._terminal_error(self._roll(start, cand), goal_arr)
            costs = np.einsum("ij,ij->i", e_cand, e_cand)
            best = int(np.argmin(costs))
            if costs[best] >= cost - 1e-12:
                break
            p, err, cost = cand[best], e_cand[best], float(costs[best])
        traj = self._roll(start, p[None])
        return PlanResult(p, traj[0][0], traj[1][0], traj[2][0], traj[3][0], math.sqrt(cost), iterations)


def parse_variant(name: str) -> tuple[int, float, int]:
    """``mpc:S,CF,CM`` (or ``mpc-paper:S,CF,CM``) → (S, c_f, c_m), validated against the paper's grid."""
    body = name.split(":", 1)[1] if name.startswith(("mpc:", "mpc-paper:")) else name
    try:
        s_str, cf_str, cm_str = body.split(",")
        s, cf, cm = int(s_str), float(cf_str), int(cm_str)
    except ValueError as exc:
        raise UserError(f"MPC variant {name!r}: expected mpc:S,CF,CM, e.g. mpc:3,0.5,2") from exc
    if s not in S_VALUES or cf not in CF_VALUES or cm not in CM_VALUES:
        raise UserError(f"MPC variant {name!r}: S ∈ {S_VALUES}, CF ∈ {CF_VALUES}, CM ∈ {CM_VALUES}")
    return s, cf, cm


def leaves_road(road: RoadGeometry, x: np.ndarray, y: np.ndarray, psi: np.ndarray, length_m: float) -> np.ndarray:
    """Elementwise: the ego's front past the deadend while its centre is in lane 0, or its centre beyond the
    road's outer lane edges (lane 1 is the outer lane past the deadend) — what a planner must not do."""
    lane = road.lane_of_y(y)
    front = x + 0.5 * length_m * np.cos(psi)
    low = np.where(x <= road.deadend_x, road.lane_center_y[0], road.lane_center_y[1])
    return ((lane == 0) & (front > road.deadend_x)) | (y < low - road.lane_width_m / 2) \
        | (y > road.lane_center_y[-1] + road.lane_width_m / 2)


class MPCController:
    """MPC(s, c_f, c_m) acting on the env's state; returns (acceleration, steering angle)."""

    check_road = True
    """Check the deadend and the road edge as obstacles too (the authors did not)."""

    def __init__(self, road: RoadGeometry, s_lengths: int = 3, check_fraction: float = 0.5,
                 collision_model: int = 2, vehicle_length_m: float = 4.0, vehicle_width_m: float = 1.8,
                 ego: EgoConfig | None = None, dt: float = 0.2) -> None:
        if collision_model not in CM_VALUES:
            raise ValueError(f"collision_model={collision_model!r}: 1 (static) or 2 (constant velocity)")
        if not 0.0 <= check_fraction <= 1.0:
            raise ValueError(f"check_fraction={check_fraction!r}: must be in [0, 1]")
        self.road = road
        self.s_lengths, self.cf, self.cm = s_lengths, check_fraction, collision_model
        self.length, self.width = vehicle_length_m, vehicle_width_m
        self.planner = TrajectoryPlanner(ego, dt)
        self.n_check = max(1, math.ceil(check_fraction * self.planner.n))
        self.radius, self.offset = circle_layout(vehicle_length_m, vehicle_width_m)
        self.brake = (self.planner.ego.accel_mps2[0], 0.0)
        self.last_plan: PlanResult | None = None
        self.last_blocked = False

    @property
    def name(self) -> str:
        return f"mpc:{self.s_lengths},{self.cf:g},{self.cm}"

    def goal(self, ego) -> tuple[float, float, float, float]:
        return (ego.x + self.s_lengths * self.length, self.road.target_y, 0.0, 0.0)

    def predict_others(self, frame, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Others' centres and headings at states 1..n: (n, m) arrays."""
        t = (np.arange(1, n + 1) * self.planner.dt)[:, None]
        x, y, psi = frame.x[None, :], frame.y[None, :], frame.psi[None, :]
        if self.cm == 2:
            x = x + frame.v[None, :] * np.cos(psi) * t
            y = y + frame.v[None, :] * np.sin(psi) * t
        return np.broadcast_to(x, (n, x.shape[1])), np.broadcast_to(y, (n, y.shape[1])), \
            np.broadcast_to(psi, (n, psi.shape[1]))

    def collides(self, frame, xs: np.ndarray, ys: np.ndarray, psis: np.ndarray) -> bool:
        """Whether the ego states (n,) hit a predicted vehicle, pass the deadend in lane 0, or leave the road."""
        if self.check_road and np.any(leaves_road(self.road, xs, ys, psis, self.length)):
            return True
        m = len(frame.x)
        if m == 0:
            return False
        n = len(xs)
        near = (np.abs(frame.x - xs[0]) < 40.0) & (np.abs(frame.y - ys[0]) < 8.0)
        if not near.any():
            return False
        sub = SimpleNamespace(x=frame.x[near], y=frame.y[near], psi=frame.psi[near], v=frame.v[near])
        ox, oy, opsi = self.predict_others(sub, n)
        k = np.array([-self.offset, 0.0, self.offset])
        ex = xs[:, None] + k[None, :] * np.cos(psis)[:, None]  # (n, 3)
        ey = ys[:, None] + k[None, :] * np.sin(psis)[:, None]
        cx = ox[:, :, None] + k[None, None, :] * np.cos(opsi)[:, :, None]  # (n, m, 3)
        cy = oy[:, :, None] + k[None, None, :] * np.sin(opsi)[:, :, None]
        dx = cx[:, :, :, None] - ex[:, None, None, :]
        dy = cy[:, :, :, None] - ey[:, None, None, :]
        return bool(np.any(dx * dx + dy * dy <= (2.0 * self.radius) ** 2))

    def act(self, frame) -> tuple[float, float]:
        e = frame.ego
        plan = self.planner.plan((e.x, e.y, e.psi, e.v), self.goal(e))
        self.last_plan = plan
        n = self.n_check
        blocked = self.collides(frame, plan.x[1:n + 1], plan.y[1:n + 1], plan.psi[1:n + 1])
        self.last_blocked = blocked
        return self.brake_control(e) if blocked else self.first_control(plan, e)

    def brake_control(self, ego) -> tuple[float, float]:
        return self.brake

    def first_control(self, plan: PlanResult, ego) -> tuple[float, float]:
        """The plan's first (acceleration, steering): what the ego executes."""
        return float(plan.knots[0]), float(plan.knots[4])


# --- the authors' MPC, as their baseline ran it (a reported check: docs/benchmark.md, "Baselines";
# HighwayTraffic julia/src/envs/HighwayBaselines.jl) ---
def point_mass_rollout(x0: float, y0: float, psi0: float, v0: float, accel: np.ndarray, lat_accel: np.ndarray,
                       dt: float, v_max: float = 15.0) -> tuple[np.ndarray, ...]:
    """Batch of the authors' baseline-ego rollouts: a point mass along and across the road whose
    "steering" command acts as lateral acceleration (m/s²). Returns x, y, psi, v of shape (batch, n+1);
    the heading is the direction of travel, 0 below 0.4 m/s along the road (authors)."""
    b, n = accel.shape
    vs = np.empty((b, n + 1))
    vt = np.empty((b, n + 1))
    vs[:, 0], vt[:, 0] = v0 * math.cos(psi0), v0 * math.sin(psi0)
    x = np.empty((b, n + 1))
    y = np.empty((b, n + 1))
    x[:, 0], y[:, 0] = x0, y0
    for k in range(n):  # 30 steps over a batch: the loop is over time only
        vs[:, k + 1] = np.clip(vs[:, k] + accel[:, k] * dt, 0.0, v_max)
        vt[:, k + 1] = vt[:, k] + lat_accel[:, k] * dt
        x[:, k + 1] = x[:, k] + 0.5 * (vs[:, k] + vs[:, k + 1]) * dt
        y[:, k + 1] = y[:, k] + 0.5 * (vt[:, k] + vt[:, k + 1]) * dt
    psi = np.where(vs > 0.4, np.arctan2(vt, np.maximum(vs, 1e-9)), 0.0)
    return x, y, psi, np.hypot(vs, vt)


class PointMassPlanner(TrajectoryPlanner):
    """The same Gauss–Newton knot optimisation, over the authors' point-mass baseline ego."""

    def _roll(self, start, params: np.ndarray):
        accel = params[:, :4] @ self.basis.T
        lat = params[:, 4:] @ self.basis.T
        return point_mass_rollout(*start, accel, lat, self.dt)


class PaperMPCController(MPCController):
    """``mpc-paper:S,CF,CM``: MPC(s, c_f, c_m) as the authors' baseline planned it.

    It plans with their point-mass ego (the steering knots act as lateral acceleration, within the same
    ±0.6 bounds) and leaves the deadend out of its collision check. Our ego is the bicycle, so the first
    planned step is executed as the acceleration and the steering angle that turn the bicycle to the
    point mass's direction of travel after that step. It is reported beside the paper's MPC figures and
    never used to tune the traffic.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.planner = PointMassPlanner(self.planner.ego, self.planner.dt)

    @property
    def name(self) -> str:
        return f"mpc-paper:{self.s_lengths},{self.cf:g},{self.cm}"

    check_road = False
    """The authors checked the other vehicles only: no deadend, no road edge."""

    def brake_control(self, e) -> tuple[float, float]:
        return (max(self.planner.ego.accel_mps2[0], -e.v / self.planner.dt), 0.0)  # authors: a = max(−4, −v/dt)

    def first_control(self, plan: PlanResult, e) -> tuple[float, float]:
        accel = float(plan.knots[0])
        ego = self.planner.ego
        # steering that turns the bicycle by the point mass's heading change over one step
        v_end = max(e.v + accel * self.planner.dt, 0.0)
        s = 0.5 * (e.v + v_end) * self.planner.dt
        dpsi = float(plan.psi[1]) - e.psi
        if s < 1e-6:
            return accel, 0.0
        sin_b = float(np.clip(dpsi * ego.l_rear_m / s, -0.99, 0.99))
        beta = math.asin(sin_b)
        steer = math.atan(math.tan(beta) * (ego.l_front_m + ego.l_rear_m) / ego.l_rear_m)
        return accel, float(np.clip(steer, *ego.steer_rad))
