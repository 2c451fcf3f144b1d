import math

import numpy as np
import pytest

from densesumo import geometry
from densesumo.geometry import circle_distance, circle_layout, half_extent_y, wrap_angle


def test_circle_layout_matches_authors():
    r, off = circle_layout(4.0, 1.8)
    assert r == pytest.approx(0.909) and off == pytest.approx(1.111)


def test_distance_in_line_and_side_by_side():
    r, off = circle_layout(4.0, 1.8)
    # same lane, centres 6 m apart: rear circle of the front car to front circle of the other
    d = circle_distance(0, 0, 0, np.array([6.0]), np.array([0.0]), np.array([0.0]))
    assert d[0] == pytest.approx(6.0 - 2 * off - 2 * r)
    # side by side, 3 m apart
    d = circle_distance(0, 0, 0, np.array([0.0]), np.array([3.0]), np.array([0.0]))
    assert d[0] == pytest.approx(3.0 - 2 * r)


def test_overlap_is_zero_and_rotation_matters():
    d = circle_distance(0, 0, 0, np.array([1.0, 0.0]), np.array([0.5, 2.2]), np.array([0.0, math.pi / 2]))
    assert d[0] == 0.0
    assert d[1] == 0.0  # a car across the road, 2.2 m to the side, reaches into us
    far = circle_distance(0, 0, 0, np.array([0.0]), np.array([2.2]), np.array([0.0]))
    assert far[0] > 0.0


def test_half_extent_and_wrap():
    assert half_extent_y(0.0, 4.0, 1.8) == pytest.approx(0.9)
    assert half_extent_y(math.pi / 2, 4.0, 1.8) == pytest.approx(2.0)
    assert wrap_angle(-0.01) == pytest.approx(-0.01)
    assert wrap_angle(2 * math.pi + 0.1) == pytest.approx(0.1)


def test_one_heading_gives_the_arrays_doubles():
    """The scalar paths (Python floats, ``math``) of wrap_angle and the half extents give exactly what the
    numpy paths give for the same headings: every episode depends on it (the ego's values go one way, the
    cars' the other)."""
    rng = np.random.default_rng(0)
    psi = np.concatenate([rng.uniform(-4.0, 4.0, 50_000), rng.normal(0.0, 0.05, 50_000), [0.0, -0.0, math.pi]])
    for fn in (lambda a: geometry.wrap_angle(a), lambda a: geometry.half_extent_y(a, 4.0, 1.8),
               lambda a: geometry.half_extent_x(a, 4.0, 1.8)):
        arrays = fn(psi)
        scalars = np.array([fn(p) for p in psi.tolist()])
        assert np.array_equal(arrays.view(np.int64), scalars.view(np.int64))
