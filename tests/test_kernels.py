"""The compiled kernels give, bit for bit, what the numpy formulation of benchmark version 2 gives
(``reference_drivers``), on random scenes: same cars chosen, same doubles — so no episode changed."""

import math

import numpy as np
import pytest
import reference_drivers as ref
from numba import njit

from densesumo import drivers as drv
from densesumo import geometry, kernels
from densesumo.config import ScenarioConfig
from densesumo.state import lane_index
from densesumo.world import min_distances

LANES = np.array([-7.5, -4.5, -1.5])


def _numpy_math_is_the_c_librarys() -> bool:
    """Whether numpy's vectorised tan, arctan and hypot give the C library's doubles on this CPU. They do without
    AVX-512; with it numpy dispatches to its own AVX-512 versions, a few ulp off on ~0.5 % of arguments. The
    kernels (and so every episode: tests/test_golden.py) call the C library, so only the numpy *reference* of
    these tests moves there, and the comparisons below fall back from bit-equality to a few ulp."""
    x = np.random.default_rng(0).normal(0, 2, 20_000)
    return (np.array_equal(np.tan(x), [math.tan(v) for v in x])
            and np.array_equal(np.arctan(x), [math.atan(v) for v in x])
            and np.array_equal(np.hypot(x, 3.0), [math.hypot(v, 3.0) for v in x]))


NUMPY_IS_LIBM = _numpy_math_is_the_c_librarys()


def _same(got, want) -> bool:
    """Bit-equal where numpy's math is the C library's; else equal to ~1e-12 (a formula error is far larger)."""
    got, want = np.asarray(got), np.asarray(want)
    if NUMPY_IS_LIBM:
        return np.array_equal(got, want)
    return got.shape == want.shape and np.allclose(got, want, rtol=1e-12, atol=1e-12)


def test_the_c_library_math_the_kernels_use_equals_numpys():
    # the kernels call cos, sin, hypot and sqrt car by car; numpy's vectorised versions must give the same
    # doubles on this machine, or the kernels would not reproduce benchmark version 2's episodes (where numpy
    # has AVX-512 versions of its own: within 4 ulp, and the golden trajectory hashes are the episodes' check)
    rng = np.random.default_rng(0)
    a, b = rng.normal(0, 2, 200_000), rng.normal(0, 30, 200_000)

    @njit
    def each(a, b):
        out = np.empty((6, len(a)))
        for i in range(len(a)):
            out[0, i], out[1, i] = math.cos(a[i]), math.sin(a[i])
            out[2, i], out[3, i] = math.hypot(a[i], b[i]), math.sqrt(abs(b[i]))
            out[4, i], out[5, i] = math.tan(a[i]), math.atan(b[i])  # the bicycle's arc
        return out

    got = each(a, b)
    want = np.stack([np.cos(a), np.sin(a), np.hypot(a, b), np.sqrt(np.abs(b)), np.tan(a), np.arctan(b)])
    if NUMPY_IS_LIBM:
        assert np.array_equal(got, want)
    else:
        np.testing.assert_array_max_ulp(got, want, maxulp=4)
    wrapped = ((a + np.pi) % (2 * np.pi) - np.pi)

    @njit
    def wrap(a):
        out = np.empty(len(a))
        for i in range(len(a)):
            out[i] = (a[i] + np.pi) % (2.0 * np.pi) - np.pi
        return out

    assert np.array_equal(wrap(a), wrapped)


def _scene(rng, n, offsets=1.4):
    lane = rng.integers(0, 3, n)
    return dict(x=np.round(rng.uniform(-45, 45, n), int(rng.integers(0, 3))), lane=lane,
                y=LANES[lane] + rng.uniform(-offsets, offsets, n),
                psi=np.where(rng.random(n) < 0.5, 0.0, rng.uniform(-0.3, 0.3, n)),
                p_coop=rng.uniform(0, 1, n), percept_m=rng.uniform(0, 0.6, n))


