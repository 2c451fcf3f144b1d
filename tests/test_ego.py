import math

import pytest

from densesumo.config import EgoConfig
from densesumo.ego import EgoState, propagate, step_direct, step_jerk

CFG = EgoConfig()
DT = 0.2


def state(**kw):
    base = dict(x=0.0, y=0.0, psi=0.0, v=5.0, a=0.0, delta=0.0)
    base.update(kw)
    return EgoState(**base)


def test_straight_line_with_constant_acceleration():
    s = state(psi=0.3, v=2.0)
    out = propagate(s, 1.0, 0.0, DT, CFG)
    dist = 2.0 * DT + 0.5 * DT * DT
    assert out.x == pytest.approx(dist * math.cos(0.3))
    assert out.y == pytest.approx(dist * math.sin(0.3))
    assert out.psi == pytest.approx(0.3) and out.v == pytest.approx(2.2)


def test_constant_steering_drives_a_circle_of_the_bicycle_radius():
    delta = 0.3
    beta = math.atan(0.5 * math.tan(delta))
    radius = CFG.l_rear_m / math.sin(beta)
    s = state(v=3.0, delta=delta)
    centre = (s.x - radius * math.sin(beta), s.y + radius * math.cos(beta))  # left of the velocity
    for _ in range(50):
        s = propagate(s, 0.0, delta, DT, CFG)
        assert math.hypot(s.x - centre[0], s.y - centre[1]) == pytest.approx(radius, abs=1e-9)
    # heading turned by arc length / R
    assert s.psi == pytest.approx(50 * 3.0 * DT / radius)


def test_full_circle_returns_to_start():
    delta = 0.5
    beta = math.atan(0.5 * math.tan(delta))
    radius = CFG.l_rear_m / math.sin(beta)
    v = 2 * math.pi * radius / (100 * DT)  # one lap in 100 steps
    s = state(v=v, delta=delta)
    for _ in range(100):
        s = propagate(s, 0.0, delta, DT, CFG)
    assert (s.x, s.y) == pytest.approx((0.0, 0.0), abs=1e-9)


def test_jerk_and_steer_rate_integrate_and_clip():
    s = state(a=3.4, delta=0.59)
    out = step_jerk(s, 2.0, 0.4, DT, CFG)
    assert out.a == pytest.approx(3.5)  # 3.4 + 0.4 clipped to 3.5
    assert out.delta == pytest.approx(0.6)
    out = step_jerk(state(), 10.0, -10.0, DT, CFG)  # commands themselves are clipped
    assert out.jerk == 2.0 and out.steer_rate == -0.4
    assert out.a == pytest.approx(0.4) and out.delta == pytest.approx(-0.08)
    out = step_jerk(state(a=-3.9), -4.0, 0.0, DT, CFG)
    assert out.a == -4.0


def test_no_reversing_and_stall_flag():
    s = state(v=0.5, a=-4.0)
    out = propagate(s, -4.0, 0.0, DT, CFG)
    assert out.v == 0.0
    assert out.x == pytest.approx(0.5 * 0.5 / 8.0)  # stops within the step
    assert out.stalled
    # standing still while braking stays stalled; accelerating is not
    assert propagate(out, -4.0, 0.0, DT, CFG).stalled
    assert not propagate(out, 1.0, 0.0, DT, CFG).stalled
    assert propagate(out, -4.0, 0.0, DT, CFG).x == out.x


def test_direct_control_clips_and_records_implied_jerk():
    out = step_direct(state(), 9.0, -1.0, DT, CFG)
    assert out.a == 3.5 and out.delta == -0.6
    assert out.jerk == pytest.approx(3.5 / DT)
