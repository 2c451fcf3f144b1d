"""The numpy formulation of the drivers layer's per-car rules as benchmark version 2 was first built (the
``densesumo.drivers`` of commit cc3b0c3, with the batched distances of its ``geometry``), kept as the
reference that the compiled kernels (``densesumo.kernels``) must equal bit for bit on random scenes
(``test_kernels.py``)."""

from __future__ import annotations

import math

import numpy as np

from densesumo import geometry
from densesumo.drivers import group_lanes


def run_starts(keys: np.ndarray) -> np.ndarray:
    """Where each run of equal values in ``keys`` begins (e.g. each scenario's part of an array laid out by
    scenario)."""
    return np.flatnonzero(np.concatenate(([True], keys[1:] != keys[:-1])))


def circle_distance_each(
    x0: np.ndarray, y0: np.ndarray, cos0: np.ndarray, sin0: np.ndarray, x: np.ndarray, y: np.ndarray,
    psi: np.ndarray, length_m: float = 4.0, width_m: float = 1.8,
) -> np.ndarray:
    """:func:`circle_distance` for one reference car per car (centre x0, y0, heading cosine and sine),
    elementwise: the value for car i is exactly what ``circle_distance`` gives for its reference alone."""
    radius, offset = geometry.circle_layout(length_m, width_m)
    k = np.array([-offset, 0.0, offset])
    return geometry._to_circles(x0[:, None] + k * cos0[:, None], y0[:, None] + k * sin0[:, None], x, y, psi, k, radius)


def pair_circle_distance(
    x0: np.ndarray, y0: np.ndarray, psi0: np.ndarray, x1: np.ndarray, y1: np.ndarray, psi1: np.ndarray,
    length_m: float = 4.0, width_m: float = 1.8,
) -> np.ndarray:
    """Distance between car ``i`` of the first arrays and car ``i`` of the second, elementwise."""
    radius, offset = geometry.circle_layout(length_m, width_m)
    k = np.array([-offset, 0.0, offset])
    ax = x0[:, None] + k * np.cos(psi0)[:, None]  # (n, 3)
    ay = y0[:, None] + k * np.sin(psi0)[:, None]
    bx = x1[:, None] + k * np.cos(psi1)[:, None]
    by = y1[:, None] + k * np.sin(psi1)[:, None]
    dx = ax[:, :, None] - bx[:, None, :]
    dy = ay[:, :, None] - by[:, None, :]
    d2 = (dx * dx + dy * dy).reshape(len(x0), 9).min(axis=1)
    return np.maximum(np.sqrt(d2) - 2.0 * radius, 0.0)


def skip_draws(rng: np.random.Generator, count: int) -> None:
    """Move ``rng`` on as ``rng.random(count)`` would (PCG64's jump-ahead: one output per double)."""
    rng.bit_generator.advance(count)

_RANKED_FROM = 400
_SIDES = np.array([-1, 1])


def perceives(lane_center_y: np.ndarray, lane_width_m: float, percept_m: np.ndarray,
              ego_y_lo: float, ego_y_hi: float) -> np.ndarray:
    """The ego's body reaches into the driver's lane widened by λ_p on each side."""
    half = 0.5 * lane_width_m + percept_m
    return (ego_y_hi > lane_center_y - half) & (ego_y_lo < lane_center_y + half)


def footprint_overlap(y: np.ndarray, half_width_m: float, ego_y_lo: float, ego_y_hi: float) -> np.ndarray:
    """The ego's body overlaps the driver's own lateral footprint."""
    return (ego_y_hi > y - half_width_m) & (ego_y_lo < y + half_width_m)


def x_ranks(x: np.ndarray) -> np.ndarray:
    """Each car's place in the order of x (equal x: by index), 0 … n − 1."""
    rank = np.empty(len(x), dtype=np.int64)
    rank[np.argsort(x, kind="stable")] = np.arange(len(x))
    return rank


