"""The safety shield (docs/benchmark.md, "Safety shield and fault attribution") on crafted scenes, its invariant, and
against SUMO traffic."""

import numpy as np
import pytest

from densesumo import safety
from densesumo.ego import EgoState, propagate_batch
from densesumo.geometry import circle_distance
from densesumo.net import load_geometry
from densesumo.safety import Neighbours, Shield

ROAD = load_geometry(3)
Y0, Y1 = ROAD.lane_center_y[0], ROAD.lane_center_y[1]
SHIELD = Shield(ROAD)


def nb(*cars, behind_for=None):
    """Neighbours from (x, y, v) triples, heading along the road."""
    a = np.array(cars, dtype=float).reshape(-1, 3)
    return Neighbours(a[:, 0], a[:, 1], np.zeros(len(a)), a[:, 2], ROAD.lane_of_y(a[:, 1]),
                      np.zeros(len(a)) if behind_for is None else np.asarray(behind_for, float))


def full_throttle_at_a_stopped_leader(shield: Shield) -> None:
    """A "full throttle" policy behind ``shield``, 12 m behind a stopped car at 5 m/s: refused at once, and over
    60 steps it never touches the car and stays on the road."""
    ego = EgoState(500.0, Y0, 0.0, 5.0, 0.0, 0.0)
    cars = nb((512.0, Y0, 0.0))
    assert not shield.admissible(ego, np.array([[3.5, 0.0]]), "direct", cars)[0]
    for _ in range(60):
        u, _ = shield.filter(ego, np.array([3.5, 0.0]), "direct", cars)
        x, y, psi, v = propagate_batch(*(np.array([q]) for q in (ego.x, ego.y, ego.psi, ego.v, u[0], u[1])), 0.2,
                                       shield.ego)
        ego = EgoState(float(x[0]), float(y[0]), float(psi[0]), float(v[0]), float(u[0]), float(u[1]))
        assert circle_distance(ego.x, ego.y, ego.psi, cars.x, cars.y, cars.psi)[0] > 0.0
        assert Y0 - 1.5 <= ego.y <= ROAD.lane_center_y[-1] + 1.5


def test_a_stopped_leader_ahead_is_never_hit():
    full_throttle_at_a_stopped_leader(SHIELD)


def test_a_cut_in_just_ahead_of_a_fast_car_is_blocked():
    # the ego at 2 m/s turning in (0.3 rad), its body at the line; a target-lane car at 5 m/s 1 m behind
    ego = EgoState(500.0, Y0 + 0.6, 0.3, 2.0, 0.0, 0.3)
    cars = nb((500.0 - 2.0 * np.cos(0.3) - 1.0 - 2.0, Y1, 5.0))
    assert not SHIELD.admissible(ego, np.array([[0.0, 0.4]]), "jerk", cars)[0]
    u, changed = SHIELD.filter(ego, np.array([0.0, 0.4]), "jerk", cars)
    assert changed and u[1] < 0.0 and u[0] < 0.0  # it brakes and steers back out
    # the same turn with the target lane free is left alone
    assert SHIELD.filter(ego, np.array([0.0, 0.4]), "jerk", nb((440.0, Y1, 5.0))) == (pytest.approx([0.0, 0.4]),
                                                                                        False)


def test_probing_into_the_target_lane_is_allowed_while_the_follower_yields():
    # nose 0.3 m over the line, nearly still, whatever the follower does: the ego stops before it can be touched
    # (a car that then turns its nose into the stopped ego is at fault)
    probe = EgoState(500.0, Y1 - 1.5 + 0.3 - 0.9, 0.0, 0.3, 0.0, 0.0)
    for follower in ((490.0, Y1, 1.0), (493.0, Y1, 6.0)):
        for control in ([0.0, 0.0], [-1.0, 0.1]):
            assert SHIELD.admissible(probe, np.array([control]), "jerk", nb(follower, (506.0, Y1, 1.0)))[0]
    # 0.8 m in: allowed while the follower is slow (it yields), not in front of a fast one
    deep = EgoState(500.0, Y1 - 1.5 + 0.8 - 0.9, 0.0, 0.3, 0.0, 0.0)
    assert SHIELD.admissible(deep, np.array([[0.0, 0.0]]), "jerk", nb((490.0, Y1, 1.0)))[0]
    assert not SHIELD.admissible(deep, np.array([[0.0, 0.0]]), "jerk", nb((493.0, Y1, 6.0)))[0]


