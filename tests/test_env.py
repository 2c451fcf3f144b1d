"""DenseMerge-v0: API, seeding, observation meaning, reward terms, outcomes, rendering."""

import dataclasses
import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import densesumo
from densesumo.baselines.scripted import GapSeeker
from densesumo.config import FIXED_FIELDS, EgoConfig, ObservationConfig, RewardConfig, ScenarioConfig, WorldModel
from densesumo.ego import EgoState
from densesumo.env import DenseMergeEnv
from densesumo.fault import COLLISION_CLASSES
from densesumo.net import load_geometry
from densesumo.observation import ObservationBuilder
from densesumo.reward import potential, step_reward
from densesumo.scenario import sample_episode
from densesumo.world import Frame


@pytest.fixture
def env():
    e = gym.make(densesumo.ENV_ID)
    yield e
    e.close()


def test_make_with_paper_arguments():
    e = gym.make(densesumo.ENV_ID, lanes=2, n_vehicles=30, drivers="aggressive", stop_and_go=0.5,
                 gap_min=2.0, control="jerk", render_mode=None, timeout_s=20.0)
    u = e.unwrapped
    assert (u.scenario.lanes, u.scenario.n_vehicles, u.scenario.gap_min_m, u.scenario.timeout_s) == (2, 30, 2.0, 20.0)
    assert e.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    assert e.observation_space["grid"].shape == (4, 3, 101) and e.observation_space["ego"].shape == (9,)
    e.close()
    with pytest.raises(TypeError, match="unknown scenario argument 'n_cars'"):
        DenseMergeEnv(n_cars=3)
    with pytest.raises(ValueError, match="n_vehicles=0"):
        DenseMergeEnv(n_vehicles=0)
    with pytest.raises(ValueError, match="control"):
        DenseMergeEnv(control="torque")


def test_action_mapping_is_linear_onto_the_bounds():
    e = DenseMergeEnv()
    assert e.action_to_controls([-1.0, -1.0]) == pytest.approx((-4.0, -0.4))
    assert e.action_to_controls(np.array([1, 1], dtype=np.float32)) == pytest.approx((2.0, 0.4))
    assert e.action_to_controls([0.0, 0.0]) == pytest.approx((-1.0, 0.0))
    with pytest.raises(ValueError, match="finite"):
        e.action_to_controls([np.nan, 0.0])
    # not silently reinterpreted: ints, bools, complex numbers, other shapes
    for bad in ([0, 0], np.array([True, False]), np.array([1j, 0.0]), np.zeros((2, 1)), np.zeros(3), 0.5):
        with pytest.raises(ValueError, match="float array of shape"):
            e.action_to_controls(bad)
    d = DenseMergeEnv(control="direct")
    assert list(d.action_space.low) == pytest.approx([-4.0, -0.6])
    assert list(d.action_space.high) == pytest.approx([3.5, 0.6])


def test_passes_gymnasium_and_sb3_env_checkers(env):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    # the render check makes a second env (with render_mode="rgb_array") and resets it while the first one's
    # SUMO runs: it gets its own SUMO over TraCI (densesumo.sim)
    env.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []
    # SB3's checker takes any 3-D Box for an image. The grid is float32 on purpose (a uint8 grid would
    # be rescaled by SB3 as pixels) and BetaPolicy has its own extractor: these four are expected.
    expected = ("observation grid is an image but its `dtype` is (float32)",
                "observation space grid is an image but the upper and lower bounds",
                "Treating image space as channels-last",
                "minimal resolution for an image is 36x36")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env.unwrapped)
    for w in caught:
        assert any(e in str(w.message) for e in expected), str(w.message)


def rollout(e, seed, actions):
    obs, info = e.reset(seed=seed)
    out = [(obs, None, info)]
    for a in actions:
        obs, r, term, trunc, info = e.step(a)
        out.append((obs, r, info))
        if term or trunc:
            break
    return out


def same(a, b):
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        assert np.array_equal(oa["grid"], ob["grid"]) and np.array_equal(oa["ego"], ob["ego"])
        assert ra == rb
        assert ia.keys() == ib.keys()
        for k in ia:
            assert ia[k] == ib[k] or (isinstance(ia[k], float) and math.isnan(ia[k]) and math.isnan(ib[k]))