def lane_order(x: np.ndarray, lane: np.ndarray) -> np.ndarray:
    """The cars ordered by lane, then x, then index (numpy's stable lexsort by (lane, x)), by the cheaper way
    for their number."""
    if len(x) < _RANKED_FROM:
        return np.lexsort((x, lane))
    return np.argsort(lane * len(x) + x_ranks(x))  # (distinct keys: any sort gives the one order)


def same_lane_leader(x: np.ndarray, lane: np.ndarray) -> np.ndarray:
    """Index of each car's nearest car ahead in the same lane (−1: none among these cars; ``lane`` may be
    :func:`group_lanes` keys)."""
    n = len(x)
    leader = np.full(n, -1, dtype=np.int64)
    if n < 2:
        return leader
    order = lane_order(x, lane)  # by lane, then x ascending
    same = lane[order][1:] == lane[order][:-1]
    leader[order[:-1][same]] = order[1:][same]
    return leader


class LeaderDistance:
    """Body distance of each car to its same-lane leader (inf: none among these cars), computed only for
    the cars asked about (few: those that consider yielding) and remembered; the leaders are found at the
    first question (in most steps of one scenario nobody asks)."""

    def __init__(self, x: np.ndarray, y: np.ndarray, psi: np.ndarray, lane: np.ndarray, length_m: float,
                 width_m: float) -> None:
        self.x, self.y, self.psi, self.lane, self.length_m, self.width_m = x, y, psi, lane, length_m, width_m
        self._lead: np.ndarray | None = None
        self._d: np.ndarray | None = None

    def __getitem__(self, idx: np.ndarray) -> np.ndarray:
        idx = np.asarray(idx, dtype=np.int64)
        if self._lead is None:
            self._lead = same_lane_leader(self.x, self.lane)
            self._d = np.full(len(self.x), np.nan)
        todo = idx[np.isnan(self._d[idx])]  # (a car asked for twice is measured twice, to the same value)
        if len(todo):
            j = self._lead[todo]
            d = np.full(len(todo), np.inf)
            has = j >= 0
            if has.any():
                i, jj = todo[has], j[has]
                x, y, psi = self.x, self.y, self.psi
                d[has] = pair_circle_distance(x[i], y[i], psi[i], x[jj], y[jj], psi[jj], self.length_m,
                                                       self.width_m)
            self._d[todo] = d
        return self._d[idx]


def leader_distance(x: np.ndarray, y: np.ndarray, psi: np.ndarray, lane: np.ndarray, length_m: float,
                    width_m: float) -> np.ndarray:
    """Body distance of every car to its same-lane leader (inf: none among these cars)."""
    return LeaderDistance(x, y, psi, lane, length_m, width_m)[np.arange(len(x))]


def intrusion_reach(y: np.ndarray, psi: np.ndarray, lane_center_y: np.ndarray, length_m: float,
                    width_m: float) -> np.ndarray:
    """The authors' lateral reach of each car's body from its lane centre (|t| + extent)."""
    t = y - lane_center_y
    extent = math.hypot(length_m / 2, width_m / 2) * np.abs(np.sin(psi + math.atan2(width_m, length_m)))
    return np.abs(t) + extent


