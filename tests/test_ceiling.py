"""The second way a seed is lost: no room to merge (``densesumo.ceiling.merge_room``)."""

import numpy as np
import pytest

from densesumo.ceiling import dense_start_ceiling, env_merge_room, merge_room
from densesumo.config import EgoConfig
from densesumo.ego import EgoState, step_jerk
from densesumo.env import DenseMergeEnv
from densesumo.episode import road_failures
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
