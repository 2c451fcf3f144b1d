"""The drivers layer (docs/benchmark.md, "Background drivers"): leader selection, lateral PD, the authors' lane
changer."""

import numpy as np
import pytest
import reference_drivers as ref

from densesumo import drivers as drv
from densesumo import kernels

LANES = np.array([-7.5, -4.5, -1.5])  # lane centres (y), lane 0 the one that ends


def yield_to_ego(x, lane, p_coop, ego_y, y=None, rng=None):
    x = np.asarray(x, float)
    lane = np.asarray(lane)
    y = LANES[lane] if y is None else np.asarray(y, float)
    n = len(x)
    return drv.yielders(
        rng or np.random.default_rng(0), x=x, y=y, psi=np.zeros(n), lane=lane, lane_y=LANES,
        p_coop=np.full(n, p_coop), percept_m=np.zeros(n), ego_x=0.0, ego_y=ego_y, ego_psi=0.0, lane_width_m=3.0,
        length_m=4.0, width_m=1.8, coop_range_m=50.0,
    )


NOSE_IN = -6.0 + 0.3 - 0.9  # the ego's body 0.3 m over the lane line (at y = −6)


def test_only_the_first_driver_behind_yields_to_a_nose_in():
    mask, d = yield_to_ego([-7.0, -13.0, -19.0], [1, 1, 1], 1.0, NOSE_IN)
    assert mask.tolist() == [True, False, False]
    assert 0 < d[0] < 50


def test_a_driver_with_a_car_between_it_and_the_ego_never_yields():
    # the car alongside the ego is nearer to the second driver than the ego is
    for p_c in (0.0, 0.5, 1.0):
        for seed in range(20):
            mask, _ = yield_to_ego([-1.0, -7.0], [1, 1], p_c, NOSE_IN, rng=np.random.default_rng(seed))
            assert not mask[1]


def test_aggressive_drivers_yield_only_to_a_footprint_overlap():
    mask, _ = yield_to_ego([-7.0], [1], 0.0, NOSE_IN)
    assert not mask.any()
    deep = -6.0 + 0.8 - 0.9  # 0.8 m in (its centre still in lane 0): over the driver's footprint (edge at −6 + 0.6)
    mask, _ = yield_to_ego([-7.0], [1], 0.0, deep)
    assert mask.all()


def test_a_driver_ahead_of_the_ego_or_beyond_range_does_not_yield():
    mask, _ = yield_to_ego([3.0, -60.0], [1, 1], 1.0, NOSE_IN)
    assert not mask.any()


def test_intruding_background_car_becomes_a_leader():
    # lane-2 car at x=0 pushed 0.8 m towards lane 1; a lane-1 driver 6 m behind it, its own leader far ahead
    x, lane = np.array([0.0, -6.0, 30.0]), np.array([2, 1, 1])
    y = LANES[lane] + np.array([-0.8, 0.0, 0.0])
    common = dict(x=x, y=y, psi=np.zeros(3), lane=lane, lane_y=LANES, percept_m=np.zeros(3),
                  lane_width_m=3.0, length_m=4.0, width_m=1.8, coop_range_m=50.0)
    lead = ref.leader_distance(x, y, np.zeros(3), lane, 4.0, 1.8)
    who, d = drv.intrusion_leaders([np.random.default_rng(0)], p_coop=np.ones(3), **common)
    assert who.tolist() == [-1, 0, -1] and 0 < d[1] < lead[1]
    who, _ = drv.intrusion_leaders([np.random.default_rng(0)], p_coop=np.zeros(3), **common)
    assert (who == -1).all()  # no footprint overlap, p_c = 0
    # centred again: no longer a candidate for anyone
    common["y"] = LANES[lane]
    who, _ = drv.intrusion_leaders([np.random.default_rng(0)], p_coop=np.ones(3), **common)
    assert (who == -1).all()


def test_skipped_draws_leave_the_stream_where_the_draws_would():
    # intrusion_leaders skips its per-pair draws when nobody intrudes: the stream must move on the same
    x, lane = np.array([0.0, -6.0, 30.0]), np.array([2, 1, 1])
    common = dict(x=x, y=LANES[lane], psi=np.zeros(3), lane=lane, lane_y=LANES, p_coop=np.ones(3),
                  percept_m=np.zeros(3), lane_width_m=3.0, length_m=4.0, width_m=1.8, coop_range_m=50.0)
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    who, _ = drv.intrusion_leaders([a], **common)  # everyone centred: no intruder, the draws skipped
    assert (who == -1).all()
    b.random((3, 3))
    assert a.random() == b.random()
    common["y"] = LANES[lane] + np.array([-0.8, 0.0, 0.0])  # an intruder: the draws made
    drv.intrusion_leaders([a], **common)
    b.random((3, 3))
    assert a.random() == b.random()


