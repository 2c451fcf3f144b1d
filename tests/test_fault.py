"""Collision fault attribution (docs/benchmark.md, "Safety shield and fault attribution", nuPlan's classes), on
crafted two-car scenes."""

import pytest

from densesumo.fault import COLLISION_CLASSES, START_STEPS, at_fault, collision_class, is_creep

LANES = (-7.5, -4.5, -1.5)


def cls(ego, other):
    return collision_class(*ego, *other, LANES, 3.0)


@pytest.mark.parametrize("ego, other, expected", [
    # (x, y, heading, speed) of the ego, then of the other
    ((0.0, -7.5, 0.0, 0.0), (-3.9, -7.5, 0.0, 3.0), "ego_stopped"),         # standing ego, hit from behind
    ((0.0, -7.5, 0.0, 3.0), (3.9, -7.5, 0.0, 0.0), "stopped_vehicle"),     # drives into a standing car
    ((0.0, -7.5, 0.0, 2.0), (-3.9, -7.5, 0.0, 4.0), "rear_ended"),         # the other comes from behind
    ((0.0, -7.5, 0.0, 4.0), (3.9, -7.5, 0.0, 2.0), "ego_front"),           # the ego runs into the car ahead
    ((0.0, -6.3, 0.3, 2.0), (0.5, -4.5, 0.0, 2.0), "lateral_spanning"),    # changing lanes into a neighbour
    ((0.0, -7.5, 0.0, 2.0), (0.5, -5.8, -0.2, 2.0), "lateral_other"),      # the neighbour swings into the ego
])
def test_each_class_on_a_crafted_scene(ego, other, expected):
    assert cls(ego, other) == expected
    assert at_fault(expected) == (expected in {"stopped_vehicle", "ego_front", "lateral_spanning"})


def test_classes_are_named_and_split_by_fault():
    assert set(COLLISION_CLASSES) == {"ego_stopped", "stopped_vehicle", "rear_ended", "ego_front",
                                      "lateral_spanning", "lateral_other"}
    assert sum(at_fault(c) for c in COLLISION_CLASSES) == 3


def test_a_creep_is_a_standing_car_hit_after_the_dense_start_before_merging():
    assert is_creep("stopped_vehicle", START_STEPS + 1, False) and is_creep("stopped_vehicle", 120, False)
    assert not is_creep("stopped_vehicle", START_STEPS, False)  # the start's: no policy avoids all (brake-floor)
    assert not is_creep("stopped_vehicle", 60, True)  # after merging: a stop-and-go driver run into
    assert not any(is_creep(c, 60, False) for c in COLLISION_CLASSES if c != "stopped_vehicle")
    assert not is_creep("", 60, False)  # no collision
