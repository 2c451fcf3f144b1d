"""The co-simulation core against SUMO: determinism, cooperation, stop-and-go, soundness."""

import dataclasses
import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest

from densesumo.baselines.scripted import GapSeeker
from densesumo.config import ScenarioConfig, SumoConfig
from densesumo.world import World

ALL = SumoConfig(context_radius_m=5000.0)


def trajectory_hash(w: World, seed: int, steps: int = 200) -> str:
    h = hashlib.sha256()
    w.reset(seed)
    for k in range(steps):
        f = w.step((0.3 if k < 20 else -0.5, 0.01), "direct")
        all_ = w.read_all()
        order = np.argsort(all_["idx"])
        for key in ("idx", "x", "y", "v"):
            h.update(np.ascontiguousarray(all_[key][order]).tobytes())
        h.update(np.array([f.ego.x, f.ego.y, f.ego.psi, f.ego.v]).tobytes())
        if f.outcome is not None:
            break
    return h.hexdigest()


def test_same_seed_replays_bit_identically(make_world):
    with make_world(n_vehicles=60, stop_and_go=0.5) as w:
        a = trajectory_hash(w, 11)
        b = trajectory_hash(w, 11)  # the same process, after load
        c = trajectory_hash(w, 12)
        w.close()
        d = trajectory_hash(w, 11)  # after close + start
    assert a == b == d
    assert a != c
    code = ("import json,sys; sys.path.insert(0, 'tests'); from test_sim import trajectory_hash;"
            "from densesumo.world import World; from densesumo.config import ScenarioConfig;"
            "w = World(ScenarioConfig(n_vehicles=60, stop_and_go=0.5)); print(json.dumps(trajectory_hash(w, 11)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == a


def test_a_world_starts_sumo_once_and_each_episode_replays_after_any_others(make_world, monkeypatch):
    """No SUMO reload per episode (each keeps memory SUMO never frees: docs/performance.md, "Memory"): a world's
    episodes follow one another in one simulation, and a seed plays the same after other episodes as fresh."""
    from densesumo.sim import SumoSim

    starts = []
    start = SumoSim.start
    monkeypatch.setattr(SumoSim, "start", lambda self, *a, **kw: (starts.append(a), start(self, *a, **kw))[1])
    with make_world(n_vehicles=60, stop_and_go=0.5) as w:
        fresh = trajectory_hash(w, 21, steps=80)
        for seed in (3, 4, 5):
            trajectory_hash(w, seed, steps=80)
        assert trajectory_hash(w, 21, steps=80) == fresh
    assert len(starts) == 1


def test_a_second_simulation_in_one_process_runs_over_traci_and_replays_the_same_episode(make_world):
    """libsumo holds one simulation per process: a second one gets its own SUMO over TraCI, the same episode."""
    with make_world(n_vehicles=60, stop_and_go=0.5) as w1:
        w1.reset(0)
        assert w1.sim.backend == "libsumo"
        w2 = World(ScenarioConfig(n_vehicles=60, stop_and_go=0.5))
        try:
            over_traci = trajectory_hash(w2, 11, steps=60)
            assert w2.sim.backend == "traci"
            w1.step()  # the first is untouched
        finally:
            w2.close()
        assert w2.sim.backend is None
        assert trajectory_hash(w1, 11, steps=60) == over_traci


def test_closing_an_env_right_after_its_reset_leaves_the_next_simulation_sound():
    """libsumo kept the ego placed by a reset until the next step: closing before it made the next simulation of
    the process step a freed vehicle (exit 139 on 5 of 6 seeds). Run in a fresh process, as a crash would be."""
    code = ("from densesumo.env import DenseMergeEnv\n"
            "for seed in (1, 2, 4):\n"
            "    e = DenseMergeEnv(control='jerk'); e.reset(seed=seed); e.close()\n"
            "    e = DenseMergeEnv(control='sumo'); e.reset(seed=seed)\n"
            "    for _ in range(5): e.step(e.action_space.sample())\n"
            "    e.close()\n"
            "print('sound')\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "sound"


CRAFTED = dict(lateral_offset_m=(0.0, 0.0), heading_rad=(0.0, 0.0), gap_min_m=2.0)
"""Background cars start on their lane centres (they still drift ≈ 0.1 m right, as the authors'), and
gaps of 2–6.4 m keep the target lane moving (the dense start stands still for its first seconds)."""


def nose_in(w: World, seed: int, nose_m: float = 0.3):
    """Place the ego still with its body ``nose_m`` into the target lane; return the frame."""
    f = w.reset(seed)
    road = w.road
    y = road.lane_center_y[1] - road.lane_width_m / 2 + nose_m - 0.9
    w.ego = dataclasses.replace(w.ego, y=y, psi=0.0, v=0.0, a=0.0)
    return f


def follower_of(f, ego_x):
    """Registry index of the nearest target-lane vehicle behind the ego's centre, if it is wholly behind
    the ego's rear (None if that vehicle is alongside the ego)."""
    behind = (f.lane == 1) & (f.x < ego_x) & (f.x > ego_x - 50)
    if not behind.any():
        return None
    k = int(np.argmax(np.where(behind, f.x, -np.inf)))
    return int(f.idx[k]) if f.x[k] + 2.0 < ego_x - 2.5 else None


def run_nose_in(w: World, seed: int, steps: int = 50) -> tuple[int, int, int]:
    """Hold a 0.3 m nose-in still; count (steps with a first driver behind, steps it yields, cars that
    pass the ego). The first driver is the nearest target-lane car whose centre is behind the ego's."""
    f = nose_in(w, seed)
    behind_before: set[int] = set()
    firsts = yields = passes = 0
    for _ in range(steps):
        f = w.step((0.0, 0.0), "direct")
        if f.outcome is not None:
            break
        near = (f.lane == 1) & (np.abs(f.x - w.ego.x) < 50)
        behind = near & (f.x < w.ego.x)
        passes += len(behind_before & set(f.idx[near & ~behind].tolist()))
        behind_before = set(f.idx[behind].tolist())
        if behind.any():
            k = int(np.argmax(np.where(behind, f.x, -np.inf)))
            firsts += 1
            yields += int(f.yielding[k])
    return firsts, yields, passes


def test_cooperative_followers_yield_and_aggressive_ones_do_not(make_world):
    seeds = range(12)
    with make_world(drivers="cooperative", **CRAFTED) as w:
        coop = np.array([run_nose_in(w, s) for s in seeds]).sum(axis=0)
    with make_world(drivers="aggressive", **CRAFTED) as w:
        aggr = np.array([run_nose_in(w, s) for s in seeds]).sum(axis=0)
    assert coop[0] > 300 and aggr[0] > 300
    # p_c = 1: the first driver behind the nose-in yields (nearly) every step, and traffic stops behind it
    assert coop[1] >= 0.9 * coop[0]
    # p_c = 0 and no footprint overlap: nobody yields, and the target lane drives on past the ego
    assert aggr[1] == 0
    assert aggr[2] >= len(seeds) and coop[2] <= 0.1 * aggr[2]


def test_only_the_driver_whose_leader_is_the_ego_yields(make_world):
    """A driver with another target-lane car between it and the ego never yields to the ego."""
    with make_world(drivers="cooperative", **CRAFTED) as w:
        second_yields = firsts = 0
        for s in range(10):
            f = nose_in(w, s)
            for _ in range(30):
                f = w.step((0.0, 0.0), "direct")
                behind = np.flatnonzero((f.lane == 1) & (f.x < w.ego.x) & (f.x > w.ego.x - 50))
                order = behind[np.argsort(-f.x[behind])]
                if len(order) >= 2:
                    firsts += 1
                    second_yields += int(f.yielding[order[1:]].sum())
        assert firsts > 100 and second_yields == 0


def test_mixed_yields_between(make_world):
    with make_world(drivers="mixed", **CRAFTED) as w:
        rates = []
        for s in range(10):
            nose_in(w, s)
            n_seen = n_yield = 0
            for _ in range(30):
                f = w.step((0.0, 0.0), "direct")
                if f.outcome is not None:  # the still ego rear-ended by its lane-0 follower (seed 2)
                    break
                behind = (f.lane == 1) & (f.x < w.ego.x) & (f.x > w.ego.x - 50)
                if behind.any():  # the first target-lane driver behind the ego decides each step anew
                    k = int(np.argmax(np.where(behind, f.x, -np.inf)))
                    n_seen += 1
                    n_yield += int(f.yielding[k])
            rates.append(n_yield / max(n_seen, 1))
    assert 0.2 < np.mean(rates) < 0.8


def first_yield_step(w: World, seed: int, drift_m: float = 0.02) -> int | None:
    """Drift the still ego sideways into the target lane; the step a target-lane driver first yields."""
    nose_in(w, seed, nose_m=-0.5)
    for k in range(1, 80):
        w.ego = dataclasses.replace(w.ego, y=w.ego.y + drift_m)
        f = w.step((0.0, 0.0), "direct")
        if f.outcome is not None:
            return None
        if f.yielding[f.lane == 1].any():
            return k
    return None


def test_perception_offset_shifts_the_first_reaction(make_world):
    seeds = range(5)
    with make_world(drivers="cooperative", perception_offset_m=(0.15, 0.15), **CRAFTED) as w:
        wide = [first_yield_step(w, s) for s in seeds]
    with make_world(drivers="cooperative", perception_offset_m=(-0.15, -0.15), **CRAFTED) as w:
        narrow = [first_yield_step(w, s) for s in seeds]
    for a, b in zip(wide, narrow, strict=True):
        assert a is not None and b is not None
        # 0.3 m more lateral field of view at 0.02 m per step: 15 steps earlier (±1 for the step grid)
        assert abs((b - a) - 15) <= 1


def record_speeds(w: World, seed: int, steps: int = 200):
    w.reset(seed)
    w.ego = dataclasses.replace(w.ego, y=w.road.lane_center_y[0], psi=0.0, v=0.0)
    speeds, min_accel = {}, 0.0
    for t in range(steps):
        w.step((0.0, 0.0), "direct")
        a = w.read_all()
        for i, v in zip(a["idx"], a["v"], strict=True):
            speeds.setdefault(int(i), []).append(v)
        if t:  # the first step follows the forced dense placement: SUMO stops a car placed inside its safe
            # gap at once, which can be a little beyond the emergency decel (from ≤ 2 m/s to 0 in one step)
            min_accel = min(min_accel, float(a["accel"].min()))
    return {i: np.array(v) for i, v in speeds.items() if len(v) == steps}, min_accel


def stopped_and_restarted(v: np.ndarray) -> bool:
    stops = np.flatnonzero(v < 0.1)
    return bool(len(stops)) and bool(np.any(v[stops[0]:] > 1.0))


def test_stop_and_go_vehicles_stop_and_restart(make_world):
    # sparse traffic, so that what stops a vehicle is its own cycle rather than a jam
    with make_world(sumo=ALL, stop_and_go=0.5, n_vehicles=30, gap_min_m=8.0, escape_past_deadend=False) as w:
        speeds, _ = record_speeds(w, 5)
        flagged = [i for i in speeds if w.drivers.stop_go[i]]
        others = [i for i in speeds if not w.drivers.stop_go[i]]
        assert len(flagged) >= 6 and len(others) >= 6
        assert sum(stopped_and_restarted(speeds[i]) for i in flagged) >= 0.8 * len(flagged)
        # they spend far more time standing than the steady drivers
        standing = lambda ids: np.mean([np.mean(speeds[i] < 0.1) for i in ids])  # noqa: E731
        assert standing(flagged) > 1.5 * standing(others) + 0.1


def test_nobody_brakes_harder_than_emergency_decel(make_world):
    with make_world(sumo=ALL, stop_and_go=0.5, n_vehicles=60) as w:
        _, min_accel = record_speeds(w, 6)
        assert min_accel >= -w.cfg.emergency_decel_mps2 - 1e-6


def test_desired_speed_is_rate_limited(make_world):
    from densesumo.drivers import desired_speed, ramp

    v_des, cycle, stop = np.array([4.0]), np.array([15.0]), np.array([8.0])
    sg = np.array([True])
    cmd, seen = v_des.copy(), []
    for k in range(200):
        target = desired_speed(k * 0.2, v_des, sg, cycle, stop, np.array([0.0]))
        new = ramp(cmd, target, 1.5 * 0.2)
        assert abs(new - cmd)[0] <= 0.3 + 1e-12
        cmd = new
        seen.append(cmd[0])
    assert min(seen) == 0.0 and max(seen) == 4.0


@pytest.mark.slow
@pytest.mark.parametrize("n, stop_and_go", [(60, 0.0), (100, 0.0), (60, 0.5)])
def test_dense_traffic_is_sound(n, stop_and_go):
    """200 episodes with the fingerprint's lane keeper (it creeps to 1 m behind the queue or the lane end
    and never merges): no background collisions or teleports, and the ego always has target-lane traffic
    beside it (E1: a vehicle within 25 m of its centre; E2, whose stopped drivers open holes ahead of
    them: a vehicle behind it within 50 m, i.e. the traffic never passes the ego). The ego itself is
    rarely hit: the authors' lateral PD can swing a slow neighbour's tail over the lane line in the
    first seconds (their model: the heading is the direction of travel), a handful of episodes in 200."""
    from densesumo.env import DenseMergeEnv
    from densesumo.fingerprint import LaneKeeper

    env, keeper = DenseMergeEnv(control="direct", n_vehicles=n, stop_and_go=stop_and_go), LaneKeeper()
    try:
        hit = 0
        for seed in range(200):
            env.reset(seed=seed)
            w = env.unwrapped.world
            for _ in range(200):
                _, _, term, trunc, info = env.step(keeper.act(env.unwrapped.snapshot()))
                f = w.frame
                if info["outcome"] == "collision":
                    hit += 1
                    break
                assert info["outcome"] in (None, "timeout"), f"seed {seed}: {info['outcome']}"
                dx = f.x[f.lane == 1] - w.ego.x
                where = f"seed {seed}, t={f.time_s:.1f}s"
                assert np.any((dx < 0) & (dx > -50.0)), f"{where}: no target-lane vehicle behind the ego"
                if stop_and_go == 0.0:
                    assert np.any(np.abs(dx) <= 25.0), f"{where}: target lane empty beside the ego"
            bg = [c for c in w.sumo_collisions() if "ego" not in c]
            assert bg == [], f"seed {seed}: background collisions {bg}"
            assert w.sumo_teleports() == 0
        assert hit <= 6, f"the lane keeper was hit in {hit} of 200 episodes"
    finally:
        env.close()


def test_scripted_nose_in_ego_does_better_with_cooperative_drivers(make_world):
    """p_c matters: over 50 seeds the scripted gap seeker (0.3 m nose-in) merges more often when the
    drivers are cooperative than when they are aggressive (same scenes: the modes are paired)."""
    def successes(drivers: str) -> int:
        with make_world(drivers=drivers) as w:
            g, wins = GapSeeker(w.road), 0
            for seed in range(50):
                f = w.reset(seed)
                g.reset()
                while f.outcome is None:
                    f = w.step(g.act(f), "direct")
                wins += f.outcome == "success"
            return wins

    coop, aggr = successes("cooperative"), successes("aggressive")
    assert coop >= 5
    assert coop >= aggr + 4


def test_only_sim_py_imports_libsumo():
    from pathlib import Path

    pkg = Path(__file__).resolve().parent.parent / "densesumo"
    importers = sorted(p.relative_to(pkg).as_posix() for p in pkg.rglob("*.py")
                       if "import libsumo" in p.read_text() or "from libsumo" in p.read_text())
    assert importers == ["sim.py"]


@pytest.mark.slow
def test_rule_based_ego_does_better_with_cooperative_drivers():
    """The rule-based ego's lane change is gradual, so the drivers see it: over 50 paired seeds it merges
    more often, and collides less, with cooperative drivers than with aggressive ones."""
    from densesumo.env import DenseMergeEnv
    from densesumo.evaluation.policy import make_policy

    def outcomes(drivers: str) -> list[str]:
        env, policy, out = DenseMergeEnv(control="direct", drivers=drivers), make_policy("rule"), []
        try:
            for seed in range(50):
                obs, _ = env.reset(seed=2_000_000_000 + seed)
                policy.reset(seed)
                while True:
                    obs, _, term, trunc, info = env.step(policy.act(obs, env))
                    if term or trunc:
                        out.append(info["outcome"])
                        break
        finally:
            env.close()
        return out

    coop, aggr = outcomes("cooperative"), outcomes("aggressive")
    assert coop.count("success") >= aggr.count("success") + 3
    assert aggr.count("collision") > coop.count("collision")


def test_the_pure_modules_import_without_libsumo():
    """State, ego, geometry, drivers, reward, episode, observation, scenario and config are SUMO-free."""
    code = ("import sys; import densesumo.state, densesumo.ego, densesumo.geometry, densesumo.drivers, "
            "densesumo.reward, densesumo.episode, densesumo.observation, densesumo.scenario, densesumo.config, "
            "densesumo.snapshot, densesumo.fault; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('libsumo', 'traci') "
            "or m in ('densesumo.sim', 'densesumo.world')); print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_sumo_angles_are_read_only_where_sumo_can_turn_a_car(make_world):
    # lane changes are instantaneous by default: SUMO reports 90° for every car, so angles are not read
    with make_world() as w:
        w.reset(3)
        assert not w.traffic._read_angles
        assert np.all(w.sim.read_vehicles(w.traffic.alive_ids())[2] == 90.0)
    # continuous lane changes: a car changing lanes turns, and the frame's heading shows it
    with make_world(sumo=SumoConfig(extra_args=("--lanechange.duration", "3")), n_vehicles=20, gap_min_m=10.0) as w:
        f = w.reset(3)
        assert w.traffic._read_angles
        movers = f.idx[(f.lane == 1) & (f.x - 2.0 > w.road.approach_end_x)][:3]  # on the exit edge
        assert len(movers)
        w.sim.change_lanes(w.vehicle_ids(movers), [1] * len(movers), 5.0)  # its SUMO lane 1 = road lane 2
        turned = 0.0
        for _ in range(10):
            f = w.step((0.0, 0.0), "direct")
            sel = np.isin(f.idx, movers)
            lat_psi = w.traffic.lateral(f.idx[sel])[1]
            turned = max(turned, float(np.abs(f.psi[sel] - lat_psi).max(initial=0.0)))
        assert turned > 0.01


def test_ballistic_update_a_car_stopping_within_a_step_covers_half_its_speed_times_dt(make_world):
    """The authors' point mass moves x += v·dt + ½a·dt²: a car braking from v to a stop in one step covers
    v·dt/2 (SUMO's Euler update would leave it where it was); every other car the mean of its speeds × dt."""
    with make_world(n_vehicles=60) as w:
        w.reset(5)
        before = w.read_all()
        w.step((-4.0, 0.0), "direct")
        after = w.read_all()
    common, i, j = np.intersect1d(before["idx"], after["idx"], return_indices=True)
    v0, v1 = before["v"][i], after["v"][j]
    moved = after["x"][j] - before["x"][i]
    stopped = (v0 > 0.5) & (v1 == 0.0)
    assert stopped.sum() >= 3  # the dense start: cars placed inside their safe gap stop at once
    np.testing.assert_allclose(moved[stopped], v0[stopped] * 0.2 / 2, atol=1e-9)
    np.testing.assert_allclose(moved, (v0 + v1) / 2 * 0.2, atol=1e-9)


def _closest_through_lane_cars(n: int, seed: int, fix: bool, gap: float, steps: int = 120):
    """The smallest centre spacing of two cars in one through lane over an episode of the rule ego, and the
    positions of every step."""
    from densesumo.env import DenseMergeEnv
    from densesumo.evaluation.policy import make_policy

    ego = make_policy("rule")
    env = DenseMergeEnv(n_vehicles=n, gap_min=gap, control=ego.control, refill_sees_junction=fix)
    try:
        obs, _ = env.reset(seed=seed)
        ego.reset(seed)
        closest, trace = np.inf, []
        for _ in range(steps):
            obs, _, term, trunc, _ = env.step(ego.act(obs, env))
            f = env.state
            for lane in (1, 2):
                x = np.sort(f.x[f.lane == lane])
                if len(x) > 1:
                    closest = min(closest, float(np.diff(x).min()))
            trace.append(np.concatenate([[f.ego.x, f.ego.y], f.x, f.y]))
            if term or trunc:
                break
        return closest, trace
    finally:
        env.close()


def test_the_refill_that_sees_the_junction_never_inserts_a_car_onto_another():
    """docs/fidelity.md, "Known defects": version 3's refill stacks cars in the junction (seed 2000000046, N = 15)
    or inserts one onto the car that has just left the approach (2000000101); ``refill_sees_junction`` keeps every
    through-lane pair at least a car length apart there, and changes nothing where the approach never empties
    (N = 60: the same positions every step)."""
    for seed in (2_000_000_046, 2_000_000_101):
        assert _closest_through_lane_cars(15, seed, fix=False, gap=4.0)[0] < 3.0
        assert _closest_through_lane_cars(15, seed, fix=True, gap=4.0)[0] > 4.0
    plain, fixed = (_closest_through_lane_cars(60, 2_000_000_000, fix=f, gap=0.5, steps=200)[1] for f in (False, True))
    assert len(plain) == len(fixed) and all(np.array_equal(a, b) for a, b in zip(plain, fixed, strict=True))
