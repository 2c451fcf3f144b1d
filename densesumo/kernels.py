"""Compiled loops of the per-step hot path (numba), for one scenario or K laid end to end: the episodes'
run-time random streams, the read's near-ego filter, the lane changer, the ego's yielders and the intrusions,
the lateral PD, the grid and the minimum distance.

Each kernel does, car by car, exactly the arithmetic of the numpy code it replaced — the same operations in
the same order on the same doubles, IEEE without fast-math (so no fused multiply-adds) — so the episodes of
benchmark version 2 are unchanged bit for bit (the trajectory hashes and the difficulty fingerprint, and
``tests/test_kernels.py`` against the numpy formulation, ``tests/reference_drivers.py``, on random scenes).
Where numpy's vectorised functions give other doubles than the C library (``arctan2``, ``power``), that part
stays in numpy outside the kernel; ``cos``, ``sin``, ``hypot`` and ``sqrt`` are the C library's in both
(tested). The random streams are numpy's PCG64, continued here from each episode's generators.

Why: at K = 1 every numpy call costs about a microsecond whatever its size, and a step of the drivers layer
and the observation made several hundred of them. Compiled once per machine (``cache=True``: the first run
after an install compiles for about 5 s, later ones load the cache).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from densesumo import geometry, state

_JIT = {"cache": True, "nogil": True}

# the one definition of each (geometry, state), compiled: the kernels' arithmetic is theirs, not a copy. (numba's
# cache follows this file only: after changing one of them, clear __pycache__/kernels.*.nbi|nbc or touch this file)
_circle_layout = njit(**_JIT)(geometry.circle_layout)
_body_half_x = njit(**_JIT)(geometry.body_half_x)
_body_half_y = njit(**_JIT)(geometry.body_half_y)
_lane_index = njit(**_JIT)(state.lane_index)
_bicycle_arc = njit(**_JIT)(geometry.bicycle_arc)

GROUP_STRIDE = 64
"""Lane keys of cars of several scenarios at once: ``scenario · GROUP_STRIDE + lane + 1`` (lanes −1 … 62)."""


# --- the episodes' run-time random streams: numpy's PCG64, stepped here ------------------------------------
# A stream's state is 4 uint64: the 128-bit LCG state (high, low word) and increment (high, low); a double is
# PCG64's XSL-RR output of the stepped state, its top 53 bits scaled by 2⁻⁵³ — exactly numpy's
# ``Generator.random`` (and ``advance`` its jump-ahead; tests/test_kernels.py draws both against numpy's).
_M32 = np.uint64(0xFFFFFFFF)
_MULT_HI = np.uint64(0x2360ED051FC65DA4)
_MULT_LO = np.uint64(0x4385DF649FCCF645)
_U0, _U1, _U11, _U32, _U58, _U63 = (np.uint64(v) for v in (0, 1, 11, 32, 58, 63))
_TO_DOUBLE = 1.0 / 9007199254740992.0


def pcg64_state(rng: np.random.Generator) -> np.ndarray:
    """The 4-word state of a numpy Generator's PCG64 (its stream continues here; the Generator is left as it
    is and must not be drawn from for the same stream)."""
    state = rng.bit_generator.state
    if state.get("bit_generator") != "PCG64":
        raise TypeError(f"a run-time stream must be numpy's PCG64, got {state.get('bit_generator')!r}")
    s, inc, m = state["state"]["state"], state["state"]["inc"], (1 << 64) - 1
    return np.array([s >> 64, s & m, inc >> 64, inc & m], dtype=np.uint64)


def set_pcg64_state(rng: np.random.Generator, st: np.ndarray) -> None:
    """Put a 4-word state (:func:`pcg64_state`) back into the Generator (its 32-bit buffer left as it is)."""
    state = rng.bit_generator.state
    hi, lo, inc_hi, inc_lo = (int(w) for w in st)
    state["state"] = {"state": (hi << 64) | lo, "inc": (inc_hi << 64) | inc_lo}
    rng.bit_generator.state = state


@njit(**_JIT)
def _mulhi64(a, b):  # pragma: no cover - compiled
    a_lo, a_hi, b_lo, b_hi = a & _M32, a >> _U32, b & _M32, b >> _U32
    lo_lo, hi_lo, lo_hi = a_lo * b_lo, a_hi * b_lo, a_lo * b_hi
    cross = (lo_lo >> _U32) + (hi_lo & _M32) + lo_hi
    return a_hi * b_hi + (hi_lo >> _U32) + (cross >> _U32)


@njit(**_JIT)
def _mul128(a_hi, a_lo, b_hi, b_lo):  # pragma: no cover - compiled
    return a_hi * b_lo + a_lo * b_hi + _mulhi64(a_lo, b_lo), a_lo * b_lo


@njit(**_JIT)
def _add128(a_hi, a_lo, b_hi, b_lo):  # pragma: no cover - compiled
    lo = a_lo + b_lo
    return a_hi + b_hi + (_U1 if lo < a_lo else _U0), lo


@njit(**_JIT)
def _next_double(st):  # pragma: no cover - compiled
    hi, lo = _mul128(st[0], st[1], _MULT_HI, _MULT_LO)
    hi, lo = _add128(hi, lo, st[2], st[3])
    st[0], st[1] = hi, lo
    rot = hi >> _U58
    x = hi ^ lo
    return (((x >> rot) | (x << ((-rot) & _U63))) >> _U11) * _TO_DOUBLE


@njit(**_JIT)
def _advance(st, delta):  # pragma: no cover - compiled
    """Jump ``delta`` steps ahead (the LCG's square-and-multiply)."""
    acc_mh, acc_ml, acc_ph, acc_pl = _U0, _U1, _U0, _U0
    cur_mh, cur_ml, cur_ph, cur_pl = _MULT_HI, _MULT_LO, st[2], st[3]
    d = np.uint64(delta)
    while d > _U0:
        if d & _U1:
            acc_mh, acc_ml = _mul128(acc_mh, acc_ml, cur_mh, cur_ml)
            acc_ph, acc_pl = _mul128(acc_ph, acc_pl, cur_mh, cur_ml)
            acc_ph, acc_pl = _add128(acc_ph, acc_pl, cur_ph, cur_pl)
        t_h, t_l = _add128(cur_mh, cur_ml, _U0, _U1)
        cur_ph, cur_pl = _mul128(t_h, t_l, cur_ph, cur_pl)
        cur_mh, cur_ml = _mul128(cur_mh, cur_ml, cur_mh, cur_ml)
        d = d >> _U1
    hi, lo = _mul128(acc_mh, acc_ml, st[0], st[1])
    st[0], st[1] = _add128(hi, lo, acc_ph, acc_pl)


@njit(**_JIT)
def uniforms(states, stream, off):  # pragma: no cover - compiled
    """Each scenario's next ``off[s + 1] − off[s]`` doubles of its stream ``states[s, stream]`` (in place),
    laid end to end: what ``rng.random(n_s)`` of each gives."""
    out = np.empty(off[-1])
    for s in range(off.shape[0] - 1):
        st = states[s, stream]
        for i in range(off[s], off[s + 1]):
            out[i] = _next_double(st)
    return out


@njit(**_JIT)
def pair_draws(states, stream, off, wanted):  # pragma: no cover - compiled
    """The per-pair draws of ``intrusion_leaders`` from each scenario's stream: n_s² doubles (row-major, as
    ``rng.random((n_s, n_s))``) where ``wanted`` and two cars or more, skipped (jumped over) where only two
    cars or more. Returns (the doubles drawn, laid end to end; where each scenario's start; drawn or not)."""
    k = off.shape[0] - 1
    drawn = np.zeros(k, dtype=np.bool_)
    u_off = np.zeros(k, dtype=np.int64)
    total = 0
    for s in range(k):
        size = off[s + 1] - off[s]
        if size >= 2 and wanted[s]:
            drawn[s], u_off[s] = True, total
            total += size * size
    u = np.empty(total)
    for s in range(k):
        size = off[s + 1] - off[s]
        if size < 2:
            continue
        st = states[s, stream]
        if drawn[s]:
            for i in range(size * size):
                u[u_off[s] + i] = _next_double(st)
        else:
            _advance(st, size * size)
    return u, u_off, drawn


@njit(**_JIT)
def near_cars(pos, slot, per_slot, radius_m, lane0_y, lane_width_m):  # pragma: no cover - compiled
    """The read vehicles whose front bumper ``pos`` (n, 2; SUMO's frame) is within ``radius_m`` of their
    scenario's ego's (``slot``: each one's scenario; ``per_slot`` (K, 4): the scenario's y offset in SUMO,
    half car length, ego front bumper x and y): (their indices, centre x — heading along +x —, lane y in the
    scenario's frame, road lane; ``RoadGeometry.lane_of_y``)."""
    m = pos.shape[0]
    keep = np.empty(m, dtype=np.int64)
    c = 0
    for i in range(m):
        s = slot[i]
        dx = pos[i, 0] - per_slot[s, 2]
        dy = (pos[i, 1] - per_slot[s, 0]) - per_slot[s, 3]
        if dx * dx + dy * dy <= radius_m * radius_m:
            keep[c] = i
            c += 1
    x, y, lane = np.empty(c), np.empty(c), np.empty(c, dtype=np.int64)
    for j in range(c):
        i = keep[j]
        s = slot[i]
        x[j] = pos[i, 0] - per_slot[s, 1]
        y[j] = pos[i, 1] - per_slot[s, 0]
        lane[j] = _lane_index(y[j], lane0_y, lane_width_m)
    return keep[:c], x, y, lane


@njit(**_JIT)
def lane_change_targets(x, lane, lane_key, v, v_des, attempt, movable, lane_lo, lane_hi, gap_m, leader_range_m,
                        length_m):  # pragma: no cover - compiled
    """``drivers.lane_change_targets`` (its docstring), with ``lane_lo`` one value per movable car."""
    n, m = x.shape[0], movable.shape[0]
    target = np.full(m, -1, dtype=np.int64)
    if m == 0:
        return target
    # the cars ordered by (lane key, x, index): bucketed by lane key (in index order), each bucket sorted by x
    # by insertion (a stable sort: equal x stay in index order; a bucket is one scenario's lane, a few dozen
    # cars); a car's same-lane leader is the next one of its bucket, its side lane's leader the first car of
    # that bucket after it in (x, index)
    key_lo, key_hi = lane_key.min(), lane_key.max()
    buckets = key_hi - key_lo + 1
    start = np.zeros(buckets + 1, dtype=np.int64)
    for i in range(n):
        start[lane_key[i] - key_lo + 1] += 1
    for b in range(buckets):
        start[b + 1] += start[b]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        b = lane_key[i] - key_lo
        order[fill[b]] = i
        fill[b] += 1
    for b in range(buckets):
        for p in range(start[b] + 1, start[b + 1]):
            cur = order[p]
            q = p - 1
            while q >= start[b] and x[order[q]] > x[cur]:
                order[q + 1] = order[q]
                q -= 1
            order[q + 1] = cur
    place = np.empty(n, dtype=np.int64)
    for p in range(n):
        place[order[p]] = p
    for i in range(m):
        if not movable[i]:
            continue
        p = place[i]
        lead_gap, lead_v = np.inf, np.inf
        if p + 1 < start[lane_key[i] - key_lo + 1]:
            lead = order[p + 1]
            lead_gap = x[lead] - x[i] - length_m
            lead_v = v[lead]
        slow = lead_gap < leader_range_m and lead_v <= min(v_des[i], v[i])
        if not (attempt[i] or slow):
            continue
        li, lo, xi, vi = lane[i], lane_lo[i], x[i], v[i]
        for side in (-1, 1):  # right, then left: left is preferred (it overrides)
            s_lane = li + side
            if not (lo <= s_lane <= lane_hi and lo <= li <= lane_hi):
                continue
            sb = lane_key[i] + side - key_lo
            b_lo = start[min(max(sb, 0), buckets)]
            b_hi = start[min(max(sb + 1, 0), buckets)]
            j, top = b_lo, b_hi  # the side leader: the first car of the bucket after car i in (x, index)
            while j < top:
                mid = (j + top) // 2
                c = order[mid]
                if x[c] > xi or (x[c] == xi and c > i):
                    top = mid
                else:
                    j = mid + 1
            has_f, has_r = j < b_hi, j > b_lo
            if has_f and not x[order[j]] - xi > gap_m:
                continue
            if has_r and not xi - x[order[j - 1]] > gap_m:
                continue
            slow_ok = slow and (not has_r or v[order[j - 1]] <= vi + 1.0) and (not has_f or v[order[j]] > lead_v)
            if attempt[i] or slow_ok:
                target[i] = s_lane
    return target


@njit(**_JIT)
def _circles_min_d2(ax, ay, ca, sa, bx, by, cb, sb, k0, k2):  # pragma: no cover - compiled
    """Smallest squared distance between the 3 circles of two cars (centres, heading cosines and sines;
    circle offsets (k0, 0, k2)), each circle centre computed as ``geometry`` computes it."""
    best = np.inf
    for a in range(3):
        ka = k0 if a == 0 else (0.0 if a == 1 else k2)
        px, py = ax + ka * ca, ay + ka * sa
        for b in range(3):
            kb = k0 if b == 0 else (0.0 if b == 1 else k2)
            dx = (bx + kb * cb) - px
            dy = (by + kb * sb) - py
            d2 = dx * dx + dy * dy
            if d2 < best:
                best = d2
    return best


@njit(**_JIT)
def _distance(d2, radius):  # pragma: no cover - compiled
    return max(math.sqrt(d2) - 2.0 * radius, 0.0)


@njit(**_JIT)
def min_distances(off, x, y, psi, ego_x, ego_y, ego_cos, ego_sin, offset, radius):  # pragma: no cover - compiled
    """Each scenario's smallest 3-circle distance from its ego to its cars (``off``: where each scenario's
    cars start; inf: none; ``geometry.circle_layout``'s circles)."""
    k = ego_x.shape[0]
    out = np.full(k, np.inf)
    for s in range(k):
        ex, ey, ec, es = ego_x[s], ego_y[s], ego_cos[s], ego_sin[s]
        best = np.inf
        for i in range(off[s], off[s + 1]):
            best = min(best, _circles_min_d2(ex, ey, ec, es, x[i], y[i], math.cos(psi[i]), math.sin(psi[i]),
                                             -offset, offset))
        out[s] = _distance(best, radius)
    return out


@njit(**_JIT)
def _same_lane_leader(i, lo, hi, x, lane):  # pragma: no cover - compiled
    """Car i's nearest car ahead in its lane among cars lo … hi − 1 (by x, then index: numpy's stable
    lexsort by (lane, x); −1: none)."""
    best = -1
    for j in range(lo, hi):
        if j == i or lane[j] != lane[i]:
            continue
        if x[j] > x[i] or (x[j] == x[i] and j > i):
            if best < 0 or x[j] < x[best] or (x[j] == x[best] and j < best):
                best = j
    return best


@njit(**_JIT)
def _reach(y, psi, lane_c, reach_e, reach_a):  # pragma: no cover - compiled
    """The authors' lateral reach of a body from its lane centre: |t| + e·|sin(ψ + a)|
    (``drivers.reach_constants``)."""
    return abs(y - lane_c) + reach_e * abs(math.sin(psi + reach_a))


@njit(**_JIT)
def _lane_centre(lane_y, lane):  # pragma: no cover - compiled
    return lane_y[min(max(lane, 0), lane_y.shape[0] - 1)]


@njit(**_JIT)
def _slot_intruded(lo, hi, g, y, psi, lane, lane_y, percept_m, lane_width_m, reach_e,
                   reach_a):  # pragma: no cover - compiled
    """Whether one of cars lo … hi − 1 (driver models at ``g``) reaches beyond half a lane width less their
    widest λ_p from its lane centre (``intrusion_leaders``' candidates)."""
    widest = -np.inf
    for i in range(lo, hi):
        widest = max(widest, percept_m[g[i]])
    for i in range(lo, hi):
        if _reach(y[i], psi[i], _lane_centre(lane_y, lane[i]), reach_e, reach_a) > lane_width_m / 2 - widest:
            return True
    return False


@njit(**_JIT)
def intruded(off, g, y, psi, lane, lane_y, percept_m, lane_width_m, reach_e, reach_a):  # pragma: no cover
    """:func:`_slot_intruded` of each scenario (``off``)."""
    out = np.zeros(off.shape[0] - 1, dtype=np.bool_)
    for s in range(off.shape[0] - 1):
        out[s] = _slot_intruded(off[s], off[s + 1], g, y, psi, lane, lane_y, percept_m, lane_width_m, reach_e,
                                reach_a)
    return out


@njit(**_JIT)
def yielders(off, g, x, y, psi, lane, lane_y, p_coop, percept_m, u, ego, lane_width_m, length_m, width_m,
             coop_range_m, reach_e, reach_a):  # pragma: no cover - compiled
    """``drivers.yielders`` for K scenarios laid end to end (``off``; each car's driver model at ``g`` in
    ``p_coop`` and ``percept_m``; its p_c draw ``u``; ``ego`` (K, 4): each scenario's ego x, y, v, ψ), the
    same-lane leaders found within each scenario; and whether each scenario has a car intruding towards a
    neighbour lane (``drivers.intrusion_leaders``' test: its reach ``|t| + reach_e·|sin(ψ + reach_a)|``
    beyond half a lane width less the scenario's widest λ_p).

    Returns (yields to its ego, body distance to the ego (inf: not a candidate), scenario intruded).
    """
    n, k = x.shape[0], ego.shape[0]
    radius, offset = _circle_layout(length_m, width_m)
    half_w = 0.5 * width_m
    yields = np.zeros(n, dtype=np.bool_)
    d_ego = np.full(n, np.inf)
    intruded = np.zeros(k, dtype=np.bool_)
    for s in range(k):
        lo, hi = off[s], off[s + 1]
        intruded[s] = _slot_intruded(lo, hi, g, y, psi, lane, lane_y, percept_m, lane_width_m, reach_e, reach_a)
        # the ego as one scenario alone computes it (state.lane_index, geometry.body_half_y: the same functions)
        ex, ey, ep = ego[s, 0], ego[s, 1], ego[s, 3]
        ec, es = math.cos(ep), math.sin(ep)
        el = _lane_index(ey, lane_y[0], lane_width_m)
        h = _body_half_y(ep, length_m, width_m)
        ey_lo, ey_hi = ey - h, ey + h
        for i in range(lo, hi):
            lc = _lane_centre(lane_y, lane[i])
            dx = ex - x[i]
            if not (abs(lane[i] - el) == 1 and dx > 0.0 and math.hypot(dx, ey - y[i]) <= coop_range_m):
                continue
            half = 0.5 * lane_width_m + percept_m[g[i]]
            if not (ey_hi > lc - half and ey_lo < lc + half):  # perceives the ego
                continue
            forced = ey_hi > y[i] - half_w and ey_lo < y[i] + half_w  # footprint overlap
            if not (forced or u[i] < p_coop[g[i]]):
                continue
            c, sn = math.cos(psi[i]), math.sin(psi[i])
            d = _distance(_circles_min_d2(ex, ey, ec, es, x[i], y[i], c, sn, -offset, offset), radius)
            d_ego[i] = d
            yields[i] = d < min(_leader_distance(i, lo, hi, x, y, psi, lane, c, sn, -offset, offset, radius),
                                coop_range_m)
    return yields, d_ego, intruded


@njit(**_JIT)
def _leader_distance(i, lo, hi, x, y, psi, lane, c, sn, k0, k2, radius):  # pragma: no cover - compiled
    """Body distance of car i (heading cosine and sine c, sn) to its same-lane leader among cars lo … hi − 1
    (inf: none)."""
    j = _same_lane_leader(i, lo, hi, x, lane)
    if j < 0:
        return np.inf
    return _distance(_circles_min_d2(x[i], y[i], c, sn, x[j], y[j], math.cos(psi[j]), math.sin(psi[j]), k0, k2),
                     radius)


@njit(**_JIT)
def intrusion_leaders(off, drawn, u, u_off, x, y, psi, lane, lane_y, p_coop, percept_m, lane_width_m, length_m,
                      width_m, coop_range_m, reach_e, reach_a):  # pragma: no cover - compiled
    """``drivers.intrusion_leaders`` (its docstring) for the scenarios ``drawn`` of K laid end to end
    (``off``), each with its per-pair draws in ``u`` from ``u_off[s]`` on, row-major (watcher, intruder) as
    ``rng.random((n, n))`` gives them; the same-lane leaders found within each scenario.

    Returns, per car, the intruder it follows (−1: none) and the body distance to it (inf: none).
    """
    n = x.shape[0]
    radius, offset = _circle_layout(length_m, width_m)
    leader = np.full(n, -1, dtype=np.int64)
    dist_out = np.full(n, np.inf)
    lane_c, reach = np.empty(n), np.empty(n)
    for i in range(n):
        lane_c[i] = _lane_centre(lane_y, lane[i])
        reach[i] = _reach(y[i], psi[i], lane_c[i], reach_e, reach_a)
    for s in range(off.shape[0] - 1):
        lo, hi = off[s], off[s + 1]
        if not drawn[s]:
            continue
        size = hi - lo
        widest = -np.inf
        for i in range(lo, hi):
            widest = max(widest, percept_m[i])
        for i in range(lo, hi):  # the watcher
            best, best_j = np.inf, -1
            ci, si = math.cos(psi[i]), math.sin(psi[i])
            for j in range(lo, hi):  # the intruder: candidates in ascending order, a tie to the later one
                if not reach[j] > lane_width_m / 2 - widest:
                    continue
                dx = x[j] - x[i]
                dy = y[j] - y[i]
                dist = math.hypot(dx, dy)
                if not (dx > 0.0 and dist <= coop_range_m and lane[j] != lane[i] and abs(dy) < lane_width_m
                        and dist - width_m > 1.0 and reach[j] > lane_width_m / 2 - percept_m[i]):
                    continue
                risk = reach[j] > lane_width_m - (abs(y[i] - lane_c[i]) + width_m / 2)
                if not (risk or u[u_off[s] + (i - lo) * size + (j - lo)] < p_coop[i]):
                    continue
                d = _distance(_circles_min_d2(x[i], y[i], ci, si, x[j], y[j], math.cos(psi[j]), math.sin(psi[j]),
                                              -offset, offset), radius)
                if d <= best:
                    best, best_j = d, j
            if best_j >= 0 and best < min(_leader_distance(i, lo, hi, x, y, psi, lane, ci, si, -offset, offset,
                                                           radius), coop_range_m):
                leader[i], dist_out[i] = best_j, best
    return leader, dist_out


@njit(**_JIT)
def _pd_step(offset_m, heading_rad, speed, bias_draw, dt, kp, kd, bias_m, accel_max):  # pragma: no cover - compiled
    """One car's step of the drivers layer's lateral PD: its new offset, lateral velocity, and speed along the road."""
    v_s = speed * math.cos(heading_rad)
    v_t = speed * math.sin(heading_rad)
    a = min(max(-kp * (offset_m + bias_m * bias_draw) - kd * v_t, -accel_max), accel_max)
    return offset_m + v_t * dt + 0.5 * a * dt * dt, v_t + a * dt, v_s


@njit(**_JIT)
def lateral_pd(offset_m, heading_rad, speed, bias_draw, dt, kp, kd, bias_m, accel_max):  # pragma: no cover
    """``drivers.lateral_step`` but for its arctan2 (numpy's differs from the C library's): the new offset,
    the new lateral velocity, the longitudinal speed floored at 1e−9 and whether it is above 0.4 m/s."""
    n = offset_m.shape[0]
    offset = np.empty(n)
    v_t2 = np.empty(n)
    v_s_floor = np.empty(n)
    moving = np.empty(n, dtype=np.bool_)
    for i in range(n):
        offset[i], v_t2[i], v_s = _pd_step(offset_m[i], heading_rad[i], speed[i], bias_draw[i], dt, kp, kd, bias_m,
                                           accel_max)
        v_s_floor[i] = max(v_s, 1e-9)
        moving[i] = v_s > 0.4
    return offset, v_t2, v_s_floor, moving


@njit(**_JIT)
def lateral_envelope(offset_m, heading_rad, speeds, bias_draw, crawling, dt, kp, kd, bias_m, accel_max,
                     floor_mps):  # pragma: no cover - compiled
    """``safety.Shield.lateral_motion``'s rollout of the lateral PD (``lateral_pd`` and the heading rule, step
    after step) for each row's speed profile ``speeds`` (H+1, R): offsets and headings after each step (R, H+1).
    A ``crawling`` row keeps, from the second step on, a speed along the road just above ``floor_mps`` while
    its profile is above 0."""
    r_n, h = offset_m.shape[0], speeds.shape[0]
    offs = np.empty((r_n, h))
    heads = np.empty((r_n, h))
    for r in range(r_n):
        off, head = offset_m[r], heading_rad[r]
        for k in range(h):
            speed = speeds[k, r]
            if k >= 1 and crawling[r] and speed > 0.0:
                speed = max(speed, (floor_mps + 0.01) / math.cos(head))
            off, v_t2, v_s = _pd_step(off, head, speed, bias_draw[r], dt, kp, kd, bias_m, accel_max)
            head = math.atan2(v_t2, max(v_s, 1e-9)) if v_s > 0.4 else 0.0
            offs[r, k] = off
            heads[r, k] = head
    return offs, heads


@njit(**_JIT)
def fill_grids(g, off, x, y, v, psi, lane, ego_x, ego_y, ego_v, ego_psi, ego_lane, lanes, fov_cells, cell_m,
               reach_m, max_span, length_m, width_m, start_x, end_x, deadend_x, inv_speed, inv_lane_width,
               inv_pi, fraction):  # pragma: no cover - compiled
    """``ObservationBuilder.grids`` into ``g`` (K, 4, 3, n_cells) float32, zeros: the walls and the ego's
    body in the occupancy channel, then each scenario's cars (``off``) within ``reach_m`` of its ego along
    the road, in order (a later car overwrites an earlier one's cell), each over at most ``max_span`` cells.

    ``fraction``: the occupancy is the share of each cell's length that the ego's body and the cars cover (summed,
    at most 1; walls 1), and a car writes its other channels into every cell it covers; else a body fills the
    cells whose centres it covers, with 1."""
    f = fov_cells
    n_cells = g.shape[3]
    two_pi = 2.0 * np.pi
    for s in range(ego_x.shape[0]):
        ex, el, ep = ego_x[s], ego_lane[s], ego_psi[s]
        j_start = math.ceil(f + (start_x - ex) / cell_m)
        j_end = math.floor(f + (end_x - ex) / cell_m)
        j_dead = math.floor(f + (deadend_x - ex) / cell_m)
        ehx = _body_half_x(ep, length_m, width_m)
        body = math.floor(ehx / cell_m)
        for c in range(3):
            ln = el + 1 - c
            valid = 0 <= ln < lanes
            first = j_start if valid else n_cells
            last = (j_dead if ln == 0 else j_end) if valid else -1
            for j in range(n_cells):
                if j < first or j > last:
                    g[s, 0, c, j] = 1.0
                elif c == 1 and fraction:
                    g[s, 0, c, j] = _covered(-ehx, ehx, (j - f) * cell_m, cell_m)
                elif c == 1 and abs(j - f) <= body:
                    g[s, 0, c, j] = 1.0
        for i in range(off[s], off[s + 1]):
            dx = x[i] - ex
            col = 1 - (lane[i] - el)
            if not (0 <= col <= 2 and abs(dx) <= reach_m):
                continue
            p = psi[i]
            ohx = _body_half_x(p, length_m, width_m)
            if fraction:  # every cell the body overlaps
                lo = max(math.floor(f + (dx - ohx) / cell_m - 0.5) + 1, 0)
                hi = min(math.ceil(f + (dx + ohx) / cell_m + 0.5) - 1, n_cells - 1, lo + max_span)
            else:  # the cells whose centres it covers
                lo = max(math.ceil(f + (dx - ohx) / cell_m), 0)
                hi = min(math.floor(f + (dx + ohx) / cell_m), n_cells - 1, lo + max_span - 1)
            if hi < lo:
                continue
            rel_v = min(max((v[i] - ego_v[s]) * inv_speed, -1.0), 1.0)
            rel_y = (y[i] - ego_y[s]) * inv_lane_width
            rel_h = ((p - ep + np.pi) % two_pi - np.pi) * inv_pi
            for j in range(lo, hi + 1):
                if fraction:
                    share = _covered(dx - ohx, dx + ohx, (j - f) * cell_m, cell_m)
                    if share <= 0.0:
                        continue
                    g[s, 0, col, j] = min(g[s, 0, col, j] + share, 1.0)
                else:
                    g[s, 0, col, j] = 1.0
                g[s, 1, col, j] = rel_v
                g[s, 2, col, j] = rel_y
                g[s, 3, col, j] = rel_h


@njit(**_JIT)
def _covered(lo, hi, centre, cell_m):  # pragma: no cover - compiled
    """The share of the cell of ``centre`` (``cell_m`` long) that the interval [``lo``, ``hi``] covers, in [0, 1]."""
    return max(min(hi, centre + 0.5 * cell_m) - max(lo, centre - 0.5 * cell_m), 0.0) / cell_m


@njit(**_JIT)
def scene_lane_changes(off, g, x, lane, v, alive, ctrl, vmax, u, p_attempt, ego_x, ego_lane, ego_v, inner_m, escape,
                       target_lane, half_len_m, deadend_x, lane_hi, gap_m, length_m,
                       from_lane0):  # pragma: no cover - compiled
    """``traffic._random_lane_changes``' targets for K scenarios laid end to end (``off``; registry positions
    ``g`` into ``alive``, ``ctrl`` and ``vmax``): each car attempts with its draw ``u`` < ``p_attempt``, may
    move if within ``inner_m`` of its ego along the road, alive and not yielding, down to lane 0 if it may
    escape past the deadend (else lane 1); each scenario's ego and blocker (stopped, just past the lane end)
    are there to be seen. Returns the target lane per car (−1: none; :func:`lane_change_targets`)."""
    m, k = x.shape[0], ego_x.shape[0]
    n = m + 2 * k
    xs, lanes, vs = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n)
    keys = np.empty(n, dtype=np.int64)
    v_des, lo = np.empty(m), np.empty(m, dtype=np.int64)
    attempt, movable = np.empty(m, dtype=np.bool_), np.empty(m, dtype=np.bool_)
    for s in range(k):
        for i in range(off[s], off[s + 1]):
            xs[i], lanes[i], vs[i] = x[i], lane[i], v[i]
            keys[i] = s * GROUP_STRIDE + lane[i] + 1  # (drivers.group_lanes: no scenario sees another's cars)
            gi = g[i]
            v_des[i] = vmax[gi]
            attempt[i] = u[i] < p_attempt
            movable[i] = abs(x[i] - ego_x[s]) < inner_m and alive[gi] and not ctrl[gi]
            lo[i] = 0 if (escape and lane[i] == target_lane and x[i] - half_len_m > deadend_x) or \
                (from_lane0 and lane[i] == 0) else 1
        e, b = m + s, m + k + s
        xs[e], lanes[e], vs[e], keys[e] = ego_x[s], ego_lane[s], ego_v[s], s * GROUP_STRIDE + ego_lane[s] + 1
        xs[b], lanes[b], vs[b], keys[b] = deadend_x + half_len_m, 0, 0.0, s * GROUP_STRIDE + 1
    return lane_change_targets(xs, lanes, keys, vs, v_des, attempt, movable, lo, lane_hi, gap_m, 20.0, length_m)


