"""Vehicle geometry: the authors' 3-circle collision distance and body extents (docs/benchmark.md, "Ego").

Each car is covered by 3 circles of radius r = 1.01·w/2 at 0 and ±(1.01·l/2 − r) along its heading
(0.909 m and ±1.111 m for a 4.0 × 1.8 m car). The distance between two cars is the smallest centre
distance of their circles minus 2r, clipped at 0: 0 means a collision. It is also metric M2.
"""

from __future__ import annotations

import math

import numpy as np


def circle_layout(length_m: float, width_m: float) -> tuple[float, float]:
    """(radius, offset of the front/rear circle from the centre)."""
    radius = 1.01 * width_m / 2.0
    return radius, 1.01 * length_m / 2.0 - radius


def circle_distance(
    x0: float, y0: float, psi0: float, x: np.ndarray, y: np.ndarray, psi: np.ndarray,
    length_m: float = 4.0, width_m: float = 1.8,
) -> np.ndarray:
    """Distance from one car (centre x0, y0, heading psi0) to each of the cars (x, y, psi); 0 where they touch."""
    return np.maximum(circle_gap(x0, y0, psi0, x, y, psi, length_m, width_m), 0.0)


def circle_gap(
    x0: float, y0: float, psi0: float, x: np.ndarray, y: np.ndarray, psi: np.ndarray,
    length_m: float = 4.0, width_m: float = 1.8,
) -> np.ndarray:
    """:func:`circle_distance` without the floor at 0: negative by how deep the nearest circles overlap."""
    radius, offset = circle_layout(length_m, width_m)
    k = np.array([-offset, 0.0, offset])
    ex = x0 + k * math.cos(psi0)  # (3,)
    ey = y0 + k * math.sin(psi0)
    return _to_circles(ex[None, :], ey[None, :], x, y, psi, k, radius)


def _to_circles(ex: np.ndarray, ey: np.ndarray, x: np.ndarray, y: np.ndarray, psi: np.ndarray, k: np.ndarray,
                radius: float) -> np.ndarray:
    """Distance from the circles (ex, ey) — (1, 3) for one car, (n, 3) for one per car — to each car's, negative
    where they overlap."""
    if psi.any():
        ox = x[:, None] + k[None, :] * np.cos(psi)[:, None]  # (n, 3)
        oy = y[:, None] + k[None, :] * np.sin(psi)[:, None]
    else:  # all heading along +x (SUMO's cars without the sublane model)
        ox = x[:, None] + k[None, :]
        oy = y[:, None]  # (n, 1): broadcasts against the reference circles below
    dx = ox[:, :, None] - ex[:, None, :]
    dy = oy[:, :, None] - ey[:, None, :]
    d2 = (dx * dx + dy * dy).reshape(len(x), 9).min(axis=1)
    return np.sqrt(d2) - 2.0 * radius


def bicycle_arc(x: float, y: float, psi: float, v: float, a: float, delta: float, dt: float, l_rear_m: float,
                l_front_m: float) -> tuple[float, float, float, float]:
    """The kinematic bicycle's centre over ``dt`` with acceleration ``a`` and steering ``delta`` held: the new
    (x, y, ψ, v). An exact circular arc of radius l_r / sin β, β = atan(l_r / (l_f + l_r) · tan δ), over
    v·dt + ½·a·dt², or v² / (2|a|) if it stops within the step (no reversing). Plain arithmetic, so that the
    compiled kernels use this very function (``ego.propagate``, ``ego.propagate_batch``, the shield's paths)."""
    v_end = v + a * dt
    if v_end >= 0.0:
        s = v * dt + 0.5 * a * dt * dt
    else:
        s = v * v / (-2.0 * a) if a < 0.0 else 0.0
        v_end = 0.0
    beta = math.atan(l_rear_m / (l_front_m + l_rear_m) * math.tan(delta))
    course = psi + beta
    sin_beta = math.sin(beta)
    if abs(sin_beta) < 1e-9:
        return x + s * math.cos(course), y + s * math.sin(course), psi, v_end
    radius = l_rear_m / sin_beta
    dpsi = s / radius
    return (x + radius * (math.sin(course + dpsi) - math.sin(course)),
            y + radius * (math.cos(course) - math.cos(course + dpsi)), psi + dpsi, v_end)


def body_half_y(psi: float, length_m: float, width_m: float) -> float:
    """:func:`half_extent_y` of one heading, in Python floats (a tenth of numpy's cost; the same doubles:
    :func:`wrap_angle`). Plain arithmetic, so that the compiled kernels use this very function."""
    return 0.5 * length_m * abs(math.sin(psi)) + 0.5 * width_m * abs(math.cos(psi))


def body_half_x(psi: float, length_m: float, width_m: float) -> float:
    """:func:`half_extent_x` of one heading (as :func:`body_half_y`)."""
    return 0.5 * length_m * abs(math.cos(psi)) + 0.5 * width_m * abs(math.sin(psi))


def half_extent_y(psi: np.ndarray | float, length_m: float, width_m: float) -> np.ndarray | float:
    """Half of a rectangular body's extent across the road (along y) at heading ``psi``."""
    if isinstance(psi, float):
        return body_half_y(psi, length_m, width_m)
    return 0.5 * length_m * np.abs(np.sin(psi)) + 0.5 * width_m * np.abs(np.cos(psi))


def half_extent_x(psi: np.ndarray | float, length_m: float, width_m: float) -> np.ndarray | float:
    """Half of a rectangular body's extent along the road (along x) at heading ``psi``."""
    if isinstance(psi, float):
        return body_half_x(psi, length_m, width_m)
    return 0.5 * length_m * np.abs(np.cos(psi)) + 0.5 * width_m * np.abs(np.sin(psi))


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap to [−π, π).

    One angle (a float) is wrapped in Python floats: Python's float ``%`` and numpy's float64 ``%`` are the
    same floored fmod, so the result is the same double; likewise ``math.sin``/``cos`` give numpy's doubles on
    the machines measured (5,000,000 headings, ``tests/test_geometry.py`` keeps checking) for the scalar
    paths of :func:`half_extent_x`/``_y``."""
    if isinstance(angle, float):
        return (angle + math.pi) % (2.0 * math.pi) - math.pi
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