def test_the_kernels_streams_are_numpys_generators():
    # the run-time streams are continued in the kernels from each episode's PCG64 generator: the same doubles,
    # the same jumps, whatever the split
    seeds = np.random.SeedSequence(4).spawn(3)
    gens = [np.random.default_rng(s) for s in seeds]
    states = np.stack([kernels.pcg64_state(g) for g in gens])[:, None].copy()  # (K, 1, 4)
    for sizes in ([60, 0, 45], [1, 2, 3000], [7, 7, 7]):
        off = np.concatenate([[0], np.cumsum(sizes)])
        got = kernels.uniforms(states, 0, off)
        assert np.array_equal(got, np.concatenate([g.random(n) for g, n in zip(gens, sizes, strict=True)]))
        wanted = np.array([True, False, True])
        u, u_off, drawn = kernels.pair_draws(states, 0, off, wanted)
        for i, (g, n) in enumerate(zip(gens, sizes, strict=True)):
            if n >= 2 and wanted[i]:
                assert drawn[i] and np.array_equal(u[u_off[i]:u_off[i] + n * n], g.random((n, n)).ravel())
            elif n >= 2:
                g.bit_generator.advance(n * n)
    assert np.array_equal(kernels.uniforms(states, 0, np.array([0, 5, 10, 15])),
                          np.concatenate([g.random(5) for g in gens]))
    g = np.random.default_rng(9)
    st = kernels.pcg64_state(g)[None, None].copy()
    kernels.uniforms(st, 0, np.array([0, 17]))
    kernels.set_pcg64_state(g, st[0, 0])
    assert g.random() == np.random.default_rng(9).random(18)[-1]
    with pytest.raises(TypeError, match="PCG64"):
        kernels.pcg64_state(np.random.Generator(np.random.MT19937(1)))


def test_intrusion_leaders_of_several_scenarios_at_once_are_each_ones_alone():
    rng = np.random.default_rng(11)
    parts, alone = [], []
    for m in (16, 2, 24):  # three scenarios laid end to end, intruders in each
        lane = rng.integers(0, 3, m)
        x = rng.uniform(-40, 40, m)
        y = LANES[lane] + rng.uniform(-1.4, 1.4, m)
        common = dict(x=x, y=y, psi=rng.uniform(-0.1, 0.1, m), lane=lane, lane_y=LANES,
                      p_coop=rng.uniform(0.3, 1, m), percept_m=rng.uniform(0, 0.5, m), lane_width_m=3.0,
                      length_m=4.0, width_m=1.8, coop_range_m=50.0)
        u = rng.random((m, m))
        alone.append(drv.intrusion_leaders(None, u=[u], **common))
        parts.append((common, u))
    assert sum((o >= 0).sum() for o, _ in alone) >= 3  # the case is exercised
    off = np.cumsum([0, *(len(c["x"]) for c, _ in parts)])
    joined = {k: np.concatenate([c[k] for c, _ in parts]) if k != "lane_y" and isinstance(parts[0][0][k], np.ndarray)
              else parts[0][0][k] for k in parts[0][0]}
    who, d = drv.intrusion_leaders(None, u=[u for _, u in parts], off=off, **joined)
    for (o, dd), lo, hi in zip(alone, off[:-1], off[1:], strict=True):
        assert np.array_equal(who[lo:hi], np.where(o >= 0, o + lo, -1)) and np.array_equal(d[lo:hi], dd)


def test_lateral_pd_relaxes_to_the_authors_right_bias():
    rng = np.random.default_rng(1)
    t, phi = rng.uniform(-0.75, 0.75, 300), rng.uniform(-0.1, 0.1, 300)
    for _ in range(200):
        t, phi = drv.lateral_step(t, phi, np.full(300, 3.0), rng.random(300), 0.2, 3.0, 2.0, 0.2, 1.034)
    assert abs(t.mean() + 0.1) < 0.02 and np.all(np.abs(t + 0.1) < 0.15) and np.all(np.abs(phi) < 0.05)
    # a car at (almost) a standstill keeps heading 0 (authors: below 0.4 m/s)
    _, phi = drv.lateral_step(np.array([0.5]), np.array([0.05]), np.array([0.3]), np.zeros(1), 0.2, 3, 2, 0.2, 1.034)
    assert phi[0] == 0.0


def changes(x, lane, v, v_des=None, attempt=None, lane_lo=1, lane_hi=2):
    x, lane, v = (np.asarray(a, float) for a in (x, lane, v))
    lane = lane.astype(int)
    n = len(x)
    return drv.lane_change_targets(
        x=x, lane=lane, v=v, v_des=np.full(n, 5.0) if v_des is None else np.asarray(v_des, float),
        attempt=np.zeros(n, bool) if attempt is None else np.asarray(attempt), movable=np.ones(n, bool),
        lane_lo=lane_lo, lane_hi=lane_hi, gap_m=12.0)