def test_a_slow_car_may_swing_its_end_into_the_ego():
    """A car crawling just above 0.4 m/s points along its lateral velocity: 0.6 m off its lane centre, it may
    turn 0.5 rad and more and swing its rear 0.5 m and more across (validation seed 1800000098's collision): the
    shield's worst case covers it."""
    car = nb((503.5, Y1 - 0.6, 0.3))
    m = SHIELD.neighbour_motion(500.0, Y0, 0.0, car)
    assert m.psi_hi[0].max() > 0.45
    _, cy, _, sy = m.circle_boxes(SHIELD.offset)
    assert (cy - sy)[0, :, 0].min() < Y1 - 0.6 - 0.45  # its rear circle reaches 0.45 m further down
    # the ego nosing 0.2 m towards the line beside it: refused now, allowed had the car stayed straight
    ego = EgoState(500.0, Y0 + 0.6, 0.0, 0.5, 0.0, 0.0)
    assert not SHIELD.admissible(ego, np.array([[0.0, 0.0]]), "jerk", car)[0]
    assert SHIELD.admissible(ego, np.array([[0.0, 0.0]]), "jerk", nb((503.5, Y1, 0.0)))[0]


def test_a_leader_tailgating_its_own_may_stop_at_the_emergency_deceleration():
    """At the dense start a leader 0.5 m behind its own stops within a step (validation seed 1800000088): the
    ego 0.5 m behind it must brake at once, which it need not behind a leader with room ahead."""
    ego = EgoState(500.0, Y0, 0.0, 1.3, 0.0, 0.0)
    soft = np.array([[-1.0, 0.0]])
    roomy = nb((504.5, Y0, 1.3))
    tight = Neighbours(*(getattr(roomy, f) for f in Neighbours.FIELDS[:-1]), np.array([0.5]))
    assert SHIELD.admissible(ego, soft, "jerk", roomy)[0]
    assert not SHIELD.admissible(ego, soft, "jerk", tight)[0]
    gaps = safety.gaps_ahead(np.array([10.0, 0.0, 5.0, 3.0]), np.array([0, 0, 0, 1]), 4.0)
    np.testing.assert_allclose(gaps, [np.inf, 1.0, 1.0, np.inf])


def test_when_nothing_is_admissible_it_brakes_with_the_steering_that_keeps_clear():
    """Evaluation seed 2000000113: the ego 0.6 m above the lane centre, heading 0.08 rad up, 0.85 m behind a
    leader that tailgates its own and stops within the step. Nothing is admissible; the fallback's turn back to
    the lane centre runs the ego's corner into the leader, braking while steering up stops it clear of it."""
    def closest(steer_in_emergency: bool) -> float:
        shield = Shield(ROAD, cfg=safety.ShieldConfig(steer_in_emergency=steer_in_emergency))
        ego = EgoState(500.0, Y0 + 0.6, 0.077, 1.95, 0.0, 0.0)
        lx, lv, closest = 504.85, 1.72, np.inf
        for step in range(15):
            cars = Neighbours(np.array([lx]), np.array([Y0]), np.zeros(1), np.array([lv]), np.zeros(1, int),
                              np.zeros(1), np.array([0.5]))
            if step == 0:
                assert not shield.admissible(ego, shield.grid("jerk"), "jerk", cars).any()
            u, _ = shield.filter(ego, np.array([2.0, 0.0]), "jerk", cars)
            a = float(np.clip(ego.a + u[0] * shield.dt, *shield.ego.accel_mps2))
            d = float(np.clip(ego.delta + u[1] * shield.dt, *shield.ego.steer_rad))
            x, y, psi, v = propagate_batch(*(np.array([q]) for q in (ego.x, ego.y, ego.psi, ego.v, a, d)),
                                           shield.dt, shield.ego)
            ego = EgoState(float(x[0]), float(y[0]), float(psi[0]), float(v[0]), a, d)
            lx, lv = lx + 0.5 * lv * shield.dt, 0.0  # the leader stops at once
            closest = min(closest, circle_distance(ego.x, ego.y, ego.psi, np.array([lx]), np.array([Y0]),
                                                   np.zeros(1))[0])
        assert ego.v == 0.0
        return closest

    assert closest(True) > 0.1
    assert closest(False) <= 0.0  # the first shield's fallback touches it