def test_seeded_reset_replays_exactly(env):
    actions = np.random.default_rng(0).uniform(-1, 1, (120, 2)).astype(np.float32)
    a = rollout(env, 42, actions)
    b = rollout(env, 42, actions)
    same(a, b)
    c = rollout(env, 43, actions)
    assert not np.array_equal(a[0][0]["grid"], c[0][0]["grid"])


def test_unseeded_reset_continues_the_env_rng():
    seqs = []
    for _ in range(2):
        e = DenseMergeEnv()
        e.reset(seed=5)
        seqs.append([e.reset()[1]["episode_seed"] for _ in range(3)])
        e.close()
    assert seqs[0] == seqs[1]
    assert len(set(seqs[0])) == 3 and 5 not in seqs[0]


# --- observation meaning, on crafted frames (no SUMO) --------------------------------------------
ROAD = load_geometry(3)
OBS = ObservationBuilder(ROAD, ScenarioConfig(), EgoConfig())


def frame(ego, xs=(), ys=(), vs=(), psis=()):
    xs, ys = np.array(xs, float), np.array(ys, float)
    n = len(xs)
    return Frame(step=0, time_s=0.0, ego=ego, ego_lane=int(ROAD.lane_of_y(ego.y)), idx=np.arange(n),
                 x=xs, y=ys, psi=np.array(psis, float) if len(psis) else np.zeros(n),
                 v=np.array(vs, float) if len(vs) else np.zeros(n), lane=ROAD.lane_of_y(ys),
                 yielding=np.zeros(n, bool), min_distance_m=5.0, collision=False, deadend=False,
                 offroad=False, outcome=None)


def test_vehicle_fills_its_cells_with_its_values():
    y0, y1 = ROAD.lane_center_y[0], ROAD.lane_center_y[1]
    ego = EgoState(x=500.0, y=y0 + 0.3, psi=0.0, v=2.0, a=0.0, delta=0.0)
    # a car in the lane to the left, 10 m ahead, 1 m/s faster, heading 0.1 rad
    g = OBS.grid(frame(ego, [510.0], [y1], [3.0], [0.1]))
    left = g[:, 0]
    covered = np.flatnonzero(left[0])
    hx = 2.0 * math.cos(0.1) + 0.9 * math.sin(0.1)
    assert list(covered) == [j for j in range(101) if abs((j - 50) - 10.0) <= hx]
    assert np.allclose(left[1, covered], 1.0 / 5.0)
    assert np.allclose(left[2, covered], (y1 - ego.y) / 3.0)
    assert np.allclose(left[3, covered], 0.1 / math.pi)
    # the ego itself in the current column, the right column is off the road (a wall)
    assert list(np.flatnonzero(g[0, 1])) == [48, 49, 50, 51, 52]
    assert g[0, 2].all() and not g[1:, 2].any()
    # nothing else anywhere
    assert g[0, 0].sum() == len(covered) and not g[1:, 1].any()


def test_deadend_is_a_wall_at_the_lane_end():
    y0 = ROAD.lane_center_y[0]
    ego = EgoState(x=ROAD.deadend_x - 12.0, y=y0, psi=0.0, v=1.0, a=0.0, delta=0.0)
    g = OBS.grid(frame(ego))
    cur = g[0, 1]
    end_cell = 50 + 12
    assert cur[end_cell + 1:].all() and not cur[53:end_cell + 1].any()
    assert not g[1:, 1, end_cell + 1:].any()  # walls carry occupancy only
    assert not g[0, 0].any()  # lane 1 goes on past the drop
    vec = OBS.ego_vector(frame(ego))
    assert vec[0] == pytest.approx((12.0 - 2.0) / 50.0) and vec[1] == 0.0
    assert vec[2] == pytest.approx((y0 - ROAD.lane_center_y[1]) / 3.0)


FRACTION = ObservationBuilder(ROAD, ScenarioConfig(), EgoConfig(), ObservationConfig(occupancy="fraction"))


