"""The difficulty fingerprint (docs/benchmark.md, "Difficulty fingerprint"): the traffic is as hard as the
authors', and the committed figures are this code's."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from densesumo import BENCHMARK_VERSION
from densesumo import fingerprint as fp
from densesumo.snapshot import EgoSnapshot, RoadSnapshot, Snapshot

COMMITTED = Path(__file__).resolve().parent.parent / "results" / "fingerprint.json"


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


def test_tolerances_of_the_revised_fingerprint():
    figures = {"free_share": 0.098 * 1.19, "ever_free": 0.47 + 0.09, "ceiling": 0.059}
    assert all(fp.within_tolerance("E1", figures).values())
    assert not fp.within_tolerance("E1", {**figures, "free_share": 0.098 * 1.21})["free_share"]
    assert not fp.within_tolerance("E1", {**figures, "ever_free": 0.58})["ever_free"]
    assert not fp.within_tolerance("E1", {**figures, "ceiling": 0.0611})["ceiling"]
    assert "ceiling" not in fp.within_tolerance("E1", {"free_share": 0.1, "ever_free": 0.5})


def test_the_committed_fingerprint_is_of_this_version_and_within_tolerance():
    doc = json.loads(COMMITTED.read_text())
    assert doc["benchmark_version"] == BENCHMARK_VERSION
    for e in ("E1", "E2"):
        r = doc["results"][e]
        assert r["episodes"] >= 600 and r["ceiling_seeds"] >= 1000 and len(r["free_steps"]) == r["episodes"]
        assert all(fp.within_tolerance(e, r).values()), (e, fp.within_tolerance(e, r))
        lo, hi = r["free_share_ci95"]
        assert lo < r["free_share"] < hi


@pytest.mark.slow
@pytest.mark.parametrize("experiment", ["E1", "E2"])
def test_the_committed_fingerprint_replays(experiment):
    """The first episodes and ceiling seeds of the committed fingerprint, measured again, are the same."""
    r = json.loads(COMMITTED.read_text())["results"][experiment]
    got = fp.measure(experiment, 32, ceiling_seeds=150, k=8)
    assert got["free_steps"] == r["free_steps"][:32]
    assert got["ceiling_lost"] == [s for s in r["ceiling_lost"] if s < fp.FINGERPRINT_SEED_BASE + 150]