def test_random_change_needs_the_authors_gaps():
    # car 0 in lane 1; lane 2 has cars 13 m ahead and 13 m behind (centre to centre)
    assert changes([0, 13, -13], [1, 2, 2], [3, 3, 3], attempt=[True, False, False])[0] == 2
    assert changes([0, 11, -13], [1, 2, 2], [3, 3, 3], attempt=[True, False, False])[0] == -1
    assert changes([0, 13, -11], [1, 2, 2], [3, 3, 3], attempt=[True, False, False])[0] == -1
    assert changes([0, 13, -13], [1, 2, 2], [3, 3, 3])[0] == -1  # no attempt, no slow leader


def test_slow_leader_change():
    # a slow leader 6 m (bumper) ahead; lane 2 open with a faster leader and a follower no faster than v + 1
    x, lane = [0, 10, 15, -15], [1, 1, 2, 2]
    assert changes(x, lane, [3, 1, 3, 3.5])[0] == 2
    assert changes(x, lane, [3, 1, 3, 4.5])[0] == -1  # the side follower is faster than v + 1
    assert changes(x, lane, [3, 1, 0.5, 3])[0] == -1  # the side leader is no faster than the current one
    assert changes(x, lane, [3, 3.5, 5, 3], v_des=[4, 5, 5, 5])[0] == -1  # the leader is not slow


def test_left_is_preferred_and_the_lowest_lane_is_per_car():
    # car in lane 1 of a 3-lane road, both sides empty
    assert changes([0], [1], [3], attempt=[True], lane_lo=0)[0] == 2
    assert changes([0, 0.5], [1, 2], [3, 3], attempt=[True, False], lane_lo=np.array([0, 1]))[0] == 0
    assert changes([0], [1], [3], attempt=[True], lane_lo=1, lane_hi=1)[0] == -1


@pytest.mark.parametrize("n", [0, 1])
def test_tiny_inputs(n):
    assert len(changes(np.zeros(n), np.ones(n), np.zeros(n))) == n


def _changes_by_hand(x, lane, v, v_des, attempt, movable, lo, hi, gap, group, leader_range=20.0, length=4.0):
    """The authors' changer car by car (continuous x: no ties), for the vectorised one to be checked against."""
    target = []
    for i in range(len(movable)):
        same = [j for j in range(len(x)) if j != i and group[j] == group[i]]
        ahead = [j for j in same if lane[j] == lane[i] and x[j] > x[i]]
        lead = min(ahead, key=lambda j: x[j]) if ahead else None
        slow = lead is not None and x[lead] - x[i] - length < leader_range and v[lead] <= min(v_des[i], v[i])
        t = -1
        if movable[i] and (attempt[i] or slow):
            for side in (-1, 1):
                s = lane[i] + side
                if not (lo[i] <= s <= hi and lo[i] <= lane[i] <= hi):
                    continue
                fore = [j for j in same if lane[j] == s and x[j] >= x[i]]
                rear = [j for j in same if lane[j] == s and x[j] < x[i]]
                f = min(fore, key=lambda j: x[j]) if fore else None
                r = max(rear, key=lambda j: x[j]) if rear else None
                room = (f is None or x[f] - x[i] > gap) and (r is None or x[i] - x[r] > gap)
                slow_ok = room and slow and (r is None or v[r] <= v[i] + 1) and (f is None or v[f] > v[lead])
                if (attempt[i] and room) or slow_ok:
                    t = s
        target.append(t)
    return np.array(target)


def test_lane_changer_matches_the_rule_car_by_car():
    rng = np.random.default_rng(3)
    for _ in range(60):
        k = int(rng.integers(1, 4))
        sizes = rng.integers(1, 25, k)
        m = int(sizes.sum())
        group = np.concatenate([np.repeat(np.arange(k), sizes), np.arange(k)])  # + one seen-only car each
        n = len(group)
        x, lane, v = rng.uniform(0, 120, n), rng.integers(0, 3, n), rng.uniform(0, 6, n)
        v_des, attempt, movable = rng.uniform(0, 6, m), rng.random(m) < 0.3, rng.random(m) < 0.8
        lo = rng.integers(0, 2, m)
        got = drv.lane_change_targets(x=x, lane=lane, v=v, v_des=v_des, attempt=attempt, movable=movable, lane_lo=lo,
                                      lane_hi=2, gap_m=8.0, group=None if k == 1 else group)
        assert np.array_equal(got, _changes_by_hand(x, lane, v, v_des, attempt, movable, lo, 2, 8.0, group))
