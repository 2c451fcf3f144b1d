"""K scenarios in one SUMO (issue 10): each slot's episode is the single env's, bit for bit."""

import numpy as np
import pytest

from densesumo.batch import BatchWorld
from densesumo.config import ScenarioConfig
from densesumo.net import load_geometry
from densesumo.world import World


def frames_equal(a, b) -> bool:
    return (a.ego == b.ego and a.step == b.step and a.outcome == b.outcome and a.min_distance_m == b.min_distance_m
            and all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("idx", "x", "y", "psi", "v", "lane",
                                                                         "yielding")))


ROAD = load_geometry(3)


def drive(f) -> tuple[float, float]:
    """A closed-loop ego (jerk, steering rate): 1 m/s, turning into the target lane after 3 s — a merge
    attempt that makes the drivers react, so the traffic around it depends on every detail of the past."""
    e = f.ego
    jerk = float(np.clip((np.clip(0.8 * (1.0 - e.v), -3.0, 2.0) - e.a) / 0.2, -4.0, 2.0))
    y_ref = ROAD.lane_center_y[1] if f.step > 15 else ROAD.lane_center_y[0]
    steer = np.clip(2.0 * (np.clip(0.5 * (y_ref - e.y), -0.3, 0.3) - e.psi), -0.6, 0.6)
    return jerk, float(np.clip((steer - e.delta) / 0.2, -0.4, 0.4))


def single_episode(cfg, seed, n):
    w = World(cfg)
    try:
        frames = [w.reset(seed)]
        while not frames[-1].outcome and len(frames) <= n:
            frames.append(w.step(drive(frames[-1])))
        return frames
    finally:
        w.close()


@pytest.mark.parametrize("stop_and_go, others_apart", [(0.0, False), (0.5, False), (0.0, True), (0.0, "sometimes")])
def test_a_slot_plays_the_single_envs_episode_whatever_the_others_do(stop_and_go, others_apart):
    # others_apart: the other slots run with settings the drivers layer cannot share with the target's (their
    # own group of the step: the target's streams are gathered and handed back on their own); "sometimes":
    # each of their episodes draws which, so the groups change from step to step
    cfg = ScenarioConfig(stop_and_go=stop_and_go)
    apart = cfg.replace(lane_change_gap_m=cfg.lane_change_gap_m + 2.0)
    pick = np.random.default_rng(5)

    def theirs():
        return apart if others_apart is True or (others_apart and pick.random() < 0.5) else cfg
    seeds, n = (33, 36), 110  # merges with drivers yielding (E1: two successes; E2: a success, a collision)
    expected = [single_episode(cfg, s, n) for s in seeds]
    b = BatchWorld(4, cfg)
    try:
        target = 2  # copy 2 of the net: 400 m beside copy 0
        other = np.random.default_rng(1)
        frames = [b.reset(i, s, None if i == target else theirs()) for i, s in enumerate((11, 12, seeds[0], 13))]
        got, episode, next_seed, other_resets = [[frames[target]]], 0, 100, 0
        while True:
            ctrl = other.uniform([-4.0, -0.25], [2.0, 0.3], (4, 2))
            ctrl[target] = drive(frames[target])
            frames = b.step(ctrl)
            got[episode].append(frames[target])
            for i, f in enumerate(frames):  # the others reset at all sorts of times, between two steps
                if i != target and (f.outcome or other.random() < 0.06):
                    frames[i], next_seed = b.reset(i, next_seed, theirs()), next_seed + 1
                    other_resets += 1
            if len(got[episode]) == len(expected[episode]):  # the target's episode is over: its next one
                episode += 1
                if episode == len(seeds):
                    break
                frames[target] = b.reset(target, seeds[episode])
                got.append([frames[target]])
    finally:
        b.close()
    assert other_resets > 10  # the other slots did reset, at all sorts of times
    assert sum(len(e) for e in expected) > 120  # long episodes: the traffic had time to interact …
    assert sum(f.yielding.any() for e in expected for f in e) > 40  # … and drivers yielded to the ego
    for exp, g in zip(expected, got, strict=True):
        assert len(exp) == len(g)
        assert all(frames_equal(a, c) for a, c in zip(exp, g, strict=True))