def test_yielders_equal_the_numpy_formulation():
    rng = np.random.default_rng(1)
    yields = 0
    for _ in range(400):
        n = int(rng.integers(0, 40))
        s = _scene(rng, n)
        ego_y, ego_psi = float(rng.uniform(-7.5, -3.0)), float(rng.uniform(-0.4, 0.4))
        h = geometry.half_extent_y(ego_psi, 4.0, 1.8)
        ego = dict(ego_x=float(rng.uniform(-5, 5)), ego_y=ego_y, ego_psi=ego_psi)
        u = rng.random(n)
        common = dict(x=s["x"], y=s["y"], psi=s["psi"], lane=s["lane"], p_coop=s["p_coop"], percept_m=s["percept_m"],
                      lane_width_m=3.0, length_m=4.0, width_m=1.8, coop_range_m=30.0, u=u, **ego)
        got = drv.yielders(None, lane_y=LANES, **common)
        # (the ego's lane and lateral extent as the env computes them: state.lane_index, geometry.half_extent_y)
        want = ref.yielders(None, lane_center_y=LANES[np.clip(s["lane"], 0, 2)], ego_lane=lane_index(ego_y, -7.5, 3.0),
                            ego_y_lo=ego_y - h, ego_y_hi=ego_y + h, **common)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        yields += int(got[0].sum())
    assert yields > 50  # the case is exercised


def test_intrusion_leaders_equal_the_numpy_formulation():
    rng = np.random.default_rng(2)
    follows = 0
    for _ in range(200):
        sizes = rng.integers(0, 30, int(rng.integers(1, 5)))
        off = np.cumsum([0, *sizes])
        s = _scene(rng, int(off[-1]))
        common = dict(x=s["x"], y=s["y"], psi=s["psi"], lane=s["lane"], p_coop=s["p_coop"], percept_m=s["percept_m"],
                      lane_width_m=3.0, length_m=4.0, width_m=1.8, coop_range_m=30.0)
        seeds = rng.integers(0, 2**32, len(sizes))
        mine = [np.random.default_rng(q) for q in seeds]
        got = drv.intrusion_leaders(mine, lane_y=LANES, off=off, **common)
        theirs = [np.random.default_rng(q) for q in seeds]
        group = np.repeat(np.arange(len(sizes)), sizes)
        lead = ref.leader_distance(s["x"], s["y"], s["psi"], drv.group_lanes(s["lane"], group), 4.0, 1.8)
        lane_c = LANES[np.clip(s["lane"], 0, 2)]
        for i, lo, hi in zip(range(len(sizes)), off[:-1], off[1:], strict=True):  # each scenario alone
            part = {k: a[lo:hi] for k, a in common.items() if isinstance(a, np.ndarray)}
            scalars = {k: a for k, a in common.items() if not isinstance(a, np.ndarray)}
            who, d = ref.intrusion_leaders(theirs[i], lane_center_y=lane_c[lo:hi], lead_dist=lead[lo:hi], **part,
                                           **scalars)
            assert np.array_equal(got[0][lo:hi], np.where(who >= 0, who + lo, -1))
            assert np.array_equal(got[1][lo:hi], d)
            follows += int((who >= 0).sum())
        for a, b in zip(mine, theirs, strict=True):  # each stream moved on the same (drawn or skipped)
            assert a.random() == b.random()
    assert follows > 20


def test_lane_changer_equals_the_numpy_formulation():
    rng = np.random.default_rng(3)
    changes = 0
    for _ in range(1500):
        k = int(rng.integers(1, 5))
        sizes = rng.integers(0, 30, k)
        m = int(sizes.sum())
        n = m + 2 * k  # each scenario's ego and blocker: seen only
        x = np.round(rng.uniform(0, 150, n), int(rng.integers(0, 3)))  # ties too
        lanes = int(rng.integers(2, 5))
        lane, v = rng.integers(0, lanes, n), np.round(rng.uniform(0, 8, n), 1)
        args = dict(x=x, lane=lane, v=v, v_des=rng.uniform(0, 8, m), attempt=rng.random(m) < 0.3,
                    movable=rng.random(m) < 0.8, lane_hi=lanes - 1, gap_m=float(rng.choice([4.0, 8.0, 12.0])),
                    lane_lo=rng.integers(0, 2, m) if rng.random() < 0.5 else int(rng.integers(0, 2)),
                    group=None if k == 1 else np.concatenate([np.repeat(np.arange(k), sizes), np.arange(k),
                                                              np.arange(k)]))
        got = drv.lane_change_targets(**args)
        assert np.array_equal(got, ref.lane_change_targets(**args))
        changes += int((got >= 0).sum())
    assert changes > 1000


