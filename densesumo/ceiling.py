"""The dense-start ceiling: the share of seeds that an ego acting with jerk and steering rate (all but) never wins.

From its first step the ego brakes as hard as its limits allow (jerk −4 m/s³ from a = 0, no steering); a
seed whose episode still ends in a collision before the ego stands still (within 8 s) is *collided*: the
lane-0 car ahead, or the follower, closes the gap faster than braking can open it (the dense start: bumper
gaps from 0.5 m, IDM drivers braking at up to 9 m/s², an ego whose braking builds at 4 m/s³). Braking is the
strongest evasive action of the first second along the road (heading changes are limited to 0.4 rad/s), so
these seeds are nearly always lost — not always: steering while braking saves a few (the safety shield wins
2–3 of the ~25 per 500 evaluation seeds; docs/results.md). This is the measure the fingerprint compares with
the authors' traffic (docs/benchmark.md § "Difficulty fingerprint"). The seeds run on the batched core
(:class:`~densesumo.rollout.SlotRollout`).

A seed is lost for certain when the ego starts too close to the lane end to merge at all (:func:`merge_room`):
even on an empty road no control puts its centre into the target lane before its front bumper passes the
end. The ceiling reports those seeds too (``no_room``); ``lost`` is the union of the two.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from densesumo.config import EgoConfig
from densesumo.ego import step_jerk
from densesumo.geometry import bicycle_arc
from densesumo.rollout import SlotRollout
from densesumo.state import EgoState

BRAKE_STEPS = 40
"""8 s: long enough for any ego to stop from the start's speeds (≤ 2 m/s)."""
ROOM_MARGIN_M = 0.05
"""Slack on :func:`merge_room`'s stretch: the argument holds while the course is in [0, π/2); a path that
points a little to the right first (the start's headings reach −0.1 rad) can hold its bumper back by a few cm."""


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
        """Collided or no room to merge, sorted: the seeds a policy does not win (but for the few collided ones
        that steering while braking saves)."""
        return sorted({*self.collided, *self.no_room})

    @property
    def no_room_share(self) -> float:
        return self._of(self.no_room)

    @property
    def lost_share(self) -> float:
        return self._of(self.lost)

    def _of(self, seeds: list[int]) -> float:
        return len(seeds) / self.episodes if self.episodes else float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {"episodes": self.episodes, "collide": len(self.collided), "share": self.share,
                "seeds": self.collided, "classes": self.classes, "no_room": self.no_room,
                "no_room_share": self.no_room_share, "lost": self.lost, "lost_share": self.lost_share}


def merge_room(ego: EgoState, road, cfg: EgoConfig, half_length_m: float, dt_s: float, steps: int) -> bool:
    """Whether an ego starting in state ``ego`` may put its centre into the target lane within ``steps``
    steps of ``dt_s`` before its front bumper passes the lane end, on an empty road (docs/benchmark.md,
    "No room to merge"). False only where no control can.

    The manoeuvre that turns the most by every distance travelled: steer towards the target lane at the
    largest rate and brake as hard as the limits allow until the wheels reach full lock (standing still if it
    stops first), then drive on at full lock. Within a step the bicycle's path depends on its steering angle
    only; this ego turns its wheels as fast as any and covers every distance as late as any, so at every
    distance ``s`` along its path its steering angle, heading and course are the largest any control allows:
    while the course stays in [0, π/2) every other path has its front bumper no less far along the road and
    its centre no nearer the target lane at ``s``. If this path merges at a step's end before its bumper
    passes the end, there is room. Otherwise every path has a stretch, at least this path's from
    ``s_dead`` (its bumper passes the end) to ``s_merge`` (its centre reaches the target lane), on which no
    step may end (the env checks failures at a step's end); room remains only if one step can be longer
    than that stretch (:func:`_longest_step`, with :data:`ROOM_MARGIN_M` of slack). Seeds neither way count
    as having room: a seed is called lost only where it is."""
    j_min, j_max = cfg.jerk_mps3
    rate, lock = cfg.steer_rate_radps[1], cfg.steer_rad[1]

    def merged(y: float) -> bool:
        return road.lane_of_y(y) == road.target_lane

    def dead(x: float, y: float, psi: float) -> bool:
        return not merged(y) and x + half_length_m * math.cos(psi) > road.deadend_x

    s, travelled = ego, 0.0
    s_dead = None
    for _ in range(steps):
        nxt = step_jerk(s, j_min if s.delta < lock else j_max, rate, dt_s, cfg)
        if s_dead is None and merged(nxt.y):
            return True  # this path merges at a step's end, nothing passed
        if s_dead is None and dead(*_along(s, nxt, dt_s, cfg)):
            s_dead = travelled + _crossing(s, nxt, dt_s, cfg, dead)
        if merged(nxt.y):
            s_merge = travelled + _crossing(s, nxt, dt_s, cfg, lambda x, y, psi: merged(y))
            return s_merge - s_dead < _longest_step(ego, cfg, s_dead, dt_s) + ROOM_MARGIN_M
        travelled, s = travelled + _distance(s.v, nxt.a, dt_s), nxt
        if s.psi + math.atan(cfg.l_rear_m / (cfg.l_front_m + cfg.l_rear_m) * math.tan(s.delta)) >= math.pi / 2:
            break  # beyond what the argument covers
    return True  # not known to be lost


def _along(s: EgoState, nxt: EgoState, t: float, cfg: EgoConfig) -> tuple[float, float, float]:
    """Where the step from ``s`` (with ``nxt``'s acceleration and steering) has the ego after ``t``: x, y, ψ."""
    return bicycle_arc(s.x, s.y, s.psi, s.v, nxt.a, nxt.delta, t, cfg.l_rear_m, cfg.l_front_m)[:3]


def _distance(v: float, a: float, t: float) -> float:
    """The distance a bicycle at speed ``v`` covers in ``t`` at acceleration ``a``, stopping rather than reversing."""
    return v * t + 0.5 * a * t * t if v + a * t >= 0.0 else (v * v / (-2.0 * a) if a < 0.0 else 0.0)


def _crossing(s: EgoState, nxt: EgoState, dt_s: float, cfg: EgoConfig, hit) -> float:
    """The distance into the step from ``s`` at which ``hit(x, y, ψ)`` first holds, given that it holds at the
    step's end and, once it holds, goes on holding (bisection on the time to a nanosecond)."""
    lo, hi = 0.0, dt_s
    while hi - lo > 1e-9:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if hit(*_along(s, nxt, mid, cfg)) else (mid, hi)
    return _distance(s.v, nxt.a, hi)


def _longest_step(ego: EgoState, cfg: EgoConfig, distance_m: float, dt_s: float) -> float:
    """An upper bound on one step's length for an ego that has covered no more than ``distance_m`` from
    ``ego``: its speed is at most √(v₀² + 2·a_max·d) (an ego may stop, build its acceleration up, then launch,
    so the jerk limit bounds nothing tighter), and the step adds at most a_max·dt²/2."""
    a_max = cfg.accel_mps2[1]
    return math.sqrt(ego.v ** 2 + 2.0 * a_max * distance_m) * dt_s + 0.5 * a_max * dt_s ** 2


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
