"""Road geometry read from a built SUMO net (sumolib); nothing here is hard-coded (docs/benchmark.md, "Road network").

Road lanes are numbered as on the approach edge: 0 is the rightmost lane (it ends: the deadend), L−1
the leftmost. On the exit edge SUMO numbers the same lanes from 0 again, so ``exit_k`` is road lane k+1.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from densesumo.paths import data_root

REPO_ROOT = Path(__file__).resolve().parent.parent
"""The folder above the package (the checkout, when running from one; ``densesumo.paths``)."""
DEFAULT_NET_DIR = data_root() / "sumo_nets"
APPROACH, EXIT = "approach", "exit"


def net_path(lanes: int, net_dir: str | Path = "", copies: int = 1) -> Path:
    folder = Path(net_dir) if net_dir else DEFAULT_NET_DIR
    name = f"merge_{lanes}lane.net.xml" if copies == 1 else f"merge_{lanes}lane_x{copies}.net.xml"
    path = folder / name
    if not path.is_file():
        more = "" if copies == 1 else f" --copies {copies}"
        raise FileNotFoundError(
            f"road net {path} not found: build it with `python tools/make_net.py --lanes {lanes}{more} "
            f"--out {folder}`"
        )
    return path


@dataclass(frozen=True)
class RoadCopy:
    """One of the K copies of the road in a ``--copies K`` net: its SUMO ids and where it lies."""

    index: int
    approach: str
    exit: str
    junction: str
    y_offset_m: float
    """SUMO y of this copy minus the road's own y (copy 0: 0; copy k: −k·spacing)."""


@dataclass(frozen=True)
class SumoNames:
    """The SUMO ids one scenario uses, and where its road copy lies (the single env: copy 0, no prefix).

    ``prefix`` goes before every vehicle id of the episode (``s3e12.v7``, ``s3e12.ego``): in a simulation
    shared by K scenarios, ids never collide, and the vehicles of one scenario sort among themselves as the
    single env's do.
    """

    copy: RoadCopy
    prefix: str = ""

    def vehicle(self, i: int) -> str:
        return f"{self.prefix}v{i}"

    @property
    def ego(self) -> str:
        return f"{self.prefix}ego"

    @property
    def route_through(self) -> str:
        return "r_through" + _suffix(self.copy.index)

    @property
    def route_approach(self) -> str:
        return "r_approach" + _suffix(self.copy.index)

    def approach_lane(self, k: int) -> str:
        return f"{self.copy.approach}_{k}"

    def exit_lane(self, k: int) -> str:
        return f"{self.copy.exit}_{k}"

    def junction_lane(self, k: int) -> str:
        """The short internal lane through the lane-drop junction that continues exit lane ``k``."""
        return f":{self.copy.junction}_0_{k}"

    def edge(self, edge: str) -> str:
        """This copy's id of the single road's edge ``approach`` or ``exit``."""
        return self.copy.approach if edge == APPROACH else self.copy.exit


def _suffix(index: int) -> str:
    return "" if index == 0 else f".{index}"


def copy_ids(index: int) -> tuple[str, str, str]:
    """(approach, exit, junction) ids of road copy ``index`` (``tools/make_net.py --copies``)."""
    suffix = _suffix(index)
    return APPROACH + suffix, EXIT + suffix, "drop" + suffix


@lru_cache(maxsize=8)
def load_copies(lanes: int, copies: int, net_dir: str = "") -> tuple[RoadCopy, ...]:
    """The copies of a ``--copies K`` net, each checked to be copy 0 shifted across the road exactly (same
    lanes, widths and x extents) and connected to no other copy."""
    import sumolib

    path = net_path(lanes, net_dir, copies)
    net = sumolib.net.readNet(str(path), withInternal=True)
    base = None
    out = []
    for k in range(copies):
        a_id, e_id, j_id = copy_ids(k)
        if not (net.hasEdge(a_id) and net.hasEdge(e_id)):
            raise ValueError(f"{path}: road copy {k} ({a_id}, {e_id}) is missing")
        a, e = net.getEdge(a_id), net.getEdge(e_id)
        shapes = [ln.getShape() for ln in a.getLanes()] + [ln.getShape() for ln in e.getLanes()]
        if base is None:
            base = shapes
        dy = shapes[0][0][1] - base[0][0][1]
        if len(shapes) != len(base) or any(
                len(s1) != len(s0) or any(p1[0] != p0[0] or p1[1] - dy != p0[1] for p1, p0 in zip(s1, s0, strict=True))
                for s1, s0 in zip(shapes, base, strict=True)):
            raise ValueError(f"{path}: road copy {k} is not copy 0 shifted across the road")
        for edge in (a, e):
            for nxt in edge.getOutgoing():
                if nxt.getID() not in (a_id, e_id):
                    raise ValueError(f"{path}: road copy {k} connects to {nxt.getID()}")
        out.append(RoadCopy(k, a_id, e_id, j_id, float(dy)))
    return tuple(out)