def _ego_states(rng, n):
    v = np.where(rng.random(n) < 0.2, rng.uniform(0, 0.3, n), rng.uniform(0, 9, n))  # some stop within the step
    a = rng.uniform(-4, 3.5, n)
    d = np.where(rng.random(n) < 0.2, 0.0, rng.uniform(-0.6, 0.6, n))  # some straight
    return rng.uniform(0, 300, n), rng.uniform(-9, 0, n), rng.uniform(-0.5, 0.5, n), v, a, d


def test_the_ego_arcs_equal_the_numpy_formulation_and_the_scalar_step():
    rng = np.random.default_rng(7)
    x, y, psi, v, a, d = _ego_states(rng, 20_000)
    got = kernels.bicycle_arcs(x, y, psi, v, a, d, 0.2, 1.5, 1.5)
    want = ref.propagate_batch(x, y, psi, v, a, d, 0.2, 1.5, 1.5)
    assert all(_same(g, w) for g, w in zip(got, want, strict=True))
    for i in range(0, 20_000, 997):  # and the env's own scalar step is the same function
        assert geometry.bicycle_arc(x[i], y[i], psi[i], v[i], a[i], d[i], 0.2, 1.5, 1.5) == tuple(g[i] for g in got)


def test_the_shields_braking_paths_equal_the_numpy_formulation():
    from densesumo.config import EgoConfig
    from densesumo.net import load_geometry
    from densesumo.safety import Shield

    rng = np.random.default_rng(8)
    shield = Shield(load_geometry(3))
    x, y, psi, v, a, d = _ego_states(rng, 3000)
    lane_y = np.asarray(shield.road.lane_center_y)
    home = lane_y[np.clip(shield.road.lane_of_y(y), 0, 2)]
    e = EgoConfig()
    args = (25, 0.2, e.l_rear_m, e.l_front_m, *shield._fallback_limits())
    hold = rng.random(len(x)) < 0.5
    rate = rng.choice([-0.4, -0.2, 0.0, 0.2, 0.4], len(x))
    got = kernels.braking_paths(x, y, psi, v, a, d, home, rate, hold, *args)
    want = ref.fallback_paths(x, y, psi, v, a, d, home, *args)
    held = ref.held_paths(x, y, psi, v, a, d, rate, *args[:4], e.jerk_mps3[0], e.accel_mps2[0], *e.steer_rad)
    for g, w, h in zip(got, want, held, strict=True):
        assert _same(g[~hold], w[~hold]) and _same(g[hold], h[hold])


def test_the_shields_path_check_equals_the_numpy_formulation():
    rng = np.random.default_rng(9)
    for _ in range(20):
        r, m, k = rng.integers(1, 26), rng.integers(1, 30), 26
        gx, gy = rng.uniform(0, 40, (r, k, 3)), rng.uniform(-4, 0, (r, k, 3))
        cx, cy = rng.uniform(0, 40, (m, k, 3)), rng.uniform(-4, 0, (m, k, 3))
        wide = (cx, cy, rng.uniform(0, 0.3, (m, k, 3)), rng.uniform(0, 0.3, (m, k, 3)))
        narrow = (cx + rng.uniform(-0.2, 0.2, (m, k, 3)), cy, np.zeros((m, k, 3)), rng.uniform(0, 0.05, (m, k, 3)))
        moving = rng.random((r, k)) < 0.7
        for reach2 in (1e-4, 0.01, 0.5):  # from mostly clear to all touching
            got = kernels.paths_first_contact(gx, gy, moving, *wide, *narrow, reach2)
            assert np.array_equal(got, ref.paths_first_contact(gx, gy, moving, wide, narrow, reach2))


