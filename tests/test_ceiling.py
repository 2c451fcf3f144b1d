"""The ways a seed is lost besides the dense start: no room to merge (``densesumo.ceiling.merge_room``) and boxed
in by the lane-0 queue (``queue_room``)."""

from dataclasses import replace

import numpy as np
import pytest

from densesumo.ceiling import (
    Queue,
    boxed_in,
    boxed_seeds,
    dense_start_ceiling,
    env_merge_room,
    is_boxed,
    merge_room,
    queue_room,
)
from densesumo.config import EgoConfig
from densesumo.ego import EgoState, step_jerk
from densesumo.env import DenseMergeEnv
from densesumo.episode import road_failures
from densesumo.geometry import circle_distance
from densesumo.net import load_geometry

CFG = EgoConfig()
ROAD = load_geometry(3)
HALF, DT, STEPS = 2.0, 0.2, 200


def start(free_m: float, v: float = 1.5, offset_m: float = 0.0, psi: float = 0.0) -> EgoState:
    """An ego in lane 0, ``offset_m`` towards the target lane, with ``free_m`` between its bumper and the end."""
    return EgoState(ROAD.deadend_x - free_m - HALF, ROAD.lane_center_y[0] + offset_m, psi, v, 0.0, 0.0)


def merges(s: EgoState, controls) -> bool:
    """Whether the centre reaches the target lane before a dead end or off road, playing ``controls``."""
    for jerk, rate in controls:
        s = step_jerk(s, jerk, rate, DT, CFG)
        if ROAD.lane_of_y(s.y) == ROAD.target_lane:
            return True
        deadend, offroad = road_failures(s.x, s.y, s.psi, 0, ROAD, HALF)
        if deadend or offroad:
            return False
    return False


def room(s: EgoState) -> bool:
    return merge_room(s, ROAD, CFG, HALF, DT, STEPS)


def threshold(v: float, offset_m: float) -> float:
    """The free distance where there starts to be room, to 1 mm."""
    lo, hi = 0.0, 20.0
    assert not room(start(lo, v, offset_m)) and room(start(hi, v, offset_m))
    while hi - lo > 1e-3:
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if room(start(mid, v, offset_m)) else (mid, hi)
    return hi


def test_an_ego_at_the_lane_end_has_no_room_and_one_far_from_it_has():
    assert not room(start(0.5))
    assert room(start(10.0))
    assert room(start(10.0, v=4.0))


def test_the_faster_the_ego_and_the_farther_from_the_target_lane_the_more_room_it_needs():
    """(Failures are checked at the end of each 0.2 s step, as the env checks them: offsets that merge in the
    same step need the same room.)"""
    assert threshold(0.5, 0.0) < threshold(1.5, 0.0) < threshold(2.5, 0.0)
    assert threshold(1.5, 0.8) < threshold(1.5, 0.0) <= threshold(1.5, -0.5) < threshold(1.5, -1.0)


def test_an_ego_that_passes_the_end_within_a_step_has_room():
    """Failures are checked at a step's end: at 3 m/s an ego that only steers crosses into the target lane in
    the step its bumper passes the end, where the manoeuvre (which brakes first) hits the end. That is room."""
    s = start(1.9, v=3.0, offset_m=1.05)
    manoeuvre = [(CFG.jerk_mps3[0], CFG.steer_rate_radps[1])] * 8 + [(CFG.jerk_mps3[1], CFG.steer_rate_radps[1])] * 8
    assert merges(s, [(CFG.jerk_mps3[1], CFG.steer_rate_radps[1])] * 20) and not merges(s, manoeuvre)
    assert room(s)


@pytest.mark.parametrize("v, offset_m", [(0.5, 0.0), (1.5, 0.3), (2.0, -0.4)])
def test_no_control_merges_where_there_is_no_room(v, offset_m):
    """Just short of the threshold, thousands of control sequences — random, and the manoeuvre's own family
    with other braking and steering — never merge."""
    d = threshold(v, offset_m)
    assert room(start(d + 0.01, v, offset_m))
    s = start(d - 0.01, v, offset_m)
    rng = np.random.default_rng(0)
    (j_lo, j_hi), (r_lo, r_hi) = CFG.jerk_mps3, CFG.steer_rate_radps
    for _ in range(1500):
        jerk = rng.uniform(j_lo, j_hi, STEPS)
        rate = np.where(rng.random(STEPS) < 0.7, r_hi, rng.uniform(r_lo, r_hi, STEPS))
        assert not merges(s, zip(jerk, rate, strict=True))
    for brake_steps in range(0, 15):
        for jerk in (j_lo, j_lo / 2, 0.0, j_hi):
            for rate in (r_hi, 0.75 * r_hi):
                plan = [(jerk, rate)] * brake_steps + [(j_hi, rate)] * (STEPS - brake_steps)
                assert not merges(s, plan)