# --- the ego's arcs and the shield's fallback (``ego.propagate_batch``, ``safety.Shield``) --------------------
@njit(**_JIT)
def bicycle_arcs(x, y, psi, v, a, delta, dt, l_rear_m, l_front_m):  # pragma: no cover - compiled
    """``geometry.bicycle_arc`` of each state: the new (x, y, ψ, v) arrays."""
    n = x.shape[0]
    xo, yo, po, vo = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        xo[i], yo[i], po[i], vo[i] = _bicycle_arc(x[i], y[i], psi[i], v[i], a[i], delta[i], dt, l_rear_m, l_front_m)
    return xo, yo, po, vo


@njit(**_JIT)
def fallback_step(y, psi, a, delta, home_y, dt, jerk_min, accel_min, heading_gain, steer_gain, steer_lo, steer_hi,
                  rate_lo, rate_hi):  # pragma: no cover - compiled
    """One step of the shield's fallback (``safety.Shield``): the new (a, δ) after jerk ``jerk_min`` down to
    ``accel_min`` and a rate-limited turn towards the heading that leads back to the lane centre ``home_y``."""
    a = max(a + jerk_min * dt, accel_min)
    heading_ref = min(max(heading_gain * (home_y - y), -0.3), 0.3)
    d_ref = min(max(steer_gain * (heading_ref - psi), steer_lo), steer_hi)
    step = min(max(d_ref - delta, rate_lo * dt), rate_hi * dt)
    return a, min(max(delta + step, steer_lo), steer_hi)


