"""MPC(s, c_f, c_m): optimiser, predictions, checked fraction, brake fallback, variants."""

import math
import types

import numpy as np
import pytest

from densesumo.baselines.mpc import (
    ALL_VARIANTS,
    MPCController,
    PaperMPCController,
    TrajectoryPlanner,
    knot_basis,
    parse_variant,
    point_mass_rollout,
    rollout,
)
from densesumo.config import EgoConfig
from densesumo.ego import EgoState, propagate
from densesumo.evaluation.policy import make_policy
from densesumo.net import load_geometry

ROAD = load_geometry(3)
Y0, Y1 = ROAD.lane_center_y[0], ROAD.lane_center_y[1]


def test_knot_basis_interpolates_the_knots():
    b = knot_basis(31, 0.2)
    knots = np.array([1.0, -2.0, 0.5, 3.0])
    vals = b @ knots
    assert vals[0] == pytest.approx(1.0) and vals[10] == pytest.approx(-2.0) and vals[20] == pytest.approx(0.5)
    assert vals[30] == pytest.approx(3.0)
    assert np.allclose(b.sum(axis=1), 1.0)  # constants stay constant


def test_batch_rollout_is_the_ego_model():
    rng = np.random.default_rng(0)
    acc, steer = rng.uniform(-4, 3.5, (2, 30)), rng.uniform(-0.6, 0.6, (2, 30))
    x, y, psi, v = rollout(1.0, 2.0, 0.1, 1.5, acc, steer, 0.2, 1.5, 1.5)
    for b in range(2):
        e = EgoState(1.0, 2.0, 0.1, 1.5, 0.0, 0.0)
        for k in range(30):
            e = propagate(e, acc[b, k], steer[b, k], 0.2, EgoConfig())
        assert (x[b, -1], y[b, -1], psi[b, -1], v[b, -1]) == pytest.approx((e.x, e.y, e.psi, e.v), abs=1e-9)


@pytest.mark.parametrize("start", [(0.0, -3.0, 0.0, 1.5), (0.0, -3.5, 0.08, 0.5), (0.0, -2.4, -0.1, 2.0)])
def test_optimiser_reaches_a_reachable_target(start):
    plan = TrajectoryPlanner().plan(start, (12.0, 0.0, 0.0, 0.0))
    assert plan.error < 0.1
    assert math.hypot(plan.x[-1] - 12.0, plan.y[-1]) < 0.1 and abs(plan.v[-1]) < 0.1
    assert np.all(plan.knots[:4] >= -4) and np.all(plan.knots[:4] <= 3.5) and np.all(np.abs(plan.knots[4:]) <= 0.6)


def frame(ego, xs, ys, vs):
    n = len(xs)
    return types.SimpleNamespace(ego=ego, x=np.array(xs, float), y=np.array(ys, float),
                                 psi=np.zeros(n), v=np.array(vs, float))


def test_static_and_constant_velocity_predictions_differ():
    f = frame(EgoState(100.0, Y0, 0.0, 1.0, 0.0, 0.0), [90.0], [Y1], [3.0])
    static = MPCController(ROAD, collision_model=1).predict_others(f, 10)
    moving = MPCController(ROAD, collision_model=2).predict_others(f, 10)
    assert np.allclose(static[0], 90.0)
    assert np.allclose(moving[0][:, 0], 90.0 + 3.0 * 0.2 * np.arange(1, 11))
    assert np.allclose(static[1], moving[1])


def test_checked_fraction_is_honoured():
    assert MPCController(ROAD, check_fraction=0.0).n_check == 1
    assert MPCController(ROAD, check_fraction=0.25).n_check == 8
    assert MPCController(ROAD, check_fraction=1.0).n_check == 30
    # a car that the plan only reaches late: seen with c_f = 1, not with c_f = 0.1
    ego = EgoState(100.0, Y0, 0.0, 2.0, 0.0, 0.0)
    xs = np.linspace(100.0, 112.0, 30)
    ys = np.linspace(Y0, Y1, 30)
    psis = np.zeros(30)
    f = frame(ego, [112.0], [Y1], [0.0])
    full, early = MPCController(ROAD, check_fraction=1.0), MPCController(ROAD, check_fraction=0.1)
    assert full.collides(f, xs[:full.n_check], ys[:full.n_check], psis[:full.n_check])
    assert not early.collides(f, xs[:early.n_check], ys[:early.n_check], psis[:early.n_check])