@pytest.mark.parametrize("gap", [0.1, 0.3, 0.45, 0.8, 1.2])
def test_fractional_grid_tells_the_gap_to_a_car_queued_ahead(gap):
    # the creep of issue 24's at-fault collisions: a standing car less than a metre ahead, which the paper's
    # one-metre cells show the same for every gap below 1 m, and the fractional grid by how much the cells hold
    y0 = ROAD.lane_center_y[0]
    ego = EgoState(x=900.0, y=y0, psi=0.0, v=0.0, a=0.0, delta=0.0)
    scene = frame(ego, [900.0 + 4.0 + gap], [y0], [0.0])
    binary, g = OBS.grid(scene), FRACTION.grid(scene)
    rear = 2.0 + gap  # the car's rear, metres ahead of the ego's centre; the ego's front at 2.0
    # the paper's grid: the ego's cells, then the car's from the first centre it covers (3 m for every gap < 1 m)
    assert list(np.flatnonzero(binary[0, 1, 50:60])) == [0, 1, 2] + [j for j in range(3, 10) if rear <= j <= rear + 4]
    expected = [min(max(min(2.0, j + 0.5) - max(-2.0, j - 0.5), 0.0) + max(min(j + 0.5, rear + 4.0)
                                                                           - max(j - 0.5, rear), 0.0), 1.0)
                for j in range(-3, 10)]
    assert np.allclose(g[0, 1, 47:60], expected, atol=1e-6)
    covered = np.flatnonzero(g[0, 1, 53:60]) + 53  # the car's cells: all its values, partly covered ones too
    assert np.allclose(g[1, 1, covered], 0.0) and np.allclose(g[2, 1, covered], 0.0)
    assert g[0, 1, 52] == pytest.approx(min(0.5 + max(2.5 - rear, 0.0), 1.0))
    # a smaller gap, a fuller cell between the bodies: the gap can be read back from the grid
    free = (1.0 - g[0, 1, 52]) + (1.0 - g[0, 1, 53])
    assert free == pytest.approx(gap, abs=1e-6)


def test_fractional_grid_keeps_walls_and_the_paper_cells_inside_bodies():
    y0, y1 = ROAD.lane_center_y[0], ROAD.lane_center_y[1]
    ego = EgoState(x=ROAD.deadend_x - 12.0, y=y0 + 0.3, psi=0.0, v=2.0, a=0.0, delta=0.0)
    scene = frame(ego, [ROAD.deadend_x - 2.0], [y1], [3.0], [0.1])
    binary, g = OBS.grid(scene), FRACTION.grid(scene)
    inside = binary[0] == 1.0
    assert np.array_equal(g[0][inside] >= 0.5, np.ones(inside.sum(), bool))  # a covered centre: at least half
    assert (g[0][~inside] < 0.5).all()  # an uncovered centre: less than half
    assert g[0, 2].all() and g[0, 1, 63:].all()  # the road's side and the dead end: walls, as the paper's
    assert np.array_equal(binary[1:][:, inside], g[1:][:, inside])  # the car's values where the paper has them


def test_occupancy_is_validated():
    with pytest.raises(ValueError, match="occupancy='half'"):
        ObservationConfig(occupancy="half")
    with pytest.raises(ValueError, match="occupancy"):
        DenseMergeEnv(occupancy="half")


def test_relative_heading_wraps_to_plus_minus_pi():
    y1 = ROAD.lane_center_y[1]
    ego = EgoState(x=500.0, y=y1, psi=0.05, v=2.0, a=0.0, delta=0.0)
    g = OBS.grid(frame(ego, [490.0], [y1], [2.0], [0.04]))
    vals = g[3, 1][g[0, 1] > 0]
    assert vals.min() == pytest.approx(-0.01 / math.pi, abs=1e-6)  # small negative stays small