def test_bad_slot_counts_and_misuse_are_refused():
    with pytest.raises(ValueError, match="from 1 to 16"):
        BatchWorld(17)
    with pytest.raises(ValueError, match="k=0"):
        BatchWorld(0)
    b = BatchWorld(2)
    try:
        with pytest.raises(RuntimeError, match="stepped by its BatchWorld"):
            b.slots[0].step((0.0, 0.0))
        with pytest.raises(RuntimeError, match="reset"):
            b.step(np.zeros((2, 2)))  # nothing started yet
        frames = [b.reset(0, 1), b.reset(1, 2)]
        with pytest.raises(ValueError, match="3 rows for 2 slots"):
            b.step(np.zeros((3, 2)))
        assert frames[0].ego.x != frames[1].ego.x or frames[0].ego.y != frames[1].ego.y  # two scenes
        snap = b.slots[1].snapshot()
        assert all(i.startswith("s1e1.") for i in snap.vehicles.id)  # its own vehicles, in its own frame
        assert snap.vehicles.y.min() > -10.0
    finally:
        b.close()


ENDS = ("outcome", "strict_success", "paper_success", "relaxed_success", "time_to_merge", "min_distance",
        "max_yield_decel", "n_yielders", "collision_class", "episode_seed", "steps")


def _ends(info: dict, i: int | None = None) -> tuple:
    """An episode's final figures from a single env's info, or from slot ``i`` of a vector env's batched one."""
    if i is None:
        return tuple(info.get(k) for k in ENDS)
    out = []
    for k in ENDS:
        v = info[k][i] if k in info and info[f"_{k}"][i] else None
        out.append(v.item() if isinstance(v, np.generic) else v)
    return tuple(out)


def test_the_vector_env_slots_play_the_single_envs_episodes():
    """DenseMergeVec-v0 slot i seeded s + i is DenseMergeEnv seeded s + i: observations, rewards, ends,
    final observations, and the episodes after autoreset (gymnasium's same-step mode)."""
    import gymnasium as gym

    import densesumo
    from densesumo.env import DenseMergeEnv

    k, n, seed = 8, 100, 500
    kwargs = {"stop_and_go": 0.5, "n_vehicles": 40}
    acts = np.random.default_rng(3).uniform(-1, 1, (n, k, 2)).astype(np.float32)
    acts[..., 0] = np.abs(acts[..., 0])  # mostly accelerating: episodes end soon, slots reset often
    v = gym.make_vec(densesumo.VEC_ENV_ID, num_envs=k, **kwargs)
    try:
        obs, _ = v.reset(seed=seed)
        log = [[("reset", obs["grid"][i].copy(), obs["ego"][i].copy())] for i in range(k)]
        for t in range(n):
            obs, r, te, tr, info = v.step(acts[t])
            for i in range(k):
                if te[i] or tr[i]:
                    assert info["_final_obs"][i]
                    last = info["final_obs"][i]
                    log[i].append(("step", last["grid"].copy(), last["ego"].copy(), r[i], te[i], tr[i], acts[t, i],
                                   _ends(info["final_info"], i)))
                    log[i].append(("reset", obs["grid"][i].copy(), obs["ego"][i].copy()))
                else:
                    log[i].append(("step", obs["grid"][i].copy(), obs["ego"][i].copy(), r[i], te[i], tr[i], acts[t, i],
                                   None))
        with pytest.raises(ValueError, match=r"expected shape \(8, 2\)"):
            v.step(acts[0, :2])
    finally:
        v.close()
    for i in range(k):
        assert sum(e[0] == "reset" for e in log[i]) >= 3  # several episodes per slot
        env = DenseMergeEnv(**kwargs)
        try:
            for j, entry in enumerate(log[i]):
                if entry[0] == "reset":
                    o, _ = env.reset(seed=seed + i) if j == 0 else env.reset()
                    got = (o["grid"], o["ego"])
                else:
                    o, r, te, tr, info = env.step(entry[6])
                    got = (o["grid"], o["ego"], r, te, tr)
                    assert (r, te, tr) == entry[3:6]
                    if entry[7] is not None:  # the episode's final info: outcome, success rules, metrics
                        assert _ends(info) == entry[7]
                assert np.array_equal(got[0], entry[1]) and np.array_equal(got[1], entry[2])
        finally:
            env.close()


