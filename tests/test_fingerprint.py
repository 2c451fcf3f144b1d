"""The difficulty fingerprint (SPEC §13): the calibrated traffic is as hard as the authors'."""

import math

import numpy as np
import pytest

from densesumo import fingerprint as fp
from densesumo.snapshot import EgoSnapshot, RoadSnapshot, Snapshot


def scene(xs, ego_x=0.0):
    n = len(xs)
    ego = EgoSnapshot(x=ego_x, y=-7.5, heading=0.0, speed=0.0, lane=0, lateral_offset=-3.0, length=4.0, width=1.8)
    road = RoadSnapshot(lane_centers=(-7.5, -4.5, -1.5), lane_width=3.0, lane_end_x=50.0, target_lane=1,
                        start_x=-1000.0, end_x=1000.0)
    return Snapshot.make(0.0, 0, ego, road, id=np.array([f"v{i}" for i in range(n)]), x=np.asarray(xs, float),
                         y=np.full(n, -4.5), heading=np.zeros(n), speed=np.zeros(n), lane=np.ones(n, int),
                         length=np.full(n, 4.0), width=np.full(n, 1.8), yielding=np.zeros(n, bool))


def test_free_interval_beside_the_ego():
    # bodies at [-7, -3] and [4, 8]: a 7 m interval beside the ego, not 8
    assert not fp.free_beside_ego(scene([-5.0, 6.0]))
    # [-7, -3] and [6, 10]: 9 m, overlapping the ego's body [-2, 2]
    assert fp.free_beside_ego(scene([-5.0, 8.0]))
    # a 9 m interval, but ahead of the ego's body
    assert not fp.free_beside_ego(scene([0.0, 15.0]))
    # nobody ahead: the lane is open beyond the last car
    assert fp.free_beside_ego(scene([-5.0]))
    gaps = fp.gaps_near_ego(scene([-30.0, -5.0, 0.5, 6.0, 40.0]))
    assert np.allclose(np.sort(gaps), [1.5, 1.5]) and not math.isnan(gaps.sum())


def test_snapshot_arrays_are_read_only():
    s = scene([1.0, 2.0])
    with pytest.raises(ValueError):
        s.vehicles.x[0] = 5.0


@pytest.mark.slow
@pytest.mark.parametrize("experiment", ["E1", "E2"])
def test_fingerprint_within_spec_tolerances(experiment):
    figures = fp.measure(experiment, episodes=60)
    ok = fp.within_tolerance(experiment, figures)
    assert ok["free_share"], (experiment, figures)
    assert ok["ever_free"], (experiment, figures)
    # and far from the easy traffic of the first version
    assert figures["free_share"] < 0.7 * fp.BEFORE[experiment]["free_share"]