def test_the_emergency_plans_steer_only_where_that_gains_clearance():
    # nobody near: every plan is as clear as the others, and the fallback is taken
    ego = EgoState(500.0, Y0 + 0.3, 0.05, 3.0, 0.0, 0.0)
    assert np.array_equal(SHIELD.emergency_control(ego, "jerk", nb()), SHIELD.fallback_control(ego, "jerk"))
    controls, (ex, ey, ep) = SHIELD.emergency_plans(ego, "jerk")
    assert controls.shape == (1 + len(SHIELD.cfg.steer_rates), 2) and ex.shape == (len(controls), 26)
    # every plan brakes as hard as the limits allow: the ego stands still within the horizon
    assert np.all(np.diff(ex, axis=1)[:, -3:] < 1e-9)


def test_the_deadend_is_an_obstacle():
    ego = EgoState(ROAD.deadend_x - 8.0, Y0, 0.0, 4.0, 0.0, 0.0)
    assert not SHIELD.admissible(ego, np.array([[2.0, 0.0]]), "direct", nb())[0]
    assert SHIELD.admissible(ego, np.array([[-4.0, 0.0]]), "direct", nb())[0]


def advance(cars: Neighbours, ego: EgoState, shield: Shield) -> Neighbours:
    """One step of the worst case itself: the neighbours move as the shield assumed."""
    m = shield.neighbour_motion(ego.x, ego.y, ego.psi, cars)
    lo, hi = shield.overlapped_lanes(ego.y, ego.psi)
    behind = (cars.lane >= lo) & (cars.lane <= hi) & (cars.x <= ego.x)
    t1 = shield.dt
    v1 = np.where((cars.lane >= lo) & (cars.lane <= hi) & (cars.x > ego.x),
                  np.maximum(cars.v - shield.cfg.leader_decel_mps2 * t1, 0.0),
                  np.where(behind, np.where(cars.behind_for_s >= shield.cfg.reaction_s,
                                            np.maximum(cars.v - shield.cfg.follower_decel_mps2 * t1, 0.0), cars.v),
                           cars.v))
    return Neighbours(m.x[:, 0], m.y[:, 0], m.psi[:, 0], v1, cars.lane,
                      np.where(behind, cars.behind_for_s + t1, 0.0))


def admitted_transitions(shield: Shield, trials: int):
    """Whether the fallback is still admissible after each admitted random action from random admissible states,
    the neighbours having moved as the worst case along the road has them."""
    rng = np.random.default_rng(0)
    for _ in range(trials):
        ego = EgoState(500.0, rng.uniform(Y0 - 0.5, Y1 + 0.5), rng.uniform(-0.3, 0.3), rng.uniform(0, 6),
                       rng.uniform(-2, 2), rng.uniform(-0.3, 0.3))
        m = rng.integers(1, 7)
        cars = Neighbours(500.0 + rng.uniform(-25, 25, m), rng.choice([Y0, Y1, ROAD.lane_center_y[2]], m),
                          np.zeros(m), rng.uniform(0, 6, m), np.zeros(m, dtype=int), np.zeros(m))
        cars.lane = ROAD.lane_of_y(cars.y)
        if not shield.admissible(ego, shield.fallback_control(ego, "jerk")[None], "jerk", cars)[0]:
            continue  # not an admissible state
        action = rng.uniform([-4, -0.4], [2, 0.4])
        if not shield.admissible(ego, action[None], "jerk", cars)[0]:
            continue
        x, y, psi, v, a, d = (q[0] for q in shield.first_step(ego, action[None], "jerk"))
        nxt = EgoState(float(x), float(y), float(psi), float(v), float(a), float(d))
        cars2 = advance(cars, nxt, shield)
        yield bool(shield.admissible(nxt, shield.fallback_control(nxt, "jerk")[None], "jerk", cars2)[0])


def test_an_admitted_action_keeps_the_fallback_admissible():
    # exactly, with the neighbours' lateral motion at the worst-case speeds along the road only
    from densesumo.safety import ShieldConfig

    kept = list(admitted_transitions(Shield(ROAD, cfg=ShieldConfig(every_speed=False)), 400))
    assert len(kept) >= 100 and all(kept)
    # over every speed profile (the default), whose set is not closed from one step to the next: nearly always
    kept = list(admitted_transitions(SHIELD, 1500))
    assert len(kept) >= 1000 and sum(kept) >= 0.995 * len(kept)


