"""The ego: a kinematic bicycle with jerk and steering-rate controls (paper §III-B, docs/benchmark.md, "Ego").

Pure Python/numpy, no SUMO. The reference point is the centre of the body (l_f = l_r = 1.5 m from
it). Within one step δ is constant, so the centre moves on an exact circular arc of radius
R = l_r / sin β, β = atan(l_r / (l_f + l_r) · tan δ), whatever the speed profile along it; the
distance travelled is v·dt + ½·a·dt², or v² / (2|a|) if the ego stops within the step (no reversing).
"""

from __future__ import annotations

import numpy as np

from densesumo import kernels
from densesumo.config import EgoConfig
from densesumo.geometry import bicycle_arc
from densesumo.state import EgoState

__all__ = ["EgoState", "propagate", "propagate_batch", "step_direct", "step_jerk"]


def _clip(value: float, bounds: tuple[float, float]) -> float:
    return min(max(value, bounds[0]), bounds[1])


def propagate(state: EgoState, a: float, delta: float, dt: float, cfg: EgoConfig) -> EgoState:
    """Move the bicycle over ``dt`` with acceleration ``a`` and steering ``delta`` held constant."""
    x, y, psi, v_end, stalled = _arc(state, a, delta, dt, cfg)
    return EgoState(x, y, psi, v_end, a, delta, state.jerk, state.steer_rate, stalled)


def _arc(state: EgoState, a: float, delta: float, dt: float, cfg: EgoConfig) -> tuple[float, float, float, float, bool]:
    """:func:`propagate`'s new (x, y, ψ, v, stalled)."""
    x, y, psi, v_end = bicycle_arc(state.x, state.y, state.psi, state.v, a, delta, dt, cfg.l_rear_m, cfg.l_front_m)
    stalled = state.v + a * dt < 0.0 and a <= state.a
    return x, y, psi, v_end, stalled


def step_jerk(state: EgoState, jerk: float, steer_rate: float, dt: float, cfg: EgoConfig) -> EgoState:
    """Paper's control: a ← clip(a + j·dt), δ ← clip(δ + δ̇·dt), then propagate."""
    jerk = _clip(jerk, cfg.jerk_mps3)
    steer_rate = _clip(steer_rate, cfg.steer_rate_radps)
    a = _clip(state.a + jerk * dt, cfg.accel_mps2)
    delta = _clip(state.delta + steer_rate * dt, cfg.steer_rad)
    x, y, psi, v, stalled = _arc(state, a, delta, dt, cfg)
    return EgoState(x, y, psi, v, a, delta, jerk, steer_rate, stalled)


def step_direct(state: EgoState, accel: float, steer: float, dt: float, cfg: EgoConfig) -> EgoState:
    """Baselines' control (docs/benchmark.md, "Baselines"): acceleration and steering angle, within the same limits.

    The jerk and steering rate that this implies are recorded (for comfort metrics and the
    observation), clipped to nothing: a direct controller may exceed the jerk bounds.
    """
    a = _clip(accel, cfg.accel_mps2)
    delta = _clip(steer, cfg.steer_rad)
    x, y, psi, v, stalled = _arc(state, a, delta, dt, cfg)
    return EgoState(x, y, psi, v, a, delta, (a - state.a) / dt, (delta - state.delta) / dt, stalled)


def propagate_batch(x: np.ndarray, y: np.ndarray, psi: np.ndarray, v: np.ndarray, a: np.ndarray,
                    delta: np.ndarray, dt: float, cfg: EgoConfig) -> tuple[np.ndarray, ...]:
    """:func:`propagate` over arrays of states (the same arcs, compiled: ``kernels.bicycle_arcs``)."""
    args = np.broadcast_arrays(*(np.asarray(u, dtype=np.float64) for u in (x, y, psi, v, a, delta)))
    return kernels.bicycle_arcs(*(np.ascontiguousarray(u) for u in args), float(dt), float(cfg.l_rear_m),
                                float(cfg.l_front_m))
