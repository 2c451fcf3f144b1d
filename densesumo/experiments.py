"""The paper's experiments as facts, defined once (docs/benchmark.md, "Experiments"); the evaluation's grids of
cells (``densesumo.evaluation.experiments``), the env's Fig. 4 curriculum, the fingerprint and the tools import
them from here.
"""

from __future__ import annotations

from densesumo.config import DRIVER_MODES

STOP_AND_GO = {"E1": 0.0, "E2": 0.5}
"""Each experiment's share of stop-and-go drivers: E1 none, E2 half."""
EXPERIMENTS: tuple[str, ...] = tuple(STOP_AND_GO)
DRIVERS: tuple[str, ...] = DRIVER_MODES
"""cooperative (p_c = 1), mixed (p_c ~ U[0, 1] per driver), aggressive (p_c = 0)."""
TABLE_N = 60
TABLE_GAP_M = 0.5
"""Tables II and III: 3 lanes, N = 60, gap_min 0.5 m."""
HEATMAP_N = (15, 30, 45, 60, 75, 90)
HEATMAP_GAPS = (0.5, 2.0, 4.0, 6.0, 8.0)
"""Fig. 4: mixed drivers over N × gap_min (m), E1 and E2."""


def stop_and_go(experiment: str) -> float:
    """The stop-and-go share of ``experiment`` (E1 or E2); a ValueError names any other."""
    try:
        return STOP_AND_GO[experiment]
    except KeyError:
        raise ValueError(f"experiment {experiment!r}: one of {', '.join(EXPERIMENTS)}") from None