@pytest.mark.slow
def test_the_shield_never_turns_a_success_into_a_collision():
    from densesumo.env import DenseMergeEnv
    from densesumo.evaluation.policy import make_policy

    def outcomes(spec):
        env, pol, out = DenseMergeEnv(drivers="mixed"), make_policy(spec), []
        try:
            for seed in range(2_000_000_000, 2_000_000_020):
                obs, _ = env.reset(seed=seed)
                pol.reset(seed)
                while True:
                    obs, _, term, trunc, info = env.step(pol.act(obs, env))
                    if term or trunc:
                        out.append(info)
                        break
        finally:
            env.close()
        return out

    plain = outcomes("ppo:models/paper-e1/model.zip")
    shielded = outcomes("shield:ppo:models/paper-e1/model.zip")
    for a, b in zip(plain, shielded, strict=True):
        if a["outcome"] == "success":
            assert b["outcome"] != "collision", a["episode_seed"]
    assert sum(b["ego_at_fault"] is True for b in shielded) <= sum(a["ego_at_fault"] is True for a in plain)


def test_shield_at_d_assumes_a_harder_braking_leader():
    from densesumo.env import DenseMergeEnv
    from densesumo.errors import UserError
    from densesumo.evaluation.policy import make_policy

    p = make_policy("shield@9:random")
    assert p.name == "shield@9:random" and make_policy("shield:random").name == "shield:random"
    env = DenseMergeEnv(n_vehicles=20)
    try:
        obs, _ = env.reset(seed=1)
        p.reset(1)
        p.act(obs, env)
        assert p._filter.shield.cfg.leader_decel_mps2 == 9.0
    finally:
        env.close()
    for bad in ("shield@x:random", "shield@0:random", "shield@9", "shield@25:random"):
        with pytest.raises(UserError, match="shield@D:SPEC"):
            make_policy(bad)


def test_neighbours_move_as_sumo_steps_them():
    """The worst case steps the others as SUMO does (ballistic: the mean of the old and new speed × dt), so a
    braking leader covers what it really covers, and moves them across the road by the drivers layer's
    lateral PD; both checked against the traffic of a real episode."""
    from densesumo.env import DenseMergeEnv

    env = DenseMergeEnv(n_vehicles=30, control="direct")
    try:
        env.reset(seed=3)
        prev = env.snapshot().vehicles
        checked, last = 0, None
        for _ in range(15):
            env.step(np.array([-1.0, 0.0], dtype=np.float32))
            now = env.snapshot().vehicles
            common, i, j = np.intersect1d(prev.id, now.id, return_indices=True)
            # along the road (SUMO's part; the drivers layer adds only lateral motion)
            np.testing.assert_allclose(now.x[j] - prev.x[i], (prev.speed[i] + now.speed[j]) / 2 * 0.2, atol=1e-6)
            checked += int(np.sum(now.speed[j] < prev.speed[i] - 0.05))  # braking cars among them
            prev = now
            # across: the next lateral position lies in the spread the shield predicts for it
            f = env.state
            if last is not None:
                common, i, j = np.intersect1d(last.idx, f.idx, return_indices=True)
                cars = Neighbours(last.x[i], last.y[i], last.psi[i], last.v[i], last.lane[i], np.zeros(len(i)))
                m = SHIELD.lateral_motion(cars, np.repeat(f.v[j][:, None], 26, axis=1))
                assert np.all(np.abs(f.y[j] - m.y[:, 0]) <= m.spread[:, 0] + 1e-9)
                assert np.all((m.psi_lo[:, 0] - 1e-12 <= f.psi[j]) & (f.psi[j] <= m.psi_hi[:, 0] + 1e-12))
                assert m.spread[:, 0].max() > 0.0
            last = f
        assert checked > 0
    finally:
        env.close()
    # and the shield's leader: braking at 2.5 m/s² from 1 m/s, ballistic steps of 0.2 s (it stops in the
    # second step, covering half its speed × dt there)
    cars = nb((510.0, Y0, 1.0))
    ox, _ = SHIELD.neighbour_paths(500.0, Y0, 0.0, cars)
    np.testing.assert_allclose(ox[0, :4] - 510.0, np.cumsum([0.75, 0.25, 0.0, 0.0]) * 0.2)