def _no_leaders(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.full(n, -1, dtype=np.int64), np.full(n, np.inf)


def intrusion_leaders(
    rng: np.random.Generator | None, *, x: np.ndarray, y: np.ndarray, psi: np.ndarray, lane: np.ndarray,
    lane_center_y: np.ndarray, p_coop: np.ndarray, percept_m: np.ndarray, lead_dist: np.ndarray | LeaderDistance,
    lane_width_m: float, length_m: float, width_m: float, coop_range_m: float, u: np.ndarray | None = None,
    group: np.ndarray | None = None, reach: np.ndarray | None = None, widest: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Background cars that take an intruding background car of an adjacent lane as their leader.

    The authors' leader selection applies to every car, not only the ego: a car ahead in an adjacent
    lane, displaced towards the watcher (centre within a lane width of it) with its body within λ_p of
    its lane's edge (the authors' ``|t| + extent > w_lane/2 − λ_p``, either side), is a leader candidate
    always when it reaches over the watcher's footprint and otherwise with probability p_c (drawn per
    pair and step); the nearest candidate by body distance wins against the same-lane leader
    (``lead_dist``). Returns, per car, the intruder it follows (−1: none) and the body distance to it.
    ``u``: the (n, n) per-pair draws, else drawn from ``rng`` (or skipped, :func:`skip_draws`, when no car
    intrudes: the stream moves on the same). ``group``: each car's scenario (ascending runs), when the arrays
    hold several: a car sees only its own scenario's, ``u`` holds each scenario's draws in its diagonal
    block, and each car gets exactly what its scenario alone would. ``reach`` (:func:`intrusion_reach`) and
    ``widest`` (each car's scenario's largest λ_p), if the caller has them.
    """
    n = len(x)
    if n < 2:
        return _no_leaders(n)
    if reach is None:
        reach = intrusion_reach(y, psi, lane_center_y, length_m, width_m)
    if group is not None:
        first = run_starts(group)
    if widest is None:
        if group is None:
            widest = percept_m.max()
        else:  # each scenario's own largest λ_p
            widest = np.repeat(np.maximum.reduceat(percept_m, first), np.diff(np.append(first, n)))
    intruders = np.flatnonzero(reach > lane_width_m / 2 - widest)
    if not len(intruders):  # the usual case once the initial offsets have relaxed
        if u is None:  # the per-pair draws are made whether used or not: the stream does not depend on the scene
            skip_draws(rng, n * n)
        return _no_leaders(n)
    if u is None:
        u = rng.random((n, n))
    none = _no_leaders(n)
    t = y - lane_center_y
    # the pairs (watcher i, intruder j) of one scenario: every car of an intruder's scenario watches it
    if group is None:
        jj = np.repeat(intruders, n)
        ii = np.tile(np.arange(n), len(intruders))
    else:
        run = np.searchsorted(first, intruders, side="right") - 1  # each intruder's scenario run
        size = np.diff(np.append(first, n))[run]
        jj = np.repeat(intruders, size)
        ii = np.arange(len(jj)) - np.repeat(np.cumsum(size) - size, size) + np.repeat(first[run], size)
    dx = x[jj] - x[ii]
    dy = y[jj] - y[ii]
    dist = np.hypot(dx, dy)
    cand = (dx > 0.0) & (dist <= coop_range_m) & (lane[jj] != lane[ii])
    cand &= (np.abs(dy) < lane_width_m) & (dist - width_m > 1.0)
    cand &= reach[jj] > lane_width_m / 2 - percept_m[ii]
    if not cand.any():
        return none
    ii, jj = ii[cand], jj[cand]
    risk = reach[jj] > lane_width_m - (np.abs(t[ii]) + width_m / 2)
    keep = risk | (u[ii, jj] < p_coop[ii])
    i, j = ii[keep], jj[keep]
    if not len(i):
        return none
    # (each watcher's candidates in ascending intruder order: a tie in distance goes to the later one)
    d = pair_circle_distance(x[i], y[i], psi[i], x[j], y[j], psi[j], length_m, width_m)
    best = np.full(n, np.inf)
    np.minimum.at(best, i, d)
    win = d <= best[i]
    leader, dist_out = none
    leader[i[win]] = j[win]
    dist_out[i[win]] = d[win]
    w = np.flatnonzero(leader >= 0)
    beaten = dist_out[w] >= np.minimum(lead_dist[w], coop_range_m)
    leader[w[beaten]] = -1
    dist_out[w[beaten]] = np.inf
    return leader, dist_out


def yielders(
    rng: np.random.Generator | None, *, x: np.ndarray, y: np.ndarray, psi: np.ndarray, lane: np.ndarray,
    lane_center_y: np.ndarray, p_coop: np.ndarray, percept_m: np.ndarray,
    ego_x: float | np.ndarray, ego_y: float | np.ndarray, ego_psi: float | np.ndarray,
    ego_lane: int | np.ndarray, ego_y_lo: float | np.ndarray, ego_y_hi: float | np.ndarray,
    lane_width_m: float, length_m: float, width_m: float, coop_range_m: float,
    lead_dist: np.ndarray | LeaderDistance | None = None, u: np.ndarray | None = None,
    ego_cos_sin: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Mask of the drivers that yield to the ego this step, and their body distance to it.

    Candidates are drivers in a lane adjacent to the ego's (the lane holding its centre), with their
    centre behind the ego's centre and within ``coop_range_m`` of it. A candidate that perceives the
    ego and takes it as a leader candidate (always on footprint overlap, else with probability p_c)
    yields only if the ego is nearer by body distance than its same-lane leader (authors' rule).

    Several scenarios at once: the ego's values per car (its scenario's ego), ``u`` the p_c draws (else
    drawn from ``rng``), ``ego_cos_sin`` the cosine and sine of each car's ego heading, and ``lead_dist``
    over :func:`group_lanes` keys.
    """
    n = len(x)
    # one draw per vehicle every step, used or not, so the stream does not depend on who is a candidate
    draw = (rng.random(n) if u is None else u) < p_coop
    dx = ego_x - x
    dist = np.hypot(dx, ego_y - y)
    candidate = (np.abs(lane - ego_lane) == 1) & (dx > 0.0) & (dist <= coop_range_m)
    seen = candidate & perceives(lane_center_y, lane_width_m, percept_m, ego_y_lo, ego_y_hi)
    forced = seen & footprint_overlap(y, 0.5 * width_m, ego_y_lo, ego_y_hi)
    wants = forced | (seen & draw)
    d_ego = np.full(n, np.inf)
    if not wants.any():
        return wants, d_ego
    w = np.flatnonzero(wants)
    if ego_cos_sin is None:
        d_ego[w] = geometry.circle_distance(ego_x, ego_y, ego_psi, x[w], y[w], psi[w], length_m, width_m)
    else:
        d_ego[w] = circle_distance_each(ego_x[w], ego_y[w], ego_cos_sin[0][w], ego_cos_sin[1][w], x[w], y[w],
                                                 psi[w], length_m, width_m)
    if lead_dist is None:
        lead_dist = LeaderDistance(x, y, psi, lane, length_m, width_m)
    mask = np.zeros(n, dtype=bool)
    mask[w] = d_ego[w] < np.minimum(lead_dist[w], coop_range_m)
    return mask, d_ego


