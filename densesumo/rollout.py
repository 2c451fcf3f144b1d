"""Seeded episodes on the K slots of one SUMO: the batched core for everything that plays a list of seeds.

:class:`SlotRollout` plays a list of episode seeds of one configuration on a
:class:`~densesumo.vector.DenseMergeVecEnv` of K slots, one ``simulationStep`` for all of them: a slot takes
the next seed as soon as its episode ends (a reset places the scene and needs no SUMO step), and each seed's
episode is, bit for bit, the single env's episode of that seed whatever the other slots play
(``tests/test_rollout.py``). Once the seeds run out, a slot that is done replays its last seed until the
others finish; those extra episodes are not reported.

What drives the egos is a :class:`Driver`: it is told when a slot starts an episode, gives one action per
slot each step (all slots at once, so a neural policy runs one batched forward pass), sees every step's
result and turns an ended episode into its result. The evaluation runner (``densesumo.evaluation``), the
difficulty fingerprint and the dense-start ceiling are such drivers.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from typing import Any, Protocol

import numpy as np

from densesumo.batch import NET_COPIES


class Driver(Protocol):
    """Drives the egos of a :class:`SlotRollout`'s slots."""

    def start(self, slot: int, seed: int, obs: dict[str, np.ndarray], env: Any) -> None:
        """Slot ``slot`` begins episode ``seed``; ``obs`` is its first observation, ``env`` the slot's env.
        Also called for the replays that are not reported, so a driver's per-slot state stays consistent."""

    def actions(self, obs: dict[str, np.ndarray], envs: Sequence[Any]) -> np.ndarray:
        """One action per slot, shape (K, action dims), from the slots' batched observation."""

    def observe(self, slot: int, obs: dict[str, np.ndarray], reward: float, done: bool, info: dict,
                env: Any) -> bool:
        """One slot's step result, before any reset (``env`` still holds the episode, also on its last step).
        Return True to end the episode here; ``done``: the env ended it."""

    def finish(self, slot: int, seed: int, info: dict, env: Any) -> Any:
        """The ended episode's result (what :meth:`SlotRollout.run` yields), before the slot is reset."""


class SlotRollout:
    """K slots of one SUMO playing seeded episodes of one configuration (``env_kwargs`` of the env)."""

    def __init__(self, k: int, **env_kwargs: Any) -> None:
        from densesumo.vector import DenseMergeVecEnv

        if not (isinstance(k, int | np.integer) and 1 <= k <= NET_COPIES):
            raise ValueError(f"k={k!r}: from 1 to {NET_COPIES} slots per SUMO")
        self.k = int(k)
        self.vec = DenseMergeVecEnv(num_envs=self.k, **env_kwargs)

    @property
    def envs(self) -> list[Any]:
        return self.vec.envs

    def run(self, seeds: Iterable[int], driver: Driver) -> Iterator[tuple[int, Any]]:
        """Play every seed once; yield (seed, the driver's result) as each episode ends (not in seed order)."""
        queue = [int(s) for s in seeds][::-1]
        if not queue:
            return
        envs = self.vec.envs
        seed = [0] * self.k
        reported = [False] * self.k
        obs: list[dict[str, np.ndarray]] = [{}] * self.k

        def begin(i: int) -> None:
            if queue:
                seed[i], reported[i] = queue.pop(), True
            else:  # a replay that keeps the slot busy until the others end: not reported
                seed[i] = seed[i] if reported[i] or i == 0 else seed[0]
                reported[i] = False
            obs[i], _ = envs[i].reset(seed=seed[i])
            driver.start(i, seed[i], obs[i], envs[i])

        for i in range(self.k):
            begin(i)
        while any(reported):
            actions = np.asarray(driver.actions(self.vec.stack_obs(obs), envs))
            for i, (o, r, te, tr, info) in enumerate(self.vec.advance(actions)):
                obs[i] = o
                if driver.observe(i, o, r, te or tr, info, envs[i]) or te or tr:
                    if reported[i]:
                        yield seed[i], driver.finish(i, seed[i], info, envs[i])
                    begin(i)

    def close(self) -> None:
        self.vec.close()

    def __enter__(self) -> SlotRollout:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
