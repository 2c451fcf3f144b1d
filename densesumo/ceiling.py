"""The dense-start ceiling: the share of seeds that no ego acting with jerk and steering rate can win.

From its first step the ego brakes as hard as its limits allow (jerk −4 m/s³ from a = 0, no steering); a
seed whose episode still ends in a collision before the ego stands still (within 8 s) is lost to every
such policy: the lane-0 car ahead, or the follower, closes the gap faster than any action can open it (the
dense start: bumper gaps from 0.5 m, IDM drivers braking at up to 9 m/s², an ego whose braking builds at
4 m/s³). Braking is the strongest evasive action of the first second (heading changes are limited to
0.4 rad/s), so ``1 − share`` bounds every policy's success on those seeds (docs/benchmark.md §
"Difficulty fingerprint"). The seeds run on the batched core (:class:`~densesumo.rollout.SlotRollout`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from densesumo.rollout import SlotRollout

BRAKE_STEPS = 40
"""8 s: long enough for any ego to stop from the start's speeds (≤ 2 m/s)."""


@dataclass
class Ceiling:
    episodes: int
    collided: list[int] = field(default_factory=list)
    """The seeds lost to the dense start, sorted."""
    classes: dict[str, int] = field(default_factory=dict)
    """Collision classes (``densesumo.fault``) of those seeds."""

    @property
    def share(self) -> float:
        return len(self.collided) / self.episodes if self.episodes else float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {"episodes": self.episodes, "collide": len(self.collided), "share": self.share,
                "seeds": self.collided, "classes": self.classes}


def brake_action(env) -> np.ndarray:
    """``env``'s action for full jerk-limited braking, no steering (jerk control)."""
    return env.controls_to_action((env.ego_cfg.jerk_mps3[0], 0.0))


class BrakeDriver:
    """Full jerk-limited braking, no steering, until the ego stands still or ``BRAKE_STEPS`` have passed."""

    def __init__(self, k: int, brake_action: np.ndarray) -> None:
        self._action = np.tile(brake_action, (k, 1))
        self._steps = [0] * k

    def start(self, slot: int, seed: int, obs, env) -> None:
        self._steps[slot] = 0

    def actions(self, obs, envs: Sequence[Any]) -> np.ndarray:
        return self._action

    def observe(self, slot: int, obs, reward: float, done: bool, info: dict, env) -> bool:
        self._steps[slot] += 1
        return env.state.ego.v <= 0.0 or self._steps[slot] >= BRAKE_STEPS

    def finish(self, slot: int, seed: int, info: dict, env) -> str | None:
        return info.get("collision_class") or "collision" if info.get("outcome") == "collision" else None


def dense_start_ceiling(seeds: Iterable[int], k: int = 16, **env_kwargs: Any) -> Ceiling:
    """The dense-start ceiling of ``seeds`` in the scenario of ``env_kwargs`` (``DenseMergeEnv``'s arguments)."""
    seeds = list(seeds)
    k = max(1, min(k, len(seeds)))
    env_kwargs = {**env_kwargs, "control": "jerk"}
    with SlotRollout(k, **env_kwargs) as roll:
        env = roll.envs[0]
        brake = brake_action(env)
        hits = {s: c for s, c in roll.run(seeds, BrakeDriver(k, brake)) if c is not None}
    return Ceiling(len(seeds), sorted(hits), dict(Counter(hits.values())))