def test_the_ceiling_reports_the_seeds_without_room_and_the_env_agrees():
    seeds = [1_800_000_000 + k for k in (77, 96, 149, 0, 1, 2)]  # the first three start 1.1-1.8 m from the end
    c = dense_start_ceiling(seeds, k=3, stop_and_go=0.0, drivers="mixed")
    assert c.no_room == [1_800_000_077, 1_800_000_096, 1_800_000_149]
    assert c.lost == sorted({*c.collided, *c.no_room})
    d = c.to_dict()
    assert d["no_room_share"] == pytest.approx(0.5) and d["lost_share"] == pytest.approx(len(c.lost) / 6)
    env = DenseMergeEnv(stop_and_go=0.0, drivers="mixed")
    try:
        for s in seeds:
            env.reset(seed=s)
            assert env_merge_room(env) == (s not in c.no_room)
    finally:
        env.close()


# --- the third: boxed in by the lane-0 queue (``densesumo.ceiling.queue_room``) --------------------------------

LENGTH, WIDTH = 4.0, 1.8


def queue_ahead(gap_m: float, offset_m: float = 0.0, ego_x: float = 500.0) -> Queue:
    """One car standing in lane 0, ``gap_m`` between the ego's front bumper (at ``ego_x``) and its rear."""
    x = np.array([ego_x + LENGTH + gap_m])
    y = np.array([ROAD.lane_center_y[0] + offset_m])
    q = Queue(x.copy(), y.copy(), y.copy())
    q.watch(x, y, LENGTH, ROAD.deadend_x)
    return q


def ego_at(x: float = 500.0, v: float = 0.5, offset_m: float = 0.0) -> EgoState:
    return EgoState(x, ROAD.lane_center_y[0] + offset_m, 0.0, v, 0.0, 0.0)


def queue(s: EgoState, q: Queue) -> float:
    return queue_room(s, q, ROAD, CFG, LENGTH, WIDTH, DT, STEPS)


def escapes(s: EgoState, q: Queue, controls) -> bool:
    """Whether the centre reaches the target lane with no step ending in contact with the standing cars."""
    for jerk, rate in controls:
        s = step_jerk(s, jerk, rate, DT, CFG)
        if circle_distance(s.x, s.y, s.psi, q.far_x, q.right_y, np.zeros(len(q.far_x))).min() <= 0.0:
            return False
        if ROAD.lane_of_y(s.y) == ROAD.target_lane:
            return True
        if road_failures(s.x, s.y, s.psi, 0, ROAD, HALF)[1]:
            return False
    return False


def test_an_ego_right_behind_a_standing_car_is_boxed_in_and_one_with_room_to_turn_out_is_not():
    rooms = [queue(ego_at(), queue_ahead(g)) for g in (0.2, 0.6, 1.2, 2.5, 6.0)]
    assert rooms == sorted(rooms)  # the wider the gap, the more room
    assert is_boxed(rooms[0]) and not is_boxed(rooms[-1])
    assert queue(ego_at(), queue_ahead(0.6, offset_m=-0.7)) > rooms[1]  # a car farther right leaves more room
    assert queue(ego_at(), Queue(np.empty(0), np.empty(0), np.empty(0))) == np.inf
    assert not is_boxed(None)  # braking collided: the ceiling's seed, not this one's
    assert boxed_seeds({7: rooms[-1], 5: rooms[0], 3: None, 2: rooms[0]}) == [2, 5]


def test_no_control_gets_out_where_the_queue_boxes_the_ego_in():
    """Where the room is below the margin, thousands of random control sequences and the family of plans
    that stop, turn the wheels and creep out all touch the standing car (the env checks at a step's end)."""
    s, q = ego_at(v=0.8), queue_ahead(0.5)
    assert is_boxed(queue(s, q))
    rng = np.random.default_rng(1)
    (j_lo, j_hi), (r_lo, r_hi) = CFG.jerk_mps3, CFG.steer_rate_radps
    for _ in range(1500):
        jerk = rng.uniform(j_lo, j_hi, 60)
        rate = np.where(rng.random(60) < 0.7, r_hi, rng.uniform(r_lo, r_hi, 60))
        assert not escapes(s, q, zip(jerk, rate, strict=True))
    for brake_steps in range(0, 20):
        for jerk in (j_lo, j_lo / 2, 0.5, j_hi):
            plan = [(j_lo, r_hi)] * brake_steps + [(jerk, r_hi)] * (60 - brake_steps)
            assert not escapes(s, q, plan)
    wide = queue_ahead(3.0)
    assert not is_boxed(queue(s, wide)) and escapes(s, wide, [(j_lo, r_hi)] * 8 + [(j_hi, r_hi)] * 52)


