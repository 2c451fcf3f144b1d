"""Who is at fault in a collision (docs/benchmark.md, "Safety shield and fault attribution", nuPlan's classes). Pure
geometry, no SUMO.

At the collision step the ego and the vehicle it touched are classified, in this order:

| class | ego at fault | when |
|---|---|---|
| ``ego_stopped`` | no | the ego stands still (below 0.1 m/s) |
| ``stopped_vehicle`` | yes | the other vehicle stands still and the ego moves into it |
| ``rear_ended`` | no | the contact is at the ego's rear: the other comes from behind |
| ``ego_front`` | yes | the contact is at the ego's front: the ego drives into the other |
| ``lateral_spanning`` | yes | a side contact while the ego's body spans two lanes (it is changing lanes) |
| ``lateral_other`` | no | a side contact while the ego keeps within one lane: the other swung into it |

Front, rear or side is decided by where the other's nearest point lies in the ego's frame: ahead of the
ego's front circle, behind its rear circle, or beside its body.
"""

from __future__ import annotations

import math

import numpy as np

from densesumo.geometry import circle_layout, half_extent_y

COLLISION_CLASSES = ("ego_stopped", "stopped_vehicle", "rear_ended", "ego_front", "lateral_spanning",
                     "lateral_other")
AT_FAULT = {"stopped_vehicle", "ego_front", "lateral_spanning"}
STOPPED_MPS = 0.1
START_STEPS = 5
"""The dense start's steps (1 s): every at-fault collision of full braking from t = 0 (the ``brake`` policy) falls
within them. A ``stopped_vehicle`` collision after them and before the ego reached the target lane is a *creep*
(:func:`is_creep`)."""


def is_creep(collision_class: str, steps: int, merged: bool) -> bool:
    """Whether a collision of this class at this step is a creep: the ego, past the dense start and not yet merged
    (its centre never in the target lane), drove into a standing car — most often one queued in lane 0 a few
    decimetres ahead, which it tried to steer around from a standstill. (After merging, a standing car hit is a
    stop-and-go driver of the target lane run into: another failure.)"""
    return collision_class == "stopped_vehicle" and steps > START_STEPS and not merged


def collision_class(ego_x: float, ego_y: float, ego_psi: float, ego_v: float, x: float, y: float, psi: float,
                    v: float, lane_center_y: tuple[float, ...], lane_width_m: float, length_m: float = 4.0,
                    width_m: float = 1.8) -> str:
    """The class of a collision between the ego and one other vehicle (see the module docstring)."""
    if ego_v < STOPPED_MPS:
        return "ego_stopped"
    if v < STOPPED_MPS:
        return "stopped_vehicle"
    radius, offset = circle_layout(length_m, width_m)
    k = np.array([-offset, 0.0, offset])
    ox, oy = x + k * math.cos(psi), y + k * math.sin(psi)  # the other's circle centres
    c, s = math.cos(ego_psi), math.sin(ego_psi)
    lon = (ox - ego_x) * c + (oy - ego_y) * s  # in the ego's frame
    lat = -(ox - ego_x) * s + (oy - ego_y) * c
    near = int(np.argmin(np.hypot(np.abs(lon) - np.minimum(np.abs(lon), offset), lat)))
    lon_n, lat_n = float(lon[near]), float(lat[near])
    if abs(lon_n) > offset and abs(lon_n) - offset > abs(lat_n):  # beyond an end circle, more ahead/behind than aside
        return "ego_front" if lon_n > 0 else "rear_ended"
    lo = ego_y - half_extent_y(ego_psi, length_m, width_m)
    hi = ego_y + half_extent_y(ego_psi, length_m, width_m)
    lane_lo = math.floor((lo - lane_center_y[0]) / lane_width_m + 0.5)
    lane_hi = math.floor((hi - lane_center_y[0]) / lane_width_m + 0.5)
    return "lateral_spanning" if lane_lo != lane_hi else "lateral_other"


def at_fault(cls: str) -> bool:
    return cls in AT_FAULT
