"""The state every part of densesumo passes around, with no SUMO in it: the ego, one step's frame, the control.

- :class:`EgoState` — the bicycle ego (docs/benchmark.md, "Ego");
- :class:`Frame` — what the co-simulation hands on after a step: the ego and the vehicles near it, as numpy
  arrays (``densesumo.world`` fills it; observation, reward, baselines and the shield read it);
- :class:`Control` — how an action drives the ego: ``jerk`` (the paper's jerk and steering rate),
  ``direct`` (acceleration and steering angle, for the baselines) or ``sumo`` (SUMO drives the ego);
- :func:`lane_index` — the lane holding a lateral position, the one rule every caller uses;
- :class:`Slots` and :class:`Scene` — K scenarios' arrays laid end to end, for the batched phases.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class Control(StrEnum):
    """How the env's action drives the ego. A ``str``: ``Control.JERK == "jerk"``."""

    JERK = "jerk"
    DIRECT = "direct"
    SUMO = "sumo"

    @classmethod
    def parse(cls, value: str) -> Control:
        try:
            return cls(value)
        except ValueError:
            raise ValueError(f"control={value!r}: must be one of {', '.join(c.value for c in cls)}") from None


def lane_index(y: float, lane0_y: float, lane_width_m: float) -> int:
    """Road lane holding lateral position ``y`` (0 = the lane that ends; −1 or L: off the road's side)."""
    return math.floor((y - lane0_y) / lane_width_m + 0.5)


@dataclass(frozen=True)
class EgoState:
    x: float
    """Centre of the body (m)."""
    y: float
    psi: float
    """Heading (rad), 0 = +x, counter-clockwise positive."""
    v: float
    a: float
    delta: float
    """Front-wheel steering angle (rad)."""
    jerk: float = 0.0
    """Last commanded jerk (m/s³)."""
    steer_rate: float = 0.0
    """Last commanded steering rate (rad/s)."""
    stalled: bool = False
    """The last step braked the ego to a standstill (v would have gone negative while braking)."""

    def front(self, half_length_m: float) -> tuple[float, float]:
        """Centre of the front bumper."""
        return (self.x + half_length_m * math.cos(self.psi), self.y + half_length_m * math.sin(self.psi))


@dataclass
class Frame:
    """State after a step. ``others`` arrays hold the vehicles near the ego (context radius)."""

    step: int
    time_s: float
    ego: EgoState
    ego_lane: int
    """Road lane holding the ego's centre (−1 / L: off the road's side)."""
    idx: np.ndarray
    """Registry index of each nearby vehicle (into :attr:`World.drivers`)."""
    x: np.ndarray
    """Centre x."""
    y: np.ndarray
    psi: np.ndarray
    v: np.ndarray
    lane: np.ndarray
    yielding: np.ndarray
    """Which nearby vehicles yielded to the ego in this step (decided before it)."""
    min_distance_m: float
    collision: bool
    deadend: bool
    offroad: bool
    outcome: str | None


_LAYOUTS: dict[tuple[int, ...], Slots] = {}


class Slots:
    """The arrays of K scenarios laid end to end: where each one's part starts (``off``), and each element's
    scenario (``of``). The batched phases of ``traffic``, ``world`` and ``observation`` use it; the single env
    is the case K = 1."""

    def __new__(cls, sizes: list[int]) -> Slots:
        # a layout is immutable and the same few recur every step (the registries, the reads): made once each
        key = tuple(sizes)
        hit = _LAYOUTS.get(key)
        if hit is None:
            if len(_LAYOUTS) > 4096:
                _LAYOUTS.clear()
            hit = _LAYOUTS[key] = super().__new__(cls)
            hit._init(key)
        return hit

    def _init(self, sizes: tuple[int, ...]) -> None:
        self.k = len(sizes)
        self.off = np.zeros(self.k + 1, dtype=np.int64)
        self.off[1:] = np.cumsum(sizes)
        self.of = np.repeat(np.arange(self.k), sizes)
        self.off.flags.writeable = self.of.flags.writeable = False  # shared by every user of this layout
        self._full = 0 not in sizes
        self.bounds = self.off.tolist()
        """``off`` as Python ints (for slicing)."""

    def cat(self, parts: list[np.ndarray]) -> np.ndarray:
        """The parts end to end (one part: itself, not a copy — writes into it are writes into the part, as
        into the views :meth:`split` hands out)."""
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def split(self, a: np.ndarray) -> list[np.ndarray]:
        b = self.bounds
        return [a[b[i]:b[i + 1]] for i in range(self.k)]

    def max(self, a: np.ndarray) -> np.ndarray:
        """Each scenario's largest element of ``a`` (−inf where a scenario has none)."""
        if self._full:  # the usual case: every scenario has elements
            return np.maximum.reduceat(a, self.off[:-1])
        out = np.full(self.k, -np.inf)
        if len(a):
            b = self.bounds
            has = np.flatnonzero(np.diff(b))
            out[has] = np.maximum.reduceat(a, np.asarray(b[:-1])[has])
        return out

    def per_element(self, values: list):
        """One value per scenario, repeated over its elements."""
        return np.asarray(values)[self.of]

    def starts(self, base: Slots) -> np.ndarray:
        """For each element, where its scenario's part of ``base`` (a layout of the same scenarios) starts."""
        return base.off[self.of]

    def having(self, mask: np.ndarray) -> list[int]:
        """The scenarios with an element in ``mask``."""
        return np.unique(self.of[mask]).tolist()


SCENE_FIELDS = ("idx", "x", "y", "psi", "v", "lane", "yielding")
"""The vehicle arrays of a :class:`Frame`, in the order of ``Traffic.observe``'s result."""


@dataclass
class Scene:
    """The vehicle arrays of K scenarios' frames laid end to end (``layout``): what the batched phases read.

    A :class:`~densesumo.batch.BatchWorld` builds one from its read of all slots and keeps it with the frames
    it was split into (``frames``); a phase given the same frames uses it instead of joining them again.
    """

    layout: Slots
    idx: np.ndarray
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    v: np.ndarray
    lane: np.ndarray
    yielding: np.ndarray
    frames: list[Frame] | None = None

    @classmethod
    def of(cls, frames: list[Frame]) -> Scene:
        layout = Slots([len(f.idx) for f in frames])
        return cls(layout, *(layout.cat([getattr(f, a) for f in frames]) for a in SCENE_FIELDS), frames=list(frames))

    @classmethod
    def joined(cls, scene: Scene | None, frames: list[Frame]) -> Scene:
        """``scene`` if it holds exactly these frames, else these frames joined."""
        if scene is not None and scene.frames is not None and len(scene.frames) == len(frames) \
                and all(a is b for a, b in zip(scene.frames, frames, strict=True)):
            return scene
        return cls.of(frames)

    def parts(self) -> list[tuple]:
        """Each scenario's (idx, x, y, psi, v, lane, yielding)."""
        split = self.layout.split
        return list(zip(*(split(getattr(self, a)) for a in SCENE_FIELDS), strict=True))