def test_the_way_past_on_the_right_counts_only_with_a_gap_ahead_to_cross():
    s = ego_at(offset_m=-0.6)
    closed = queue_ahead(0.3, offset_m=0.75)  # a car far left; nothing ahead of it but the lane end, far off
    assert closed.widest_gap_m > WIDTH
    left_only = queue_room(s, replace(closed, widest_gap_m=WIDTH - 0.1), ROAD, CFG, LENGTH, WIDTH, DT, STEPS)
    assert is_boxed(left_only) and not is_boxed(queue(s, closed))


def test_the_queue_keeps_each_cars_farthest_point_its_extreme_offsets_and_the_widest_gap():
    x, y = np.array([10.0, 16.0]), np.array([0.2, -0.1])
    q = Queue(x.copy(), y.copy(), y.copy())
    q.watch(x, y, LENGTH, 30.0)
    q.watch(np.array([12.0, np.nan]), np.array([-0.3, np.nan]), LENGTH, 30.0)
    assert q.far_x.tolist() == [12.0, 16.0] and q.right_y.tolist() == [-0.3, -0.1] and q.left_y.tolist() == [0.2, -0.1]
    assert q.widest_gap_m == pytest.approx(30.0 + 2.0 - 16.0 - 4.0)  # the front car to the lane end (x = 30)


def test_boxed_in_finds_the_seeds_no_policy_has_won():
    """Two validation seeds of E1 mixed whose ego waits ~0.2 m behind a queued car (no policy here won either:
    docs/results.md, "Boxed in") and two that policies win."""
    rooms = boxed_in([1_800_000_208, 1_800_000_269, 1_800_000_000, 1_800_000_001], k=2, stop_and_go=0.0,
                     drivers="mixed")
    assert [is_boxed(rooms[s]) for s in (1_800_000_208, 1_800_000_269, 1_800_000_000, 1_800_000_001)] == \
        [True, True, False, False]
    with pytest.raises(ValueError, match="keep it"):
        boxed_in([1_800_000_208], ego_lane_changes=True)


def creep_out(env, seed: int, brake_steps: int, jerk: float, rate: float) -> bool:
    """Brake while turning the wheels for ``brake_steps`` steps, then creep out at ``jerk``: whether the centre
    reaches the target lane before the episode ends (a collision, mostly)."""
    env.reset(seed=seed)
    for t in range(200):
        _, _, term, trunc, _ = env.step(env.controls_to_action((-4.0 if t < brake_steps else jerk, rate)))
        if env.state.ego_lane == env.road.target_lane and not term:
            return True
        if term or trunc:
            return False
    return False


def test_in_the_env_no_plan_that_turns_out_and_creeps_escapes_a_boxed_seed():
    """The seeds of the test above in the env itself, its traffic and all: plans that stop, turn the wheels and
    creep out get out from behind the queue of a seed with room (1800000270: 0.41 m) but of no boxed one."""
    env = DenseMergeEnv(stop_and_go=0.0, drivers="mixed", control="jerk")
    plans = [(b, j, r) for b in (0, 3, 6, 9, 12, 15) for j in (0.5, 2.0) for r in (0.4, 0.2)]
    try:
        assert any(creep_out(env, 1_800_000_270, *plan) for plan in plans)
        for seed in (1_800_000_208, 1_800_000_269):
            assert not any(creep_out(env, seed, *plan) for plan in plans)
    finally:
        env.close()


def test_the_lane0_queue_ahead_moves_the_same_whatever_the_ego_does():
    """What the boxed-in bound rests on: the lane-0 cars ahead of the ego neither see it nor leave their lane,
    so braking, creeping out at full lock and random driving leave their trajectories bit for bit the same."""
    env = DenseMergeEnv(stop_and_go=0.0, drivers="mixed", control="jerk")
    rng = np.random.default_rng(3)
    plans = {"brake": [(-4.0, 0.0)] * 200, "creep": [(-4.0, 0.4)] * 8 + [(2.0, 0.4)] * 192,
             "random": list(zip(rng.uniform(-4, 2, 200), rng.uniform(-0.4, 0.4, 200), strict=True))}
    tracks = {}
    try:
        for name, plan in plans.items():
            env.reset(seed=1_800_000_208)
            f = env.state
            ids = f.idx[(f.lane == 0) & (f.x > f.ego.x)]
            track = []
            for control in plan:
                _, _, term, trunc, _ = env.step(env.controls_to_action(control))
                f = env.state
                at = {int(i): j for j, i in enumerate(f.idx)}
                track.append([(f.x[at[int(i)]], f.y[at[int(i)]], f.lane[at[int(i)]]) for i in ids])
                if term or trunc:
                    break
            tracks[name] = np.array(track)
    finally:
        env.close()
    assert len(ids) > 0 and len(tracks["brake"]) == 200
    for name in ("creep", "random"):
        n = len(tracks[name])
        assert n >= 5 and np.array_equal(tracks[name], tracks["brake"][:n]), name
    assert (tracks["brake"][:, :, 2] == 0).all()  # they keep their lane
