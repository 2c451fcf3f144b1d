"""The batched core for seed lists (densesumo.rollout): each seed's episode is the single env's, bit for bit."""

import hashlib

import numpy as np
import pytest

from densesumo.ceiling import dense_start_ceiling
from densesumo.env import DenseMergeEnv
from densesumo.rollout import SlotRollout

KW = dict(n_vehicles=30, stop_and_go=0.5, drivers="mixed")


def actions_of(seed: int, step: int) -> np.ndarray:
    """A seeded random action per (episode, step): the same whichever slot plays the episode."""
    return np.random.default_rng([seed, step]).uniform(-1, 1, 2).astype(np.float32)


class Recorder:
    def __init__(self, k):
        self.seed, self.step, self.h = [0] * k, [0] * k, [None] * k

    def start(self, slot, seed, obs, env):
        self.seed[slot], self.step[slot] = seed, 0
        self.h[slot] = hashlib.sha256(obs["grid"].tobytes() + obs["ego"].tobytes())

    def actions(self, obs, envs):
        return np.stack([actions_of(s, n) for s, n in zip(self.seed, self.step, strict=True)])

    def observe(self, slot, obs, reward, done, info, env):
        self.step[slot] += 1
        self.h[slot].update(obs["grid"].tobytes() + obs["ego"].tobytes())
        return self.step[slot] >= 60  # the driver may end an episode itself

    def finish(self, slot, seed, info, env):
        return self.h[slot].hexdigest(), info.get("outcome"), self.step[slot]


def single_env(seed: int):
    env = DenseMergeEnv(**KW)
    try:
        obs, _ = env.reset(seed=seed)
        h = hashlib.sha256(obs["grid"].tobytes() + obs["ego"].tobytes())
        for n in range(60):
            obs, _, term, trunc, info = env.step(actions_of(seed, n))
            h.update(obs["grid"].tobytes() + obs["ego"].tobytes())
            if term or trunc:
                return h.hexdigest(), info["outcome"], n + 1
        return h.hexdigest(), None, 60
    finally:
        env.close()


def test_each_seed_plays_the_single_envs_episode_whatever_slot_and_neighbours():
    seeds = [7, 8, 9, 10, 11, 12, 13]  # more seeds than slots: slots take new seeds as theirs end
    with SlotRollout(3, **KW) as roll:
        got = dict(roll.run(seeds, Recorder(3)))
    assert sorted(got) == seeds  # every seed once, the replays that fill idle slots not reported
    for s in (7, 11, 13):
        assert got[s] == single_env(s)
    with SlotRollout(2, **KW) as roll:  # another layout, the same episodes
        assert dict(roll.run(seeds[::-1], Recorder(2))) == got


def test_rollout_refuses_a_bad_slot_count():
    with pytest.raises(ValueError, match="slots per SUMO"):
        SlotRollout(0, **KW)


@pytest.mark.slow
def test_dense_start_ceiling_on_the_batched_core_equals_the_single_env():
    seeds = [2_000_000_000 + k for k in range(40)]
    c = dense_start_ceiling(seeds, k=8, stop_and_go=0.0, drivers="mixed")
    env = DenseMergeEnv(stop_and_go=0.0, drivers="mixed")
    brake = env.controls_to_action((env.ego_cfg.jerk_mps3[0], 0.0))
    lost = []
    try:
        for s in seeds:
            env.reset(seed=s)
            for _ in range(40):
                _, _, term, trunc, info = env.step(brake)
                if term or trunc or env.state.ego.v <= 0.0:
                    break
            if info.get("outcome") == "collision":
                lost.append(s)
    finally:
        env.close()
    assert c.collided == lost and c.episodes == 40 and lost  # some seeds are lost at this density
