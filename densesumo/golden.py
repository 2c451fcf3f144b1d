"""Golden trajectory hashes: what "the same episodes" means, as numbers a test compares.

Each case plays a few seeded episodes with seeded random actions (the same action for the same episode seed
and step, whichever env or slot plays it) and hashes every observation, reward, end flag and outcome. A
refactor keeps every hash; a change of the benchmark changes them and ``BENCHMARK_VERSION`` with them
(``tests/golden_hashes.json``, printed by ``python tools/golden_hashes.py``). The vector-env case plays the
single env's seeds on slots of one SUMO and must give the single env's hash.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from typing import Any

import numpy as np

from densesumo.experiments import STOP_AND_GO

SEEDS = (101, 102, 103, 104)
MAX_STEPS = 120
"""Steps per episode at most: enough for merges, collisions and stop-and-go phases."""

CASES: dict[str, dict[str, Any]] = {
    "single-e1-direct": dict(stop_and_go=STOP_AND_GO["E1"], control="direct"),
    "single-e2-direct": dict(stop_and_go=STOP_AND_GO["E2"], drivers="aggressive", control="direct"),
    "single-e1-jerk": dict(stop_and_go=STOP_AND_GO["E1"], control="jerk"),
    "single-e2-jerk-2lanes": dict(lanes=2, stop_and_go=STOP_AND_GO["E2"], control="jerk"),
    "single-e1-lanechange-duration": dict(stop_and_go=STOP_AND_GO["E1"], control="direct", lane_change_rate_per_s=0.2,
                                          sumo_extra_args=("--lanechange.duration", "3")),
}
VECTOR_OF = {"vector-e2-jerk-2lanes": "single-e2-jerk-2lanes", "vector-e1-lanechange-duration":
             "single-e1-lanechange-duration"}
"""Vector-env cases (K = 3 slots) and the single-env case whose hash each must equal."""


def action(space, seed: int, step: int) -> np.ndarray:
    """The seeded random action of (episode seed, step), uniform in ``space``."""
    return np.random.default_rng([seed, step]).uniform(space.low, space.high).astype(np.float32)


def env_kwargs(case: str) -> dict[str, Any]:
    from densesumo.config import SumoConfig

    kw = dict(CASES[case])
    extra = kw.pop("sumo_extra_args", ())
    if extra:
        kw["sumo"] = SumoConfig(extra_args=tuple(extra))
    return kw


class _Digest:
    def __init__(self) -> None:
        self.h = hashlib.sha256()

    def obs(self, obs: dict[str, np.ndarray]) -> None:
        self.h.update(np.ascontiguousarray(obs["grid"]).tobytes())
        self.h.update(np.ascontiguousarray(obs["ego"]).tobytes())

    def step(self, obs, reward: float, done: bool, info: dict) -> None:
        self.obs(obs)
        self.h.update(np.float64(reward).tobytes() + bytes([done]) + str(info.get("outcome")).encode())


def single_env_hash(case: str, seeds=SEEDS) -> str:
    """The case's hash on the single env."""
    from densesumo.env import DenseMergeEnv

    env = DenseMergeEnv(**env_kwargs(case))
    digests = []
    try:
        for s in seeds:
            d = _Digest()
            obs, _ = env.reset(seed=s)
            d.obs(obs)
            for n in range(MAX_STEPS):
                obs, r, te, tr, info = env.step(action(env.action_space, s, n))
                d.step(obs, r, te or tr, info)
                if te or tr:
                    break
            digests.append(d.h.hexdigest())
    finally:
        env.close()
    return hashlib.sha256("".join(digests).encode()).hexdigest()


class _HashDriver:
    def __init__(self, k: int, space) -> None:
        self.space, self.seed, self.n, self.d = space, [0] * k, [0] * k, [_Digest() for _ in range(k)]

    def start(self, slot, seed, obs, env) -> None:
        self.seed[slot], self.n[slot], self.d[slot] = seed, 0, _Digest()
        self.d[slot].obs(obs)

    def actions(self, obs, envs) -> np.ndarray:
        return np.stack([action(self.space, s, n) for s, n in zip(self.seed, self.n, strict=True)])

    def observe(self, slot, obs, reward, done, info, env) -> bool:
        self.d[slot].step(obs, reward, done, info)
        self.n[slot] += 1
        return self.n[slot] >= MAX_STEPS

    def finish(self, slot, seed, info, env) -> str:
        return self.d[slot].h.hexdigest()


def vector_env_hash(case: str, seeds=SEEDS, k: int = 3) -> str:
    """The single-env case ``VECTOR_OF[case]`` played on ``k`` slots of one SUMO."""
    from densesumo.rollout import SlotRollout

    with SlotRollout(k, **env_kwargs(VECTOR_OF[case])) as roll:
        got = dict(roll.run(seeds, _HashDriver(k, roll.envs[0].action_space)))
    return hashlib.sha256("".join(got[s] for s in seeds).encode()).hexdigest()


def all_hashes(progress: Callable[[str], None] | None = None) -> dict[str, str]:
    out = {}
    for case in CASES:
        out[case] = single_env_hash(case)
        if progress:
            progress(f"{case}: {out[case]}")
    for case in VECTOR_OF:
        out[case] = vector_env_hash(case)
        if progress:
            progress(f"{case}: {out[case]}")
    return out
