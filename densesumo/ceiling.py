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

A third bound is measured rather than proven (:func:`boxed_in`): the lane-0 cars ahead of the ego queue at the
lane end, and an ego that starts right behind one of them cannot turn out before it touches it, even with the
queue leaving it the most room it ever does (docs/benchmark.md, "Boxed in").
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from densesumo.config import EgoConfig
from densesumo.ego import step_jerk
from densesumo.episode import OFFROAD_M
from densesumo.geometry import bicycle_arc, circle_gap, circle_layout
from densesumo.rollout import SlotRollout
from densesumo.state import EgoState

BRAKE_STEPS = 40
"""8 s: long enough for any ego to stop from the start's speeds (≤ 2 m/s)."""
QUEUE_SAMPLES = 8
"""Points a step at which :func:`queue_clearance` measures (≤ 8 cm apart at the path's speeds): the smallest
clearance over them is no smaller than the path's own, so the sampling errs towards room."""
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
    def merged(y: float) -> bool:
        return road.lane_of_y(y) == road.target_lane

    def dead(x: float, y: float, psi: float) -> bool:
        return not merged(y) and x + half_length_m * math.cos(psi) > road.deadend_x

    s_dead = None
    for s, nxt, travelled in turning_path(ego, cfg, dt_s, steps):
        if s_dead is None and merged(nxt.y):
            return True  # this path merges at a step's end, nothing passed
        if s_dead is None and dead(*_along(s, nxt, dt_s, cfg)):
            s_dead = travelled + _crossing(s, nxt, dt_s, cfg, dead)
        if merged(nxt.y):
            s_merge = travelled + _crossing(s, nxt, dt_s, cfg, lambda x, y, psi: merged(y))
            return s_merge - s_dead < _longest_step(ego, cfg, s_dead, dt_s) + ROOM_MARGIN_M
    return True  # not known to be lost


def turning_path(ego: EgoState, cfg: EgoConfig, dt_s: float, steps: int) -> Iterator[tuple[EgoState, EgoState, float]]:
    """The steps of the path that turns the most by every distance travelled (:func:`merge_room`): each step's
    start and end state and the distance covered before it; it stops after ``steps`` steps or once its course
    reaches π/2 (beyond what the argument covers)."""
    j_min, j_max = cfg.jerk_mps3
    rate, lock = cfg.steer_rate_radps[1], cfg.steer_rad[1]
    s, travelled = ego, 0.0
    for _ in range(steps):
        nxt = step_jerk(s, j_min if s.delta < lock else j_max, rate, dt_s, cfg)
        yield s, nxt, travelled
        travelled, s = travelled + _distance(s.v, nxt.a, dt_s), nxt
        if s.psi + math.atan(cfg.l_rear_m / (cfg.l_front_m + cfg.l_rear_m) * math.tan(s.delta)) >= math.pi / 2:
            return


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


def queue_clearance(ego: EgoState, queue_x: np.ndarray, queue_y: np.ndarray, out: Callable[[float], bool],
                    cfg: EgoConfig, length_m: float, width_m: float, dt_s: float, steps: int) -> float:
    """The smallest clearance (m between the 3-circle outlines, negative where they overlap) between the
    :func:`turning_path` from ``ego`` and cars standing at (``queue_x``, ``queue_y``) with heading 0, until the
    path's centre is ``out`` (a test of its y), measured at :data:`QUEUE_SAMPLES` points a step; inf if there are
    no cars. Against standing cars ahead that the ego must pass on their left, no path does better: at every
    distance travelled every other one is no farther left and no less far along the road (:func:`merge_room`)."""
    queue_x, queue_y = np.asarray(queue_x, dtype=np.float64), np.asarray(queue_y, dtype=np.float64)
    if not len(queue_x):
        return math.inf
    standing = np.zeros(len(queue_x))
    best = math.inf
    for s, nxt, _ in turning_path(ego, cfg, dt_s, steps):
        for t in np.linspace(0.0, dt_s, QUEUE_SAMPLES + 1)[1:]:
            x, y, psi = _along(s, nxt, float(t), cfg)
            if out(y):
                return best
            best = min(best, float(circle_gap(x, y, psi, queue_x, queue_y, standing, length_m, width_m).min()))
    return best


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


@dataclass
class Queue:
    """The lane-0 cars that start ahead of the ego, in their order along the road (nearest first), over an
    episode: how far along the road each gets, its rightmost and leftmost centre, and the widest bumper gap
    that ever opens between two of them or between the front one and the lane end."""

    far_x: np.ndarray
    right_y: np.ndarray
    left_y: np.ndarray
    widest_gap_m: float = -math.inf

    def watch(self, x: np.ndarray, y: np.ndarray, length_m: float, deadend_x: float) -> None:
        """Take in where the cars are now (nan: not seen)."""
        seen = ~np.isnan(x)
        self.far_x[seen] = np.maximum(self.far_x[seen], x[seen])  # (nobody reverses: far_x is where each is)
        self.right_y[seen] = np.minimum(self.right_y[seen], y[seen])
        self.left_y[seen] = np.maximum(self.left_y[seen], y[seen])
        ends = np.append(self.far_x, deadend_x + length_m / 2.0)
        self.widest_gap_m = max(self.widest_gap_m, float((np.diff(ends) - length_m).max(initial=-math.inf)))


