"""The paper's experiments as grids of cells (docs/benchmark.md, "Experiments"). A cell is one scenario
configuration."""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass

from densesumo.experiments import DRIVERS, HEATMAP_GAPS, HEATMAP_N, TABLE_GAP_M, TABLE_N
from densesumo.experiments import EXPERIMENTS as NAMES
from densesumo.experiments import stop_and_go as _stop_and_go

__all__ = ["DRIVERS", "EXPERIMENTS", "HEATMAP_GAPS", "HEATMAP_N", "Cell", "custom", "heatmap", "paper_tables"]


@dataclass(frozen=True)
class Cell:
    experiment: str
    """E1 (no stop-and-go) or E2 (half the drivers stop-and-go)."""
    drivers: str
    n_vehicles: int
    gap_min_m: float
    lanes: int = 3

    @property
    def stop_and_go(self) -> float:
        return _stop_and_go(self.experiment)

    @property
    def id(self) -> str:
        return f"{self.experiment}/{self.drivers}/N{self.n_vehicles}/gap{self.gap_min_m:g}/L{self.lanes}"

    def scenario_kwargs(self) -> dict:
        """The env's arguments for this cell's scenario alone (what the ceiling bounds take), without an end rule."""
        return dict(lanes=self.lanes, n_vehicles=self.n_vehicles, drivers=self.drivers,
                    stop_and_go=self.stop_and_go, gap_min=self.gap_min_m)

    def env_kwargs(self) -> dict:
        """The env's arguments for this cell; an evaluation episode runs until the strict rule ends it, every
        success rule decided from that one run (``densesumo.episode``)."""
        return {**self.scenario_kwargs(), "end_rule": "strict"}

    def to_dict(self) -> dict:
        return {**asdict(self), "stop_and_go": self.stop_and_go, "cell": self.id}


def paper_tables(lanes: int = 3) -> list[Cell]:
    """Tables II and III: E1 and E2 × cooperative / mixed / aggressive, N = 60, gap_min 0.5."""
    return [Cell(e, d, TABLE_N, TABLE_GAP_M, lanes) for e in NAMES for d in DRIVERS]


def heatmap(lanes: int = 3) -> list[Cell]:
    """Fig. 4: mixed drivers, N × gap_min, E1 and E2 (60 cells)."""
    return [Cell(e, "mixed", n, g, lanes) for e in NAMES for n in HEATMAP_N for g in HEATMAP_GAPS]


def custom(experiments, drivers, n_vehicles, gaps, lanes: int = 3) -> list[Cell]:
    for e in experiments:
        _stop_and_go(e)  # E1 or E2
    for d in drivers:
        if d not in DRIVERS:
            raise ValueError(f"drivers {d!r}: one of {', '.join(DRIVERS)}")
    return [Cell(e, d, int(n), float(g), lanes)
            for e, d, n, g in itertools.product(experiments, drivers, n_vehicles, gaps)]


EXPERIMENTS = {"paper-tables": paper_tables, "heatmap": heatmap}
