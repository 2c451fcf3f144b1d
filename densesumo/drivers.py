"""Background-driver logic that SUMO does not have (docs/benchmark.md, "Background drivers"), over the vehicles of
one scenario or of K laid
end to end (the per-car loops compiled in :mod:`densesumo.kernels`, the same doubles as numpy's formulas).

- Stop-and-go: a per-vehicle telegraph desired speed (v_des, then 0 for the stop period of each
  cycle) with a random phase, rate-limited so SUMO never has to brake at emergency decel.
- Cooperation: SUMO never sees an ego that only partly overlaps a lane (SUMO issue #7496), so each
  step we decide who yields to it. A driver behind the ego in an adjacent lane perceives the ego when
  the ego's body reaches into its lane widened by λ_p on each side; the perceived ego becomes one of
  its leader candidates always when the ego's body overlaps its own lateral footprint, and otherwise
  with probability p_c, drawn again every step. Its same-lane car ahead is a candidate too, and the
  candidate nearest by body distance is its leader (authors' leader selection): a driver with a car
  between it and the ego does not brake for the ego. Yielding is IDM with the ego as the leader.
- Lateral motion: SUMO keeps its cars on their lane centres (no sublane model), so the authors'
  lateral PD runs here, on top: an offset t and heading φ per car, used by collision distance,
  footprint overlap, observation and render.
- Random lane changes: the authors' changer — an attempt only where the side lane's cars are at least
  ``gap`` ahead (rear to rear) and behind (front to front), left preferred; a slow-leader change where
  the leader ahead is slow, the side lane has those gaps, its follower is not much faster and its
  leader is faster than the current one.
"""

from __future__ import annotations

import math

import numpy as np

from densesumo import kernels


def desired_speed(t_s: float, v_des: np.ndarray, stop_go: np.ndarray, cycle_s: np.ndarray,
                  stop_s: np.ndarray, phase_s: np.ndarray) -> np.ndarray:
    """Target desired speed at time ``t_s``: 0 in the last ``stop_s`` seconds of each cycle."""
    in_cycle = np.mod(t_s + phase_s, cycle_s)
    stopping = stop_go & (in_cycle >= cycle_s - stop_s)
    return np.where(stopping, 0.0, v_des)


def ramp(current: np.ndarray, target: np.ndarray, max_change: float) -> np.ndarray:
    """Move ``current`` towards ``target`` by at most ``max_change``."""
    return current + np.minimum(np.maximum(target - current, -max_change), max_change)


def idm_accel(v: np.ndarray, v0: np.ndarray, gap_m: np.ndarray, v_lead: float | np.ndarray,
              delta: np.ndarray, headway_s: np.ndarray, min_gap_m: np.ndarray, accel: np.ndarray,
              decel: np.ndarray) -> np.ndarray:
    """Intelligent Driver Model acceleration behind a leader ``gap_m`` ahead."""
    dyn = v * headway_s + v * (v - v_lead) / (2.0 * np.sqrt(accel * decel))
    s_star = min_gap_m + np.maximum(dyn, 0.0)
    # a zero desired speed (stop phase) makes the free term 1: a = −a_max·(s*/h)², as the authors
    free = np.where(v0 > 0.05, np.minimum((v / np.maximum(v0, 0.05)) ** delta, 1e3), 1.0)
    return accel * (1.0 - free - (s_star / np.maximum(gap_m, 0.1)) ** 2)


GROUP_STRIDE = kernels.GROUP_STRIDE


def group_lanes(lane: np.ndarray, group: np.ndarray | None) -> np.ndarray:
    """Lanes as keys that no two scenarios share (``group``: each car's scenario; None: one scenario)."""
    return lane if group is None else group * GROUP_STRIDE + lane + 1