class QueueDriver(BrakeDriver):
    """Full braking for the whole episode, watching the lane-0 cars that start ahead of the ego (:class:`Queue`):
    they queue at the lane end and keep their lane, and none of them ever sees the ego behind it, so where
    they go does not depend on what the ego does."""

    def __init__(self, k: int, brake_action: np.ndarray) -> None:
        super().__init__(k, brake_action)
        self._start: list[EgoState | None] = [None] * k
        self._idx: list[np.ndarray] = [np.empty(0, dtype=np.int64)] * k
        self._queue: list[Queue | None] = [None] * k

    def start(self, slot: int, seed: int, obs, env) -> None:
        super().start(slot, seed, obs, env)
        f = env.state
        ahead = np.flatnonzero((f.lane == 0) & (f.x > f.ego.x))
        ahead = ahead[np.argsort(f.x[ahead])]
        self._start[slot], self._idx[slot] = f.ego, f.idx[ahead].copy()
        self._queue[slot] = Queue(f.x[ahead].copy(), f.y[ahead].copy(), f.y[ahead].copy())
        self._watch(slot, env)

    def _watch(self, slot: int, env) -> None:
        f = env.state
        at = {int(i): j for j, i in enumerate(f.idx)}
        rows = np.array([at.get(int(i), -1) for i in self._idx[slot]], dtype=np.int64)
        seen = rows >= 0
        x, y = np.full(len(rows), np.nan), np.full(len(rows), np.nan)
        x[seen], y[seen] = f.x[rows[seen]], f.y[rows[seen]]
        self._queue[slot].watch(x, y, env.world.model.vehicle_length_m, env.road.deadend_x)

    def observe(self, slot: int, obs, reward: float, done: bool, info: dict, env) -> bool:
        self._watch(slot, env)
        return False  # the whole episode: the ego must get out within it

    def finish(self, slot: int, seed: int, info: dict, env) -> float | None:
        """:func:`queue_room` of the episode; None if it ended in a collision (the queue's run cut short)."""
        if info.get("outcome") == "collision":
            return None
        model = env.world.model
        return queue_room(self._start[slot], self._queue[slot], env.road, env.ego_cfg, model.vehicle_length_m,
                          model.vehicle_width_m, model.dt_s, round(env.scenario.timeout_s / model.dt_s))


def queue_room(ego: EgoState, queue: Queue, road, cfg: EgoConfig, length_m: float, width_m: float, dt_s: float,
               steps: int) -> float:
    """How much room the lane-0 cars ahead (``queue``) leave an ego starting in ``ego`` to get out from behind
    them (docs/benchmark.md, "Boxed in"), each car standing at the farthest point along the road it reaches
    and at its offset that leaves the most room — the most room they ever leave, all at once. The way out on
    their left: the :func:`queue_clearance` of the path turning left, the cars at their rightmost offsets,
    until the centre is in the target lane. The way past the nearest car on its right, open only if that
    leaves the centre on the road and a gap as wide as the ego ever opens ahead in the queue (the ego has to
    cross it to reach the target lane): the mirror image, the path turning right, the cars at their leftmost
    offsets, until the centre is two circle radii right of the nearest one. The larger of the two; inf where
    there is no car ahead."""
    if not len(queue.far_x):
        return math.inf
    radius, _ = circle_layout(length_m, width_m)
    args = (cfg, length_m, width_m, dt_s, steps)
    left = queue_clearance(ego, queue.far_x, queue.right_y, lambda y: road.lane_of_y(y) == road.target_lane, *args)
    beside = float(queue.left_y[0]) - 2.0 * radius  # the centre's y beside the nearest car, on its right
    if beside < road.lane_center_y[0] - OFFROAD_M or queue.widest_gap_m < width_m:
        return left
    mirrored = replace(ego, y=-ego.y, psi=-ego.psi, delta=-ego.delta)
    right = queue_clearance(mirrored, queue.far_x, -queue.left_y, lambda y: y >= -beside, *args)
    return max(left, right)


def boxed_in(seeds: Iterable[int], k: int = 16, **env_kwargs: Any) -> dict[int, float | None]:
    """:func:`queue_room` of each of ``seeds`` in the scenario of ``env_kwargs`` (``DenseMergeEnv``'s arguments):
    a seed is *boxed in* where it is below −:data:`ROOM_MARGIN_M`. None where braking ends in a collision (the
    dense-start ceiling's seeds, mostly). Refused for ``ego_lane_changes=True``, where lane-0 cars may leave."""
    if env_kwargs.get("ego_lane_changes"):
        raise ValueError("boxed_in: with ego_lane_changes=True the lane-0 cars may leave their lane, and the bound "
                         "assumes they keep it")
    seeds = list(seeds)
    k = max(1, min(k, len(seeds)))
    with SlotRollout(k, **{**env_kwargs, "control": "jerk"}) as roll:
        driver = QueueDriver(k, brake_action(roll.envs[0]))
        return dict(roll.run(seeds, driver))


def is_boxed(room: float | None) -> bool:
    """Whether a :func:`queue_room` says the seed is boxed in."""
    return room is not None and room < -ROOM_MARGIN_M


def boxed_seeds(rooms: dict[int, float | None]) -> list[int]:
    """The seeds of a :func:`boxed_in` answer that are boxed in (:func:`is_boxed`), in order."""
    return sorted(s for s, room in rooms.items() if is_boxed(room))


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