def test_reward_terms_match_hand_computation():
    cfg = RewardConfig()
    phi0 = potential(v=2.0, t_m=-3.0, phi_rad=0.05, in_lane=False, d=0.5, cfg=cfg)
    assert phi0 == pytest.approx(-2.5 * 3 - 10 * 3 - (1 - 0.5))
    phi1 = potential(v=3.0, t_m=-0.4, phi_rad=0.1, in_lane=True, d=0.2, cfg=cfg)
    assert phi1 == pytest.approx(-2.5 * 2 - 10 * 0.4 - 0.1 + 1.2)
    r, terms = step_reward(phi1, phi0, jerk=-2.0, steer_rate=0.3, stalled=True, outcome=None, cfg=cfg)
    assert r == pytest.approx((phi1 - phi0) - 0.002 - 0.003 - 2.0)
    assert terms["shaping"] == pytest.approx(phi1 - phi0) and terms["stall_penalty"] == -2.0
    r, _ = step_reward(phi1, phi0, 0.0, 0.0, False, "success", cfg)
    assert r == 100.0
    r, _ = step_reward(phi1, phi0, 0.0, 0.0, False, "timeout", cfg)
    assert r == -100.0
    assert step_reward(phi1, phi0, 0.0, 0.0, False, "collision", cfg)[0] == -100.0  # the authors: all alike
    costly = RewardConfig(collision_penalty=200.0)
    assert step_reward(phi1, phi0, 0.0, 0.0, False, "collision", costly)[0] == -200.0
    assert step_reward(phi1, phi0, 0.0, 0.0, False, "deadend", costly)[0] == -100.0
    r, terms = step_reward(phi1, phi0, 0.0, 0.0, False, None, RewardConfig(form="per_step"))
    assert r == pytest.approx(phi1)


def test_reward_terms_in_info_sum_to_reward(env):
    env.reset(seed=1)
    for _ in range(20):
        _, r, term, trunc, info = env.step(env.action_space.sample())
        t = info["reward_terms"]
        if info["outcome"] is None:
            assert r == pytest.approx(t["shaping"] + t["jerk_cost"] + t["steer_rate_cost"] + t["stall_penalty"]
                                      + t["shield_penalty"] + t["courtesy_cost"])
            assert t["shield_penalty"] == 0.0 and t["courtesy_cost"] == 0.0  # off unless asked for
        if term or trunc:
            break


# --- every outcome, from a scripted ego in a crafted scene ----------------------------------------
def play(e, seed, policy, setup=None):
    obs, info = e.reset(seed=seed)
    if setup:
        setup(e.unwrapped.world)
    while True:
        obs, r, term, trunc, info = e.step(policy(e.unwrapped))
        if term or trunc:
            return info, r, term, trunc


def straighten(world):
    world.ego = dataclasses.replace(world.ego, y=world.road.lane_center_y[0], psi=0.0)


def open_lane_seed(e) -> int:
    """A seed whose ego has no lane-0 car between it and the lane end."""
    for seed in range(200):
        ep = sample_episode(seed, e.scenario, e.road)
        if not np.any((ep.lane == 0) & (ep.x > ep.ego.x)):
            return seed
    raise AssertionError("no such seed")


def test_stall_penalty_holds_at_a_standstill_unless_only_the_stop_is_charged():
    """The authors' stall penalty charges every step a standstill is held on the brake; ``stall_on_stop_only`` (the
    ``e1-stall-on-stop`` recipe) charges the step the ego stops, once: a wait then costs nothing."""
    charged = {}
    for only in (False, True):
        e = DenseMergeEnv(control="direct", drivers="cooperative", stall_on_stop_only=only)
        try:
            e.reset(seed=open_lane_seed(e))
            straighten(e.world)
            stops, rewards = [], []
            for _ in range(40):
                _, r, term, trunc, info = e.step(np.array([-4.0, 0.0], dtype=np.float32))
                stops.append(info["reward_terms"]["stall_penalty"] != 0.0)
                rewards.append(r)
                assert not (term or trunc)
            charged[only] = (stops, rewards, e.state.ego.v)
        finally:
            e.close()
    (held, r_held, v), (once, r_once, _) = charged[False], charged[True]
    assert v == 0.0 and sum(once) == 1 and held.index(True) == once.index(True)  # the same step it stops
    assert all(held[held.index(True):])  # every step after, on the authors' rule
    assert r_held[:held.index(True) + 1] == r_once[:once.index(True) + 1]  # the same episode up to there
    assert r_once[-1] == 0.0 and r_held[-1] == -2.0  # standing still: free, or −2 a step
    with pytest.raises(ValueError, match="stall_on_stop_only"):
        RewardConfig(stall_on_stop_only=1)