def yielders(
    rng: np.random.Generator | None, *, x: np.ndarray, y: np.ndarray, psi: np.ndarray, lane: np.ndarray,
    lane_y: np.ndarray, p_coop: np.ndarray, percept_m: np.ndarray, ego_x: float, ego_y: float, ego_psi: float,
    lane_width_m: float, length_m: float, width_m: float, coop_range_m: float, u: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Mask of the drivers of one scenario that yield to the ego this step, and their body distance to it
    (inf: not a candidate). ``lane_y``: the road's lane centres.

    Candidates are drivers in a lane adjacent to the ego's (the lane holding its centre), with their
    centre behind the ego's centre and within ``coop_range_m`` of it. A candidate that perceives the
    ego and takes it as a leader candidate (always on footprint overlap, else with probability p_c:
    one draw per car every step, used or not, from ``rng`` or ``u``) yields only if the ego is nearer by
    body distance than its same-lane leader (authors' rule). ``kernels.yielders`` does K scenarios at once.
    """
    n = len(x)
    u = rng.random(n) if u is None else u
    mask, d, _ = kernels.yielders(
        np.array([0, n]), np.arange(n), *_floats(x, y, psi), np.asarray(lane, dtype=np.int64),
        *_floats(lane_y, p_coop, percept_m, u), np.array([[ego_x, ego_y, 0.0, ego_psi]], dtype=np.float64),
        lane_width_m, length_m, width_m, coop_range_m, *reach_constants(length_m, width_m))
    return mask, d


def _floats(*arrays) -> list[np.ndarray]:
    return [np.asarray(a, dtype=np.float64) for a in arrays]


def reach_constants(length_m: float, width_m: float) -> tuple[float, float]:
    """The constants of the authors' lateral reach |t| + e·|sin(ψ + a)| of a body: (e, a)."""
    return math.hypot(length_m / 2, width_m / 2), math.atan2(width_m, length_m)


def intrusion_leaders(
    rngs: list[np.random.Generator] | None, *, x: np.ndarray, y: np.ndarray, psi: np.ndarray, lane: np.ndarray,
    lane_y: np.ndarray, p_coop: np.ndarray, percept_m: np.ndarray, lane_width_m: float, length_m: float,
    width_m: float, coop_range_m: float, off: np.ndarray | None = None, u: list[np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Background cars that take an intruding background car of an adjacent lane as their leader.

    The authors' leader selection applies to every car, not only the ego: a car ahead in an adjacent
    lane, displaced towards the watcher (centre within a lane width of it) with its body within λ_p of
    its lane's edge (the authors' ``|t| + extent > w_lane/2 − λ_p``, either side), is a leader candidate
    always when it reaches over the watcher's footprint and otherwise with probability p_c (drawn per
    pair and step); the nearest candidate by body distance wins against the same-lane leader. Returns, per
    car, the intruder it follows (−1: none) and the body distance to it (inf).

    ``off``: where each scenario's cars start, when the arrays hold several (None: one); a car sees only its
    own scenario's. The per-pair draws: each scenario's ``rngs[s].random((n_s, n_s))`` (watcher, intruder),
    made only where a car intrudes and there are two cars or more, else jumped over (the stream moves on the
    same); or given, one (n_s, n_s) array per scenario (``u[s]``). ``kernels.intrusion_leaders`` with
    ``kernels.pair_draws`` is the same for K scenarios' stream states (the traffic's).
    """
    n = len(x)
    off = np.array([0, n]) if off is None else np.asarray(off, dtype=np.int64)
    x, y, psi, lane_y, p_coop, percept_m = _floats(x, y, psi, lane_y, p_coop, percept_m)
    lane = np.asarray(lane, dtype=np.int64)
    reach_e, reach_a = reach_constants(length_m, width_m)
    intruded = kernels.intruded(off, np.arange(n), y, psi, lane, lane_y, percept_m, lane_width_m, reach_e, reach_a)
    if u is None:  # each scenario's generator's stream, continued in the kernel and handed back
        states = np.stack([kernels.pcg64_state(r) for r in rngs])[:, None]
        u_flat, u_off, drawn = kernels.pair_draws(states, 0, off, intruded)
        for r, st in zip(rngs, states[:, 0], strict=True):
            kernels.set_pcg64_state(r, st)
    else:
        sizes = np.diff(off)
        drawn = (sizes >= 2) & intruded
        u_flat = np.concatenate([np.ravel(u[s]) for s in np.flatnonzero(drawn)] + [np.zeros(0)])
        u_off = np.concatenate([[0], np.cumsum(np.where(drawn, sizes * sizes, 0))[:-1]])
    if not drawn.any():
        return np.full(n, -1, dtype=np.int64), np.full(n, np.inf)
    return kernels.intrusion_leaders(off, drawn, u_flat, u_off, x, y, psi, lane, lane_y, p_coop, percept_m,
                                     lane_width_m, length_m, width_m, coop_range_m, reach_e, reach_a)


def lateral_step(offset_m: np.ndarray, heading_rad: np.ndarray, speed: np.ndarray, bias_draw: np.ndarray,
                 dt: float, kp: float, kd: float, bias_m: float, accel_max: float) -> tuple[np.ndarray, np.ndarray]:
    """One step of the authors' lateral PD and Frenet point mass: new (offset, heading).

    a_lat = −kp·(t + bias·U) − kd·v_t, clipped to ±``accel_max``; t += v_t·dt + ½·a_lat·dt²; the heading
    is the direction of the new Frenet velocity, 0 once the longitudinal speed is ≤ 0.4 m/s (authors).
    """
    offset, v_t2, v_s, moving = kernels.lateral_pd(*(np.asarray(a, dtype=np.float64) for a in (
        offset_m, heading_rad, speed, bias_draw)), float(dt), float(kp), float(kd), float(bias_m), float(accel_max))
    return offset, np.where(moving, np.arctan2(v_t2, v_s), 0.0)  # (numpy's arctan2, as before)


def lane_change_targets(*, x: np.ndarray, lane: np.ndarray, v: np.ndarray, v_des: np.ndarray,
                        attempt: np.ndarray, movable: np.ndarray, lane_lo: int | np.ndarray, lane_hi: int,
                        gap_m: float, leader_range_m: float = 20.0, length_m: float = 4.0,
                        group: np.ndarray | None = None) -> np.ndarray:
    """Target lane of each of the first ``len(movable)`` cars that changes lanes now (−1: none), by the
    authors' changer.

    ``movable`` cars may change between lanes ``lane_lo`` (per car, or one for all) … ``lane_hi``; the
    other cars, and the cars after the first ``len(movable)`` (the ego, a blocker: ``v_des``, ``attempt``,
    ``movable`` and ``lane_lo`` hold the first cars' only), are there to be seen. A random ``attempt`` needs
    the side lane's leader more than ``gap_m`` ahead (centre to centre, equal lengths: rear to rear) and its
    follower more than ``gap_m`` behind; the slow-leader change (every step) needs the same gaps, a leader
    within ``leader_range_m`` (bumper gap) no faster than min(v_des, v), a side follower no faster than
    v + 1 and a side leader faster than the current one. Left is preferred (the authors' code). ``group``:
    each car's scenario, when the arrays hold several (no car sees another scenario's).
    """
    m = len(movable)
    lo = lane_lo if isinstance(lane_lo, np.ndarray) else np.full(m, lane_lo)
    return kernels.lane_change_targets(x, lane, group_lanes(lane, group), v, v_des, attempt, movable,
                                       lo.astype(np.int64, copy=False), lane_hi, gap_m, leader_range_m, length_m)