@njit(**_JIT)
def braking_paths(x, y, psi, v, a, delta, home_y, rate, hold, horizon, dt, l_rear_m, l_front_m, jerk_min, accel_min,
                  heading_gain, steer_gain, steer_lo, steer_hi, rate_lo, rate_hi):  # pragma: no cover - compiled
    """(C, horizon + 1) x, y, ψ of each state (column 0) followed by ``horizon`` steps of braking at jerk
    ``jerk_min`` down to ``accel_min``: steering as the shield's fallback does (``fallback_step``, back to the
    lane centre ``home_y``), or, where ``hold``, with the row's steering rate ``rate`` held (its emergency plans)."""
    n = x.shape[0]
    xs, ys, ps = np.empty((n, horizon + 1)), np.empty((n, horizon + 1)), np.empty((n, horizon + 1))
    for i in range(n):
        xi, yi, pi, vi, ai, di = x[i], y[i], psi[i], v[i], a[i], delta[i]
        xs[i, 0], ys[i, 0], ps[i, 0] = xi, yi, pi
        for k in range(1, horizon + 1):
            if hold[i]:
                ai, di = max(ai + jerk_min * dt, accel_min), min(max(di + rate[i] * dt, steer_lo), steer_hi)
            else:
                ai, di = fallback_step(yi, pi, ai, di, home_y[i], dt, jerk_min, accel_min, heading_gain, steer_gain,
                                       steer_lo, steer_hi, rate_lo, rate_hi)
            xi, yi, pi, vi = _bicycle_arc(xi, yi, pi, vi, ai, di, dt, l_rear_m, l_front_m)
            xs[i, k], ys[i, k], ps[i, k] = xi, yi, pi
    return xs, ys, ps