def test_every_outcome_is_reached_and_reported():
    keys = {"outcome", "is_success", "strict_success", "paper_success", "relaxed_success", "time_to_merge",
            "time_to_success", "min_distance", "max_abs_jerk", "max_abs_accel", "steps", "episode_seed",
            "max_yield_decel", "hard_brake", "n_yielders", "collision_class", "ego_at_fault"}
    e = DenseMergeEnv(control="direct", drivers="cooperative", collision_penalty=250.0)  # a crash: -250
    try:
        seed = open_lane_seed(e)
        info, r, term, trunc = play(e, seed, lambda u: (3.5, 0.0), straighten)
        assert info["outcome"] == "deadend" and term and not trunc and r == -100.0
        info, *_ = play(e, seed, lambda u: (1.0, -0.5), straighten)
        assert info["outcome"] == "offroad"
        info, r, term, trunc = play(e, seed, lambda u: (-4.0, 0.0), straighten)
        assert info["outcome"] == "timeout" and trunc and not term and info["steps"] == 200

        def onto_a_car(world):
            f = world.frame
            j = int(np.argmin(np.abs(f.x - world.ego.x) + 10 * (f.lane != 1)))
            world.ego = dataclasses.replace(world.ego, x=float(f.x[j]), y=float(f.y[j]), psi=0.0)

        info, r, *_ = play(e, 0, lambda u: (0.0, 0.0), onto_a_car)
        assert info["outcome"] == "collision" and info["min_distance"] == 0.0 and r == -250.0
        assert info["collision_class"] in COLLISION_CLASSES and isinstance(info["ego_at_fault"], bool)

        def behind_a_car(world):  # the ego at 5 m/s 0.2 m behind a lane-0 car: it drives into it
            f = world.frame
            j = int(np.argmin(np.where(f.lane == 0, np.abs(f.x - world.ego.x), np.inf)))
            world.ego = dataclasses.replace(world.ego, x=float(f.x[j]) - 4.2, y=float(f.y[j]), psi=0.0, v=5.0)

        info, *_ = play(e, 0, lambda u: (3.5, 0.0), behind_a_car)
        assert info["outcome"] == "collision"
        assert info["collision_class"] in ("ego_front", "stopped_vehicle") and info["ego_at_fault"]
        g = GapSeeker(e.road)
        for seed in range(10):
            g.reset()
            info, r, term, _ = play(e, seed, lambda u: g.act(u._frame))
            if info["outcome"] == "success":
                break
        assert info["outcome"] == "success" and info["is_success"] and info["relaxed_success"] and r == 100.0
        assert info["paper_success"]
        assert info["time_to_success"] == pytest.approx(info["time_to_merge"] + 24 * 0.2)
        assert keys <= info.keys()
    finally:
        e.close()


def merge_alone(diagonal: bool, end_rule: str = "strict"):
    """An empty road: cut across and park diagonally just over the line, or merge and straighten."""
    e = DenseMergeEnv(control="direct", n_vehicles=1, refill=False, end_rule=end_rule)
    try:
        e.reset(seed=3)
        w = e.unwrapped.world
        w.ego = dataclasses.replace(w.ego, x=w.road.deadend_x - 80.0, y=w.road.lane_center_y[0], psi=0.0, v=2.0)
        line = w.road.lane_center_y[0] + w.road.lane_width_m / 2
        while True:
            ego = w.ego
            if diagonal:  # the centre just over the line, at 0.5 rad, stopped
                steer = 0.6 if ego.psi < 0.5 and ego.y < line + 0.1 else -0.6 * (ego.psi > 0.5)
                accel = -4.0 if ego.y > line + 0.1 else 0.0
            else:  # drive to the lane centre and straighten
                target = float(np.clip(1.0 * (w.road.lane_center_y[1] - ego.y), -0.3, 0.3))
                steer, accel = float(np.clip(3.0 * (target - ego.psi), -0.6, 0.6)), 0.0
            _, _, term, trunc, info = e.step(np.array([accel, steer], dtype=np.float32))
            if term or trunc:
                return info, w.ego
    finally:
        e.close()


def test_success_stopped_across_the_line_is_paper_but_not_strict():
    # evaluation's end rule: the diagonal park runs on to the cap, the paper rule decided on the way
    info, ego = merge_alone(diagonal=True)
    assert info["outcome"] == "timeout" and info["steps"] == 400
    assert info["paper_success"] and info["authors_success"] and info["relaxed_success"]
    assert abs(ego.psi) > 0.3 and ego.v == 0.0
    assert not info["strict_success"] and not info["is_success"]
    info, ego = merge_alone(diagonal=False)
    assert info["outcome"] == "success" and info["paper_success"] and info["strict_success"]
    assert info["time_to_strict_success"] == info["time_to_success"] >= info["time_to_paper_success"]
    # training's end rule (the paper's): the diagonal park ends the episode in success
    info, _ = merge_alone(diagonal=True, end_rule="paper")
    assert info["outcome"] == "success" and info["paper_success"] and not info["strict_success"]