@dataclass(frozen=True)
class RoadGeometry:
    """Straight road along +x. All lengths in metres, in SUMO's coordinates."""

    path: str
    lanes: int
    lane_width_m: float
    lane_center_y: tuple[float, ...]
    """Centre-line y of road lane k (k = 0 rightmost)."""
    approach_start_x: float
    approach_end_x: float
    """Where the approach lanes end (lane 0 ends here: the deadend)."""
    exit_start_x: float
    exit_end_x: float

    @property
    def deadend_x(self) -> float:
        return self.approach_end_x

    @property
    def target_lane(self) -> int:
        return 1

    @property
    def target_y(self) -> float:
        """Centre-line y of the target lane: the lateral offset t of the reward and the success rules is
        measured from it."""
        return self.lane_center_y[self.target_lane]

    def lane_of_y(self, y: np.ndarray | float) -> np.ndarray:
        """Road lane holding lateral position ``y`` (unclipped: −1 or L mean off the road's side)."""
        return np.floor((np.asarray(y) - self.lane_center_y[0]) / self.lane_width_m + 0.5).astype(np.int64)

    def lane_exists(self, lane: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Whether road lane ``lane`` is road at longitudinal position ``x`` (lane 0 ends at the deadend)."""
        lane = np.asarray(lane)
        x = np.asarray(x)
        inside = (lane >= 0) & (lane < self.lanes) & (x >= self.approach_start_x) & (x <= self.exit_end_x)
        return inside & ((lane > 0) | (x <= self.approach_end_x))

    def sumo_lane(self, lane: int, x: float) -> tuple[str, int]:
        """(edge, SUMO lane index) of road lane ``lane`` at ``x`` — the lane hint for moveToXY."""
        if x > self.approach_end_x and lane >= 1:
            return EXIT, lane - 1
        return APPROACH, lane


@lru_cache(maxsize=8)
def load_geometry(lanes: int, net_dir: str = "") -> RoadGeometry:
    """Read the geometry of ``merge_<lanes>lane.net.xml`` with sumolib."""
    import sumolib

    path = net_path(lanes, net_dir)
    net = sumolib.net.readNet(str(path))
    approach, exit_ = net.getEdge(APPROACH), net.getEdge(EXIT)
    if approach.getLaneNumber() != lanes or exit_.getLaneNumber() != lanes - 1:
        raise ValueError(f"{path}: expected {lanes} approach lanes and {lanes - 1} exit lanes")
    ys, widths = [], []
    for k in range(lanes):
        lane = approach.getLane(k)
        shape = lane.getShape()
        if abs(shape[0][1] - shape[-1][1]) > 1e-6:
            raise ValueError(f"{path}: lane {lane.getID()} is not straight along x")
        ys.append(shape[0][1])
        widths.append(lane.getWidth())
    if len(set(np.round(widths, 6))) != 1:
        raise ValueError(f"{path}: lanes of unequal width {widths}")
    a_shape = approach.getLane(0).getShape()
    e_shape = exit_.getLane(0).getShape()
    return RoadGeometry(
        path=str(path),
        lanes=lanes,
        lane_width_m=float(widths[0]),
        lane_center_y=tuple(float(y) for y in ys),
        approach_start_x=float(a_shape[0][0]),
        approach_end_x=float(a_shape[-1][0]),
        exit_start_x=float(e_shape[0][0]),
        exit_end_x=float(e_shape[-1][0]),
    )


SINGLE = SumoNames(RoadCopy(0, APPROACH, EXIT, "drop", 0.0))
"""The names of the single env: the plain road, ids ``v0``, ``v1``, …, ``ego``."""