def test_the_worst_case_covers_where_the_cars_of_a_dense_start_go_across_the_road():
    """Over the first 6 s of real dense starts, each car's circles 1–7 steps later lie in the boxes the shield
    predicted for them (a few mm aside), and its heading in the predicted range but for a few tenths of a
    percent of cases, by at most ~0.1 rad (after its PD reverses: not bounded by the four speed profiles)."""
    from densesumo.env import DenseMergeEnv
    from densesumo.safety import ShieldFilter

    env = DenseMergeEnv(n_vehicles=60, control="direct")
    cases = heading_out = circle_out = 0
    worst_heading = worst_circle = 0.0
    try:
        for seed in (0, 1):
            env.reset(seed=seed)
            shield = ShieldFilter.for_env(env).shield
            frames = [env.state]
            for _ in range(30):
                env.step(np.array([-1.0, 0.0], dtype=np.float32))
                frames.append(env.state)
            k3 = np.array([-shield.offset, 0.0, shield.offset])
            for t0 in range(0, 23, 2):
                f = frames[t0]
                cars = Neighbours(f.x, f.y, f.psi, f.v, f.lane, np.zeros(len(f.x)),
                                  safety.gaps_ahead(f.x, f.lane, shield.length_m))
                m = shield.neighbour_motion(f.ego.x, f.ego.y, f.ego.psi, cars)
                _, cy, _, sy = m.circle_boxes(shield.offset)
                for k in range(1, 8):
                    g = frames[t0 + k]
                    _, i, j = np.intersect1d(f.idx, g.idx, return_indices=True)
                    excess = np.maximum(m.psi_lo[i, k - 1] - g.psi[j], g.psi[j] - m.psi_hi[i, k - 1])
                    cases += len(j)
                    heading_out += int(np.sum(excess > 1e-9))
                    worst_heading = max(worst_heading, float(excess.max()))
                    ay = g.y[j][:, None] + k3 * np.sin(g.psi[j])[:, None]
                    beyond = np.abs(ay - cy[i, k - 1]) - sy[i, k - 1]
                    circle_out += int(np.sum(beyond > 1e-9))
                    worst_circle = max(worst_circle, float(beyond.max()))
    finally:
        env.close()
    assert cases > 5000
    assert heading_out <= 0.01 * cases and worst_heading < 0.2
    assert circle_out <= 0.001 * 3 * cases and worst_circle < 0.05


AHEAD = Shield(ROAD, cfg=safety.ShieldConfig(ahead_only=True, every_speed=False))


def test_the_ahead_only_shield_keeps_off_the_leaders_and_leaves_the_followers_alone():
    """``shield-ahead:`` still never hits a stopped leader, but a cut-in in front of a fast follower — which the
    full shield blocks — is not its concern, nor a slow car ahead that might swing across."""
    full_throttle_at_a_stopped_leader(AHEAD)
    cut_in = EgoState(500.0, Y0 + 0.6, 0.3, 2.0, 0.0, 0.3)
    follower = nb((500.0 - 2.0 * np.cos(0.3) - 1.0 - 2.0, Y1, 5.0))
    assert not SHIELD.admissible(cut_in, np.array([[0.0, 0.4]]), "jerk", follower)[0]
    assert AHEAD.admissible(cut_in, np.array([[0.0, 0.4]]), "jerk", follower)[0]
    nosing = EgoState(500.0, Y0 + 0.6, 0.0, 0.5, 0.0, 0.0)
    slow = nb((503.5, Y1 - 0.6, 0.3))
    assert not SHIELD.admissible(nosing, np.array([[0.0, 0.0]]), "jerk", slow)[0]
    assert AHEAD.admissible(nosing, np.array([[0.0, 0.0]]), "jerk", slow)[0]


def test_shield_ahead_is_a_policy_spec():
    from densesumo.env import DenseMergeEnv
    from densesumo.evaluation.policy import make_policy

    p = make_policy("shield-ahead:random")
    assert p.name == "shield-ahead:random"
    env = DenseMergeEnv(n_vehicles=20)
    try:
        obs, _ = env.reset(seed=1)
        p.reset(1)
        p.act(obs, env)
        cfg = p._filter.shield.cfg
        assert cfg.ahead_only and not cfg.every_speed and cfg.leader_decel_mps2 == 2.5
    finally:
        env.close()