def test_the_vector_env_meets_gymnasiums_vector_api():
    """What gymnasium's env checker asks of a single env, asked of the vector env (gymnasium has no vector
    checker): spaces, return types, seeding determinism, fresh arrays, autoreset mode, closing."""
    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    import densesumo

    k = 3
    v = gym.make_vec(densesumo.VEC_ENV_ID, num_envs=k, n_vehicles=30)
    try:
        assert v.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP and v.num_envs == k
        assert v.action_space.shape == (k, 2) and v.single_action_space.shape == (2,)
        o1, info = v.reset(seed=7)
        assert o1 in v.observation_space and isinstance(info, dict) and list(info["episode_seed"]) == [7, 8, 9]
        o2, _ = v.reset(seed=7)  # the same seed, the same first observations
        assert all(np.array_equal(o1[key], o2[key]) for key in o1)
        a = v.action_space.sample()
        obs, r, te, tr, info = v.step(a)
        assert obs in v.observation_space and r.shape == (k,) and r.dtype == np.float64
        assert te.dtype == np.bool_ and tr.dtype == np.bool_ and isinstance(info, dict)
        before = {key: val.copy() for key, val in obs.items()}
        v.step(a)
        assert all(np.array_equal(before[key], obs[key]) for key in obs)  # returned arrays are not reused
        with pytest.raises(ValueError, match="2 seeds for 3 envs"):
            v.reset(seed=[1, 2])
    finally:
        v.close()


def _same_infos(a, b) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same_infos(a[k], b[k]) for k in a)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    return all(x == y for x, y in zip(a.tolist(), b.tolist(), strict=True))


def test_the_vector_infos_are_gymnasiums():
    """``batch_infos`` sets the keys every slot has in one go: the same arrays, dtypes and masks as gymnasium's
    ``_add_info`` slot by slot, for plain values, nested dicts, outcomes (None / str) and keys only some have."""
    from densesumo.vector import DenseMergeVecEnv

    v = DenseMergeVecEnv.__new__(DenseMergeVecEnv)  # batch_infos needs no simulation
    v.num_envs = 3
    infos = [
        {"reward_terms": {"a": 0.5, "b": -1.0}, "outcome": None, "steps": 4, "flag": True},
        {"reward_terms": {"a": 1.5, "b": 0.0}, "outcome": "success", "steps": 9, "flag": False, "m": 2.5},
        {"reward_terms": {"a": 2.0, "b": 3.0, "c": 1.0}, "outcome": None, "steps": 1, "flag": True},
    ]
    folded: dict = {}
    for i, info in enumerate(infos):
        folded = v._add_info(folded, info, i)
    assert _same_infos(v.batch_infos(infos), folded)
    same = [{"outcome": None, "x": float(i)} for i in range(3)]
    mixed = [{"terms": {"t": 0.0}, "outcome": None}, {"terms": {"t": 100}, "outcome": "success"},
             {"terms": {"t": 1.0}, "outcome": "timeout"}]  # the same keys; an int among floats, None among str
    for case in (same, mixed):
        folded = {}
        for i, info in enumerate(case):
            folded = v._add_info(folded, info, i)
        assert _same_infos(v.batch_infos(case), folded)


@pytest.mark.parametrize("sizes", [[3, 1, 4], [2, 0, 5, 0], [0, 0], [6]])
def test_each_slots_largest_element(sizes):
    from densesumo.state import Slots

    rng = np.random.default_rng(len(sizes))
    parts = [rng.normal(size=n) for n in sizes]
    got = Slots(sizes).max(np.concatenate(parts))
    assert got.tolist() == [p.max() if len(p) else -np.inf for p in parts]


def test_a_closed_vector_env_says_so():
    import gymnasium as gym
    import pytest

    import densesumo

    v = gym.make_vec(densesumo.VEC_ENV_ID, num_envs=2, n_vehicles=10)
    v.reset(seed=0)
    v.close()
    with pytest.raises(RuntimeError, match="closed"):
        v.step(np.zeros((2, 2), dtype=np.float32))
    with pytest.raises(RuntimeError, match="closed"):
        v.reset(seed=1)
