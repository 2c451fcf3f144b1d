"""The SGAN+MPC controller (docs/benchmark.md, "Baselines") on crafted scenes: no SUMO, the world stepped by the
test."""

import numpy as np
import pytest

from densesumo.baselines import sgan_mpc as sg
from densesumo.config import EgoConfig, ScenarioConfig
from densesumo.drivers import idm_accel
from densesumo.ego import EgoState, step_jerk
from densesumo.geometry import circle_distance
from densesumo.net import load_geometry
from densesumo.world import Frame

ROAD = load_geometry(3)
Y0, Y1 = ROAD.lane_center_y[0], ROAD.lane_center_y[1]
EGO = EgoConfig()


def frame(ego, cars):
    """A frame from (x, y, v) cars heading along the road; registry index = position in ``cars``."""
    c = np.array(cars, dtype=float).reshape(-1, 3)
    n = len(c)
    return Frame(step=0, time_s=0.0, ego=ego, ego_lane=int(ROAD.lane_of_y(ego.y)), idx=np.arange(n),
                 x=c[:, 0], y=c[:, 1], psi=np.zeros(n), v=c[:, 2], lane=ROAD.lane_of_y(c[:, 1]),
                 yielding=np.zeros(n, bool), min_distance_m=5.0, collision=False, deadend=False, offroad=False,
                 outcome=None)


def controller(prediction=None, seed=0):
    c = sg.SganMPC(ROAD, prediction or sg.ConstantVelocity(), EGO)
    c.reset(seed)
    return c


def warm(c, f, n=sg.sm.HISTORY - 1):
    for _ in range(n):
        c.history.push(f)


def test_lane_keeping_until_eight_frames_of_history():
    c = controller()
    f = frame(EgoState(500.0, Y0, 0.0, 2.0, 0.0, 0.0), [])
    for _ in range(sg.sm.HISTORY - 1):
        c.act(f)
        assert c.last_mode == "idm"
    c.act(f)
    assert c.last_mode == "mpc"


def test_a_blocked_scene_brakes():
    ego = EgoState(500.0, Y0, 0.0, 3.0, 0.0, 0.0)
    # a stopped car 1 m ahead of the ego's bumper, the target lane packed beside it
    f = frame(ego, [(505.0, Y0, 0.0), (494.0, Y1, 3.0), (499.5, Y1, 3.0), (505.0, Y1, 3.0)])
    c = controller()
    warm(c, f)
    jerk, rate = c.act(f)
    assert c.last_mode == "brake" and c.last_feasible == 0
    assert jerk == EGO.jerk_mps3[0] and rate == 0.0


def test_a_clear_gap_is_taken():
    ego = EgoState(500.0, Y0 + 0.4, 0.0, 2.0, 0.0, 0.0)
    c = controller()
    f = frame(ego, [(470.0, Y1, 2.0), (540.0, Y1, 2.0)])  # a 60 m hole beside the ego
    warm(c, f)
    first = c.act(f)
    assert c.last_mode == "mpc" and c.last_feasible == 200
    assert first[1] > 0.0  # steers left, towards the target lane
    for _ in range(60):  # closed loop, the others at constant speed
        jerk, rate = c.act(frame(ego, [(470.0 + 0.4 * _, Y1, 2.0), (540.0 + 0.4 * _, Y1, 2.0)]))
        ego = step_jerk(ego, jerk, rate, 0.2, EGO)
    assert ROAD.lane_of_y(ego.y) == ROAD.target_lane


@pytest.mark.parametrize("seed", range(5))
def test_every_applied_control_respects_the_ego_limits(seed):
    rng = np.random.default_rng(seed)
    c = controller(seed=seed)
    for _ in range(30):
        ego = EgoState(500.0, Y0 + rng.uniform(-0.5, 2.5), rng.uniform(-0.3, 0.5), rng.uniform(0, 5),
                       rng.uniform(-4, 3.5), rng.uniform(-0.6, 0.6))
        cars = [(500.0 + rng.uniform(-25, 25), ROAD.lane_center_y[rng.integers(0, 3)], rng.uniform(0, 5))
                for _ in range(rng.integers(0, 12))]
        jerk, rate = c.act(frame(ego, cars))
        assert EGO.jerk_mps3[0] <= jerk <= EGO.jerk_mps3[1]
        assert EGO.steer_rate_radps[0] <= rate <= EGO.steer_rate_radps[1]