def test_brake_fallback_when_the_way_is_blocked():
    ego = EgoState(100.0, Y0 + 0.5, 0.0, 2.0, 0.0, 0.0)
    # a car sits where the plan goes, right beside and ahead in the target lane
    f = frame(ego, [104.0, 100.0], [Y1, Y1], [0.0, 0.0])
    c = MPCController(ROAD, s_lengths=1, check_fraction=1.0, collision_model=1)
    assert c.act(f) == (-4.0, 0.0) and c.last_blocked
    free = frame(ego, [160.0], [Y1], [0.0])
    a, d = c.act(free)
    assert not c.last_blocked and (a, d) == (pytest.approx(c.last_plan.knots[0]), pytest.approx(c.last_plan.knots[4]))


def test_deadend_counts_as_an_obstacle():
    ego = EgoState(ROAD.deadend_x - 4.0, Y0, 0.0, 3.0, 0.0, 0.0)
    xs = np.array([ROAD.deadend_x - 3.0, ROAD.deadend_x + 0.5])
    assert MPCController(ROAD).collides(frame(ego, [], [], []), xs, np.full(2, Y0), np.zeros(2))


def test_all_fifty_variants_parse():
    assert len(ALL_VARIANTS) == 50 and len(set(ALL_VARIANTS)) == 50
    assert parse_variant("mpc:3,0.5,2") == (3, 0.5, 2)
    with pytest.raises(ValueError, match="S ∈"):
        parse_variant("mpc:7,0.5,2")
    with pytest.raises(ValueError, match="expected mpc:S,CF,CM"):
        parse_variant("mpc:3")


def test_authors_point_mass_ego_moves_sideways_by_lateral_acceleration():
    # 2 s at 2 m/s with 0.5 m/s² "steering": the authors' baseline ego slides 1 m across, 4 m along
    x, y, psi, v = point_mass_rollout(0.0, 0.0, 0.0, 2.0, np.zeros((1, 10)), np.full((1, 10), 0.5), 0.2)
    assert x[0, -1] == pytest.approx(4.0) and y[0, -1] == pytest.approx(1.0)
    assert psi[0, -1] == pytest.approx(math.atan2(1.0, 2.0)) and v[0, -1] == pytest.approx(math.hypot(2.0, 1.0))
    # below 0.4 m/s along the road the heading is 0 (authors)
    _, _, psi, _ = point_mass_rollout(0.0, 0.0, 0.0, 0.2, np.zeros((1, 2)), np.full((1, 2), 0.5), 0.2)
    assert np.all(psi == 0.0)


def test_paper_mpc_ignores_the_deadend_and_reaches_its_goal():
    ego = EgoState(ROAD.deadend_x - 4.0, Y0, 0.0, 3.0, 0.0, 0.0)
    xs = np.array([ROAD.deadend_x - 3.0, ROAD.deadend_x + 0.5])
    assert not PaperMPCController(ROAD).collides(frame(ego, [], [], []), xs, np.full(2, Y0), np.zeros(2))
    plan = PaperMPCController(ROAD).planner.plan((0.0, Y0, 0.0, 1.5), (12.0, Y1, 0.0, 0.0))
    assert plan.error < 0.1
    assert np.all(np.abs(plan.knots[4:]) <= 0.6 + 1e-12)  # lateral acceleration within the steering bounds


def test_paper_mpc_steers_the_bicycle_towards_the_point_mass_heading():
    c = PaperMPCController(ROAD, s_lengths=3, check_fraction=0.25, collision_model=2)
    ego = EgoState(500.0, Y0, 0.0, 2.0, 0.0, 0.0)
    a, d = c.act(frame(ego, [], [], []))
    assert not c.last_blocked and d > 0.0  # the goal is to the left
    e = propagate(ego, a, d, 0.2, EgoConfig())
    assert e.psi == pytest.approx(c.last_plan.psi[1], abs=1e-6)
    assert make_policy("mpc-paper:3,0.5,2").name == "mpc-paper:3,0.5,2"