def test_rgb_render_shows_the_red_ego():
    e = DenseMergeEnv(render_mode="rgb_array")
    try:
        e.reset(seed=2)
        img = e.render()
        assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
        red = (img[..., 0] > 200) & (img[..., 1] < 40) & (img[..., 2] < 40)
        assert red.sum() > 200  # a 4 x 1.8 m car at 10 px/m
        black = (img.sum(axis=2) < 40)
        assert black.sum() > 200  # the deadend car
    finally:
        e.close()
    assert DenseMergeEnv().render() is None


def test_per_episode_scenario_options_and_curriculum():
    e = DenseMergeEnv(n_vehicles=40)
    try:
        _, info = e.reset(seed=1, options={"scenario": {"n_vehicles": 12, "gap_min": 4.0}})
        assert (info["n_vehicles"], info["gap_min_m"]) == (12, 4.0)
        _, info = e.reset(seed=1)  # a one-off option does not stick
        assert (info["n_vehicles"], info["gap_min_m"]) == (40, 0.5)
    finally:
        e.close()
    c = DenseMergeEnv(n_vehicles=40, curriculum=True)
    try:
        seen = {c.reset(seed=s)[1]["n_vehicles"] for s in range(8)}
        gaps = {c.reset()[1]["gap_min_m"] for _ in range(4)}
        assert len(seen) > 1 and all(10 <= n <= 40 for n in seen)
        assert all(2.0 <= g <= 6.4 for g in gaps)
    finally:
        c.close()
    f = DenseMergeEnv(curriculum="fig4")  # one policy for the whole heatmap: its N, gap_min, E1 and E2
    try:
        draws = []
        for s in range(12):
            _, info = f.reset(seed=s)
            draws.append((info["n_vehicles"], info["gap_min_m"], f.world.cfg.stop_and_go))
        assert all(15 <= n <= 90 and 0.5 <= g <= 8.0 for n, g, _ in draws)
        assert {sg for *_, sg in draws} == {0.0, 0.5} and max(n for n, *_ in draws) > 60
    finally:
        f.close()
    x = DenseMergeEnv(n_vehicles=40, gap_min=1.0, curriculum="experiments")  # the cell kept, E1 or E2
    try:
        draws = []
        for s in range(12):
            _, info = x.reset(seed=s)
            draws.append((info["n_vehicles"], info["gap_min_m"], x.world.cfg.stop_and_go))
        assert {(n, g) for n, g, _ in draws} == {(40, 1.0)} and {sg for *_, sg in draws} == {0.0, 0.5}
        again = []
        for s in range(12):
            x.reset(seed=s)
            again.append(x.world.cfg.stop_and_go)
        assert again == [sg for *_, sg in draws]  # the seed decides the experiment
    finally:
        x.close()
    with pytest.raises(ValueError, match="curriculum='fig5'"):
        DenseMergeEnv(curriculum="fig5")


def test_snapshot_is_the_public_read_only_picture():
    e = DenseMergeEnv(control="direct")
    try:
        e.reset(seed=4)
        for _ in range(5):
            e.step(np.array([0.0, 0.0], dtype=np.float32))
        snap, frame = e.unwrapped.snapshot(), e.unwrapped.state
        v = snap.vehicles
        assert len(v) > len(frame.x)  # every vehicle, not only those near the ego
        pos = {vid: k for k, vid in enumerate(v.id)}
        ids = e.unwrapped.world.vehicle_ids(frame.idx)
        k = np.array([pos[i] for i in ids])
        for name, arr in (("x", frame.x), ("y", frame.y), ("heading", frame.psi), ("speed", frame.v),
                          ("lane", frame.lane), ("yielding", frame.yielding)):
            assert np.allclose(getattr(v, name)[k], arr, atol=1e-9), name
        assert (snap.ego.x, snap.ego.y, snap.ego.speed) == (frame.ego.x, frame.ego.y, frame.ego.v)
        assert snap.ego.lateral_offset == pytest.approx(frame.ego.y - e.road.lane_center_y[1])
        assert snap.road.lane_end_x == e.road.deadend_x and snap.road.target_lane == 1
        assert snap.time_s == pytest.approx(1.0) and snap.outcome is None
        with pytest.raises(ValueError):
            v.x[0] = 0.0
    finally:
        e.close()