def test_the_shields_clearance_equals_the_numpy_formulation():
    rng = np.random.default_rng(10)
    for _ in range(20):
        r, m, k = rng.integers(1, 8), rng.integers(0, 30), 26
        gx, gy = rng.uniform(0, 40, (r, k, 3)), rng.uniform(-4, 0, (r, k, 3))
        boxes = (rng.uniform(0, 40, (m, k, 3)), rng.uniform(-4, 0, (m, k, 3)), rng.uniform(0, 0.3, (m, k, 3)),
                 rng.uniform(0, 0.3, (m, k, 3)))
        moving = rng.random((r, k)) < rng.choice([0.0, 0.7])
        np.testing.assert_allclose(kernels.paths_clearance(gx, gy, moving, *boxes),
                                   ref.paths_clearance(gx, gy, moving, *boxes), rtol=1e-12)


def test_lateral_step_equals_the_numpy_formulation():
    rng = np.random.default_rng(4)
    n = 5000
    t, phi = rng.uniform(-1, 1, n), rng.uniform(-0.2, 0.2, n)
    v = np.where(rng.random(n) < 0.2, 0.3, rng.uniform(0, 9, n))  # some below 0.4 m/s: heading 0
    for _ in range(5):
        u = rng.random(n)
        got = drv.lateral_step(t, phi, v, u, 0.2, 3.0, 2.0, 0.2, 1.034)
        want = ref.lateral_step(t, phi, v, u, 0.2, 3.0, 2.0, 0.2, 1.034)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        t, phi = got


@pytest.mark.parametrize("k", [1, 3])
def test_min_distance_is_the_smallest_over_every_car(k):
    rng = np.random.default_rng(5)

    class Ego:
        def __init__(self):
            self.x, self.y, self.psi = rng.uniform(-5, 5), rng.uniform(-7, -2), rng.uniform(-0.5, 0.5)

    for _ in range(100):
        egos = [Ego() for _ in range(k)]
        cars = []
        for _ in range(k):
            n = int(rng.integers(0, 12))
            cars.append((rng.uniform(-20, 20, n), rng.uniform(-12, 4, n), rng.uniform(-0.5, 0.5, n)))
        cfg = ScenarioConfig().world_model
        got = min_distances(egos, cars, cfg)
        for e, (x, y, psi), d in zip(egos, cars, got, strict=True):
            want = float(geometry.circle_distance(e.x, e.y, e.psi, x, y, psi).min()) if len(x) else math.inf
            assert d == want


def test_min_distance_sees_a_car_two_lanes_over_nearer_than_one_ahead():
    # benchmark version 2 measured only cars within ±6 m across the road once one of them was nearer than
    # 5.9 m; a car 6.1 m to the side (4.28 m away) is nearer than one 9.2 m ahead (5.18 m away)
    ego = type("Ego", (), {"x": 0.0, "y": 0.0, "psi": 0.0})
    cfg = ScenarioConfig().world_model
    d = min_distances([ego], [(np.array([7.0 + 2.222, 0.0]), np.array([0.0, 6.1]), np.zeros(2))], cfg)[0]
    assert d == pytest.approx(6.1 - 1.818)


def test_lane_zero_cars_change_only_where_the_scenario_lets_them():
    """``ego_lane_changes``: a lane-0 car (the ego's lane, which ends) with an attempt and free gaps beside it
    changes into lane 1 by the authors' changer; by default lane-0 cars stay in their lane."""
    x = np.array([500.0, 470.0, 530.0])  # the car in lane 0, and lane-1 cars 30 m behind and ahead of it
    lane = np.array([0, 1, 1])
    g = np.arange(3)
    common = dict(off=np.array([0, 3]), g=g, x=x, lane=lane, v=np.full(3, 2.0), alive=np.ones(3, bool),
                  ctrl=np.zeros(3, bool), vmax=np.full(3, 4.0), u=np.array([0.0, 1.0, 1.0]), p_attempt=0.5,
                  ego_x=np.array([480.0]), ego_lane=np.array([0]), ego_v=np.array([1.0]), inner_m=41.0,
                  escape=True, target_lane=1, half_len_m=2.0, deadend_x=999.0, lane_hi=2, gap_m=12.0,
                  length_m=4.0)
    assert kernels.scene_lane_changes(**common, from_lane0=False)[0] == -1
    assert kernels.scene_lane_changes(**common, from_lane0=True)[0] == 1
    near = dict(common, x=np.array([500.0, 495.0, 530.0]))  # a lane-1 car 5 m behind: no 12 m gap
    assert kernels.scene_lane_changes(**near, from_lane0=True)[0] == -1