@njit(**_JIT)
def paths_clearance(gx, gy, moving, cx, cy, sx, sy):  # pragma: no cover - compiled
    """The smallest distance from the ego's circle centres (``gx``, ``gy``: (R, K, 3)) to where a neighbour's
    circle centre may be (within ±``sx``, ±``sy`` of (``cx``, ``cy``): (M, K, 3)) over the steps where the path
    is ``moving`` (R, K); inf if it never moves or there is no neighbour. 0 inside a box."""
    out = np.full(gx.shape[0], np.inf)
    for r in range(gx.shape[0]):
        best = np.inf
        for k in range(gx.shape[1]):
            if not moving[r, k]:
                continue
            for m in range(cx.shape[0]):
                for i in range(3):
                    for j in range(3):
                        dx = max(abs(gx[r, k, i] - cx[m, k, j]) - sx[m, k, j], 0.0)
                        dy = max(abs(gy[r, k, i] - cy[m, k, j]) - sy[m, k, j], 0.0)
                        best = min(best, dx * dx + dy * dy)
        out[r] = np.sqrt(best)
    return out


@njit(**_JIT)
def _first_touch(r, gx, gy, moving, wide, narrow, reach2):  # pragma: no cover - compiled
    for k in range(gx.shape[1]):
        cx, cy, sx, sy = wide if moving[r, k] else narrow
        for m in range(cx.shape[0]):
            for i in range(3):
                for j in range(3):
                    dx = max(abs(gx[r, k, i] - cx[m, k, j]) - sx[m, k, j], 0.0)
                    dy = max(abs(gy[r, k, i] - cy[m, k, j]) - sy[m, k, j], 0.0)
                    if dx * dx + dy * dy <= reach2:
                        return k
    return gx.shape[1]


@njit(**_JIT)
def paths_first_contact(gx, gy, moving, cx, cy, sx, sy, nx, ny, nsx, nsy, reach2):  # pragma: no cover - compiled
    """The first step at which each of the ego's paths (circles ``gx``, ``gy``: (R, K, 3)) comes within
    √``reach2`` of a neighbour's circle, K if none does: ``safety.Shield``'s check, each path left at its first
    contact. A neighbour circle's centre is anywhere within ±``sx`` along and ±``sy`` across the road of
    (``cx``, ``cy``) (M, K, 3) at the steps where the path is ``moving`` (R, K), of (``nx``, ``ny``) within
    ``nsx``, ``nsy`` at the others."""
    out = np.empty(gx.shape[0], dtype=np.int64)
    wide, narrow = (cx, cy, sx, sy), (nx, ny, nsx, nsy)
    for r in range(gx.shape[0]):
        out[r] = _first_touch(r, gx, gy, moving, wide, narrow, reach2)
    return out