@pytest.mark.parametrize("stop_and_go", [0.0, 0.5])
def test_same_seed_same_scene_for_every_driver_mode(stop_and_go):
    snaps = []
    for drivers in ("cooperative", "mixed", "aggressive"):
        e = DenseMergeEnv(drivers=drivers, stop_and_go=stop_and_go)
        try:
            e.reset(seed=2_000_000_005)
            snaps.append(e.unwrapped.snapshot())
        finally:
            e.close()
    a = snaps[0]
    for b in snaps[1:]:
        assert a.ego == b.ego
        for name in ("id", "x", "y", "heading", "speed", "lane"):
            assert np.array_equal(getattr(a.vehicles, name), getattr(b.vehicles, name)), name
    assert np.all(snaps[0].vehicles.p_coop == 1.0) and np.all(snaps[2].vehicles.p_coop == 0.0)


def test_no_temporary_files_are_left_behind(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    for _ in range(3):
        e = DenseMergeEnv(n_vehicles=10)
        e.reset(seed=1)
        e.reset(seed=2)
        assert list(tmp_path.iterdir()) == []  # SUMO's vTypes file lives only while SUMO loads it
        e.close()
    assert list(tmp_path.iterdir()) == []


def test_shield_in_the_loop_and_the_courtesy_term_cost_what_they_say():
    e = DenseMergeEnv(shield=True, shield_penalty=0.5, courtesy_cost=2.0, drivers="cooperative")
    try:
        e.reset(seed=2_000_000_001)
        seen_shield = 0
        for _ in range(60):  # full throttle and steer left: the shield must step in
            _, r, term, trunc, info = e.step(np.array([1.0, 1.0], dtype=np.float32))
            t = info["reward_terms"]
            if term or trunc:
                break
            assert t["shield_penalty"] == (-0.5 if info["shield_intervened"] else 0.0)
            assert t["courtesy_cost"] == pytest.approx(-2.0 * e.unwrapped.world.courtesy.step_excess_mps2)
            seen_shield += info["shield_intervened"]
        assert seen_shield > 0
    finally:
        e.close()
    with pytest.raises(ValueError, match="shield"):
        DenseMergeEnv(shield=True, control="sumo")


def test_a_shield_that_only_judges_costs_its_steps_but_plays_the_policy_s_action():
    """``shield_overrides=False``: the episode is the unshielded one, step by step, and each step the shield
    would have taken over costs shield_penalty; the overriding shield plays another episode."""
    action = np.array([1.0, 1.0], dtype=np.float32)  # full throttle and steer left: the shield steps in

    def play(**kw):
        e = DenseMergeEnv(drivers="cooperative", **kw)
        try:
            e.reset(seed=2_000_000_001)
            xs, flagged = [], []
            for _ in range(40):
                _, _, term, trunc, info = e.step(action)
                xs.append((e.unwrapped._frame.ego.x, e.unwrapped._frame.ego.y))
                flagged.append(info.get("shield_intervened", False))
                if kw:
                    assert info["reward_terms"]["shield_penalty"] == (-1.0 if flagged[-1] else 0.0)
                if term or trunc:
                    break
            return xs, flagged
        finally:
            e.close()

    free, _ = play()
    judged, flagged = play(shield=True, shield_penalty=1.0, shield_overrides=False)
    overridden, _ = play(shield=True, shield_penalty=1.0)
    assert judged == free and any(flagged)
    assert overridden != free
    with pytest.raises(ValueError, match="needs shield=True"):
        DenseMergeEnv(shield_overrides=False)


@pytest.mark.parametrize("field, value", [("vehicle_length_m", 8.0), ("vehicle_width_m", 2.5), ("dt_s", 0.1),
                                          ("lanes", 2), ("emergency_decel_mps2", 7.0)])
def test_a_per_episode_scenario_cannot_change_what_the_env_fixed(field, value):
    """An 8 m car in one episode while SUMO's vTypes, the geometry and the observation keep 4 m was accepted
    silently; now the reset refuses it, naming the field, and the env goes on with its own."""
    e = DenseMergeEnv(n_vehicles=20)
    try:
        with pytest.raises(ValueError, match=f"{field}=.*must keep {field}"):
            e.reset(seed=1, options={"scenario": {field: value}})
        _, info = e.reset(seed=1, options={"scenario": {"n_vehicles": 12}})  # what may vary still does
        assert info["n_vehicles"] == 12 and e.unwrapped.world.cfg.vehicle_length_m == 4.0
    finally:
        e.close()


def test_the_layers_read_the_world_model_the_env_was_made_with():
    """The typed contract: the world, the traffic and the observation keep the ``WorldModel`` of the scenario
    they were made with; a per-episode scenario that got past the check (set by hand here) changes none of
    what they draw the bodies with."""
    assert FIXED_FIELDS == tuple(f.name for f in dataclasses.fields(WorldModel))
    assert ScenarioConfig(vehicle_length_m=8.0).world_model.vehicle_length_m == 8.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        ScenarioConfig().world_model.lanes = 2
    e = DenseMergeEnv(n_vehicles=20)
    try:
        e.reset(seed=3)
        world = e.unwrapped.world
        world.cfg = world.cfg.replace(vehicle_length_m=8.0, vehicle_width_m=2.5)  # past check_episode_scenario
        world.traffic.cfg = world.cfg
        e.step(np.array([0.5, 0.5], dtype=np.float32))
        snap = e.unwrapped.snapshot()
        assert snap.ego.length == 4.0 and snap.ego.width == 1.8 and set(snap.vehicles.length) == {4.0}
        assert world.model == world.traffic.model == ScenarioConfig().world_model
    finally:
        e.close()


def test_failed_training_episodes_are_replayed_with_their_scenario_at_most_twice():
    from densesumo.env import REPLAY_TIMES, FailureReplay

    e = DenseMergeEnv(curriculum="fig4", replay_failures=0.5)  # a replay must bring back its scenario too
    try:
        obs, info = e.reset(seed=3)
        played = []  # (seed, scenario, first grid, replayed) of each episode
        for _ in range(14):
            played.append((info["episode_seed"], e.world.cfg, obs["grid"].copy(), info["replayed"]))
            done = False
            while not done:  # full throttle, straight on: into the car ahead or the dead end, a failure
                obs, _, term, trunc, end = e.step(np.array([1.0, 0.0], dtype=np.float32))
                done = term or trunc
            assert not end["is_success"]
            obs, info = e.reset()
        first = {}
        for seed, cfg, grid, replayed in played:
            if replayed:
                assert seed in first  # an episode failed before, played again as it was
                assert cfg == first[seed][0] and np.array_equal(grid, first[seed][1])
            else:
                first.setdefault(seed, (cfg, grid))
        counts = [sum(s == seed for s, *_ in played) for seed in first]
        assert any(r for *_, r in played) and max(counts) == 1 + REPLAY_TIMES
        _, info = e.reset(seed=3, options={"scenario": {"n_vehicles": 20}})  # a chosen episode is never replaced
        assert info["episode_seed"] == 3 and not info["replayed"]
    finally:
        e.close()
    plain = DenseMergeEnv()
    assert "replayed" not in plain.reset(seed=3)[1]  # off by default: the env draws as it always did
    plain.close()

    replay, rng = FailureReplay(times=2), np.random.default_rng(0)
    replay.start(7, None)
    replay.end(success=False)
    drawn = replay.draw(rng, 0.999)
    assert drawn == (7, None, 1) and len(replay) == 0
    replay.start(*drawn)
    replay.end(success=True)  # won on its replay: not played again
    assert len(replay) == 0 and replay.draw(rng, 0.999) is None
    replay.start(8, None)
    replay.end(success=False)
    for left in (1, 0):  # failed each time: played again twice, then no more
        drawn = replay.draw(rng, 0.999)
        assert drawn == (8, None, left)
        replay.start(*drawn)
        replay.end(success=False)
    assert len(replay) == 0
    with pytest.raises(ValueError, match="replay_failures=1.5"):
        DenseMergeEnv(replay_failures=1.5)