class KnownWorld:
    """Cooperative drivers in the target lane, stepped by the model ``sgan-mpc:perfect`` assumes: IDM
    behind the car ahead, or behind the ego once its body reaches into their lane ahead of them."""

    scenario = ScenarioConfig()
    P = {"p_coop": 1.0, "percept_m": 0.0, "v0": 3.0, "accel": 3.0, "decel": 2.0, "headway_s": 1.5,
         "min_gap_m": 2.0, "delta": 4.0}

    def __init__(self, xs):
        self.x = np.array(xs, float)
        self.v = np.full(len(xs), 3.0)

    def driver_models(self, idx):
        return {k: np.full(len(idx), v) for k, v in self.P.items()}

    def step(self, ego):
        p, cfg = self.P, self.scenario
        hy = 0.5 * cfg.vehicle_length_m * abs(np.sin(ego.psi)) + 0.5 * cfg.vehicle_width_m * abs(np.cos(ego.psi))
        lead = np.append(self.x[1:], np.inf)  # sorted: the next car is the leader
        gap = lead - self.x - cfg.vehicle_length_m
        v_lead = np.append(self.v[1:], 0.0)
        reach = ego.y + hy > Y1 - 0.5 * ROAD.lane_width_m
        to_ego = reach & (ego.x > self.x) & (ego.x - self.x - cfg.vehicle_length_m < gap)
        gap = np.where(to_ego, ego.x - self.x - cfg.vehicle_length_m, gap)
        v_lead = np.where(to_ego, ego.v, v_lead)
        a = idm_accel(self.v, p["v0"], np.maximum(gap, 0.1), v_lead, p["delta"], p["headway_s"], p["min_gap_m"],
                      p["accel"], p["decel"])
        a = np.clip(np.where(np.isfinite(gap), a, p["accel"] * (1 - (self.v / p["v0"]) ** 4)), -9.0, p["accel"])
        self.x = self.x + np.maximum(self.v * 0.2 + 0.02 * a, 0.0)
        self.v = np.maximum(self.v + 0.2 * a, 0.0)


def test_perfect_prediction_never_collides_where_the_truth_is_known():
    world = KnownWorld([480.0, 487.0, 494.0, 501.0, 508.0])
    ego = EgoState(500.0, Y0 + 0.3, 0.0, 1.0, 0.0, 0.0)
    c = controller(sg.Perfect(world))
    closest = np.inf
    merged = False
    for _ in range(150):
        f = frame(ego, [(x, Y1, v) for x, v in zip(world.x, world.v, strict=True)])
        jerk, rate = c.act(f)
        ego = step_jerk(ego, jerk, rate, 0.2, EGO)
        world.step(ego)
        d = circle_distance(ego.x, ego.y, ego.psi, world.x, np.full(len(world.x), Y1), np.zeros(len(world.x)))
        closest = min(closest, float(d.min()))
        merged |= ROAD.lane_of_y(ego.y) == ROAD.target_lane
    assert closest > 0.0
    assert merged


def test_the_learned_predictor_decodes_every_candidate_in_one_forward_pass(tmp_path, monkeypatch):
    import torch

    from densesumo.prediction.model import Predictor, load, save

    torch.manual_seed(0)
    save(Predictor(), tmp_path / "p.pt")
    model = load(tmp_path / "p.pt")
    calls = []
    decode = model.decode
    monkeypatch.setattr(model, "decode", lambda s, p: calls.append(p.shape) or decode(s, p))
    c = controller(sg.Learned(model))
    ego = EgoState(500.0, Y0 + 0.4, 0.1, 2.0, 0.0, 0.0)
    f = frame(ego, [(495.0, Y1, 2.0), (503.0, Y1, 2.0), (510.0, Y0, 1.0), (500.0, ROAD.lane_center_y[2], 2.0)])
    warm(c, f)
    jerk, rate = c.act(f)
    assert EGO.jerk_mps3[0] <= jerk <= EGO.jerk_mps3[1] and EGO.steer_rate_radps[0] <= rate <= EGO.steer_rate_radps[1]
    # one call: 200 candidates × the 3 neighbours the ego can reach (lane 2's car is checked at constant velocity)
    assert calls == [(200 * 3, 5, 4)]


def test_sgan_mpc_runs_through_densesumo_evaluate(tmp_path):
    import csv

    from densesumo.cli import main

    out = tmp_path / "eval"
    assert main(["evaluate", "--policies", "sgan-mpc:cv", "sgan-mpc:perfect", "--experiment", "custom",
                 "--experiments", "E2", "--drivers", "mixed", "--n-vehicles", "30", "--episodes", "1",
                 "--workers", "1", "--no-renders", "--quiet", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert sorted(r["policy"] for r in rows) == ["sgan-mpc:cv", "sgan-mpc:perfect"]
    assert all(r["outcome"] in ("success", "collision", "deadend", "offroad", "timeout") for r in rows)
