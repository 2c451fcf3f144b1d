"""The dense-start ceiling: the share of seeds that no ego acting with jerk and steering rate can win.

From its first step the ego brakes as hard as its limits allow (jerk −4 m/s³ from a = 0, no steering); a
seed whose episode still ends in a collision before the ego stands still (within 8 s) is lost to every
such policy: the lane-0 car ahead, or the follower, closes the gap faster than any action can open it (the
dense start: bumper gaps from 0.5 m, IDM drivers braking at up to 9 m/s², an ego whose braking builds at
4 m/s³). Braking is the strongest evasive action of the first second (heading changes are limited to
0.4 rad/s), so ``1 − share`` bounds every policy's success on those seeds (docs/benchmark.md §
"Difficulty fingerprint"). The seeds run on the batched core (:class:`~densesumo.rollout.SlotRollout`).

A seed is lost in a second way when the ego starts too close to the lane end to merge at all
(:func:`merge_room`): even on an empty road no control puts its centre into the target lane before its
front bumper passes the end. The ceiling reports those seeds too (``no_room``); the union of the two is the
share of seeds that no policy can win (``lost``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from densesumo.config import EgoConfig
from densesumo.ego import step_jerk
from densesumo.episode import road_failures
from densesumo.rollout import SlotRollout
from densesumo.state import EgoState

BRAKE_STEPS = 40
"""8 s: long enough for any ego to stop from the start's speeds (≤ 2 m/s)."""


@dataclass
class Ceiling:
    episodes: int
    collided: list[int] = field(default_factory=list)
    """The seeds lost to the dense start, sorted."""
    classes: dict[str, int] = field(default_factory=dict)
    """Collision classes (``densesumo.fault``) of those seeds."""
    no_room: list[int] = field(default_factory=list)
    """The seeds whose ego starts too close to the lane end to merge at all (:func:`merge_room`), sorted."""

    @property
    def share(self) -> float:
        """The share of seeds lost to the dense start (collided): the fingerprint's ceiling."""
        return self._of(self.collided)

    @property
    def lost(self) -> list[int]:
        """The seeds no policy can win: collided or no room to merge, sorted."""
        return sorted({*self.collided, *self.no_room})

    @property
    def lost_share(self) -> float:
        return self._of(self.lost)

    def _of(self, seeds: list[int]) -> float:
        return len(seeds) / self.episodes if self.episodes else float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {"episodes": self.episodes, "collide": len(self.collided), "share": self.share,
                "seeds": self.collided, "classes": self.classes, "no_room": self.no_room,
                "no_room_share": self._of(self.no_room), "lost": self.lost, "lost_share": self.lost_share}


def merge_room(ego: EgoState, road, cfg: EgoConfig, half_length_m: float, dt_s: float, steps: int) -> bool:
    """Whether an ego starting in state ``ego`` can put its centre into the target lane within ``steps``
    steps of ``dt_s`` before its front bumper passes the lane end, on an empty road (docs/benchmark.md,
    "Difficulty fingerprint").

    Answered by one manoeuvre that is the best any control can do: steer towards the target lane at the
    largest rate, brake as hard as the limits allow until the wheels reach full lock (standing still if it
    stops first), then drive on at full lock. Within a step the bicycle's path depends on its steering angle
    only, never on its speed; this ego turns its wheels as fast as any can and covers every distance along
    its path as late as any can, so at every distance travelled its steering angle, hence its heading ψ and
    the course ψ + β of its centre, is the largest any control allows. While ψ + β < π/2 that gives every
    point of its path the largest lateral progress and the least progress along the road (its front bumper
    x + l·cos ψ included) of any path: if it cannot merge, no ego can."""
    j_min, j_max = cfg.jerk_mps3
    rate, lock = cfg.steer_rate_radps[1], cfg.steer_rad[1]
    s = ego
    for _ in range(steps):
        s = step_jerk(s, j_min if s.delta < lock else j_max, rate, dt_s, cfg)
        if road.lane_of_y(s.y) == road.target_lane:
            return True
        deadend, offroad = road_failures(s.x, s.y, s.psi, 0, road, half_length_m)
        if deadend or offroad:
            return False
    return False


def env_merge_room(env) -> bool:
    """:func:`merge_room` of ``env``'s episode as it starts (call it right after ``reset``)."""
    model = env.world.model
    return merge_room(env.state.ego, env.road, env.ego_cfg, model.vehicle_length_m / 2.0, model.dt_s,
                      round(env.scenario.timeout_s / model.dt_s))


def brake_action(env) -> np.ndarray:
    """``env``'s action for full jerk-limited braking, no steering (jerk control)."""
    return env.controls_to_action((env.ego_cfg.jerk_mps3[0], 0.0))


class BrakeDriver:
    """Full jerk-limited braking, no steering, until the ego stands still or ``BRAKE_STEPS`` have passed."""

    def __init__(self, k: int, brake_action: np.ndarray) -> None:
        self._action = np.tile(brake_action, (k, 1))
        self._steps = [0] * k
        self.no_room: set[int] = set()
        """The seeds started so far whose ego has no room to merge (:func:`merge_room`)."""

    def start(self, slot: int, seed: int, obs, env) -> None:
        self._steps[slot] = 0
        if not env_merge_room(env):
            self.no_room.add(seed)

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
        driver = BrakeDriver(k, brake_action(env))
        hits = {s: c for s, c in roll.run(seeds, driver) if c is not None}
    return Ceiling(len(seeds), sorted(hits), dict(Counter(hits.values())), sorted(driver.no_room & set(seeds)))