def lateral_step(offset_m: np.ndarray, heading_rad: np.ndarray, speed: np.ndarray, bias_draw: np.ndarray,
                 dt: float, kp: float, kd: float, bias_m: float, accel_max: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of the authors' lateral PD and Frenet point mass: new (offset, heading).

    a_lat = −kp·(t + bias·U) − kd·v_t, clipped to ±``accel_max``; t += v_t·dt + ½·a_lat·dt²; the heading
    is the direction of the new Frenet velocity, 0 once the longitudinal speed is ≤ 0.4 m/s (authors).
    """
    v_s = speed * np.cos(heading_rad)
    v_t = speed * np.sin(heading_rad)
    a = np.clip(-kp * (offset_m + bias_m * bias_draw) - kd * v_t, -accel_max, accel_max)
    offset = offset_m + v_t * dt + 0.5 * a * dt * dt
    v_t2 = v_t + a * dt
    heading = np.where(v_s > 0.4, np.arctan2(v_t2, np.maximum(v_s, 1e-9)), 0.0)
    return offset, heading


def lane_change_targets(*, x: np.ndarray, lane: np.ndarray, v: np.ndarray, v_des: np.ndarray,
                        attempt: np.ndarray, movable: np.ndarray, lane_lo: int | np.ndarray, lane_hi: int,
                        gap_m: float, leader_range_m: float = 20.0, length_m: float = 4.0,
                        group: np.ndarray | None = None) -> np.ndarray:
    """``drivers.lane_change_targets`` as numpy: both sides of every candidate in one vectorised pass."""
    n, m = len(x), len(movable)
    target = np.full(m, -1, dtype=np.int64)
    if m == 0 or not movable.any():
        return target
    lane_key = group_lanes(lane, group)
    # every car keyed by (lane, rank of x) in one sorted array of exact integers (:func:`x_ranks`: equal x by
    # index): a side lane's leader and follower of a car are the neighbours of its (side lane, rank) key
    # (x_j > x_i ⟹ rank_j > rank_i; a side-lane car level with it, either way, leaves no gap), and the keys
    # order the cars as same_lane_leader does, so each car's leader is the next one of its lane there
    rank = x_ranks(x)
    keys = lane_key * (n + 1) + rank
    order = np.argsort(keys)  # (distinct keys)
    sl = lane_key[order]
    lead = np.full(n, -1, dtype=np.int64)
    same = sl[1:] == sl[:-1]
    lead[order[:-1][same]] = order[1:][same]
    lead = lead[:m]
    has_lead = lead >= 0
    lead_gap = np.where(has_lead, x[lead] - x[:m] - length_m, np.inf)
    lead_v = np.where(has_lead, v[lead], np.inf)
    slow = (lead_gap < leader_range_m) & (lead_v <= np.minimum(v_des, v[:m]))
    cand = np.flatnonzero(movable & (attempt | slow))
    c = len(cand)
    if not c:
        return target
    # both sides in one pass: every candidate's right side (−1), then every candidate's left (+1); a side
    # without a leader (follower) has an infinite gap to it, and one as fast as wanted
    both = np.concatenate([cand, cand])
    side = np.repeat(_SIDES, c)
    lc, xc, vc = lane[both], x[both], v[both]
    s_lane, s_key = lc + side, lane_key[both] + side
    lo = lane_lo[both] if isinstance(lane_lo, np.ndarray) else lane_lo
    ok = (s_lane >= lo) & (s_lane <= lane_hi) & (lc >= lo) & (lc <= lane_hi)
    j = np.searchsorted(keys[order], s_key * (n + 1) + rank[both], side="left")  # the side leader (or level)
    jf, jr = np.minimum(j, n - 1), np.maximum(j - 1, 0)
    no_f = (j >= n) | (sl[jf] != s_key)
    no_r = (j <= 0) | (sl[jr] != s_key)
    sx, sv = x[order], v[order]
    room = ok & (no_f | (sx[jf] - xc > gap_m)) & (no_r | (xc - sx[jr] > gap_m))
    slow_ok = slow[both] & (no_r | (sv[jr] <= vc + 1.0)) & (no_f | (sv[jf] > lead_v[both]))
    go = room & (attempt[both] | slow_ok)
    right, left = go[:c], go[c:]
    target[cand[right]] = s_lane[:c][right]
    target[cand[left]] = s_lane[c:][left]  # left overrides right
    return target


# --- the ego's arcs over arrays and the shield's fallback paths, in numpy (``ego.propagate_batch`` and
# ``safety.Shield.ego_paths`` of commit 6de3820), which ``kernels.bicycle_arcs`` / ``braking_paths`` replace
def propagate_batch(x, y, psi, v, a, delta, dt, l_rear_m, l_front_m):
    v_end = v + a * dt
    stops = v_end < 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(stops, np.where(a < 0.0, v * v / (-2.0 * a), 0.0), v * dt + 0.5 * a * dt * dt)
    v_end = np.maximum(v_end, 0.0)
    beta = np.arctan(l_rear_m / (l_front_m + l_rear_m) * np.tan(delta))
    course = psi + beta
    sin_b = np.sin(beta)
    straight = np.abs(sin_b) < 1e-9
    radius = l_rear_m / np.where(straight, 1.0, sin_b)
    dpsi = np.where(straight, 0.0, s / radius)
    x_arc = x + radius * (np.sin(course + dpsi) - np.sin(course))
    y_arc = y + radius * (np.cos(course) - np.cos(course + dpsi))
    x_new = np.where(straight, x + s * np.cos(course), x_arc)
    y_new = np.where(straight, y + s * np.sin(course), y_arc)
    return x_new, y_new, psi + dpsi, v_end


def fallback_paths(x, y, psi, v, a, d, home, horizon, dt, l_rear_m, l_front_m, jerk_min, accel_min, heading_gain,
                   steer_gain, steer_lo, steer_hi, rate_lo, rate_hi):
    xs, ys, ps = [x], [y], [psi]
    for _ in range(horizon):
        a = np.maximum(a + jerk_min * dt, accel_min)
        heading_ref = np.clip(heading_gain * (home - y), -0.3, 0.3)
        d_ref = np.clip(steer_gain * (heading_ref - psi), steer_lo, steer_hi)
        step = np.clip(d_ref - d, rate_lo * dt, rate_hi * dt)
        d = np.clip(d + step, steer_lo, steer_hi)
        x, y, psi, v = propagate_batch(x, y, psi, v, a, d, dt, l_rear_m, l_front_m)
        xs.append(x)
        ys.append(y)
        ps.append(psi)
    return np.stack(xs, 1), np.stack(ys, 1), np.stack(ps, 1)


def paths_first_contact(gx, gy, moving, wide, narrow, reach2):
    """``safety.Shield._first_touch``'s check in numpy (commit 6de3820's clear-or-not, each neighbour circle now
    anywhere in a box of half-extents (sx, sy) (M, K, 3) — ``wide`` where the path is ``moving`` (R, K),
    ``narrow`` elsewhere — and the first step of contact returned, K if none): (R, M, K, 3, 3) at once."""
    def touching(cx, cy, sx, sy):
        dx = np.maximum(np.abs(gx[:, None, :, :, None] - cx[None, :, :, None, :]) - sx[None, :, :, None, :], 0.0)
        dy = np.maximum(np.abs(gy[:, None, :, :, None] - cy[None, :, :, None, :]) - sy[None, :, :, None, :], 0.0)
        return np.any(dx * dx + dy * dy <= reach2, axis=(1, 3, 4))  # (R, K)

    touch = np.where(moving, touching(*wide), touching(*narrow))
    return np.where(touch.any(axis=1), np.argmax(touch, axis=1), gx.shape[1])


def held_paths(x, y, psi, v, a, d, rate, horizon, dt, l_rear_m, l_front_m, jerk_min, accel_min, steer_lo, steer_hi):
    """``kernels.braking_paths`` in numpy where it holds each row's steering rate: full braking with it held."""
    xs, ys, ps = [x], [y], [psi]
    for _ in range(horizon):
        a = np.maximum(a + jerk_min * dt, accel_min)
        d = np.clip(d + rate * dt, steer_lo, steer_hi)
        x, y, psi, v = propagate_batch(x, y, psi, v, a, d, dt, l_rear_m, l_front_m)
        xs.append(x)
        ys.append(y)
        ps.append(psi)
    return np.stack(xs, 1), np.stack(ys, 1), np.stack(ps, 1)


def paths_clearance(gx, gy, moving, cx, cy, sx, sy):
    """``kernels.paths_clearance`` in numpy: (R, M, K, 3, 3) distances at once, the smallest over moving steps."""
    dx = np.maximum(np.abs(gx[:, None, :, :, None] - cx[None, :, :, None, :]) - sx[None, :, :, None, :], 0.0)
    dy = np.maximum(np.abs(gy[:, None, :, :, None] - cy[None, :, :, None, :]) - sy[None, :, :, None, :], 0.0)
    d2 = (dx * dx + dy * dy).min(axis=(1, 3, 4), initial=np.inf)  # (R, K)
    return np.sqrt(np.where(moving, d2, np.inf).min(axis=1))
