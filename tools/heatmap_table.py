#!/usr/bin/env python3
"""The Fig. 4 heatmap's summary table from a ``densesumo evaluate --experiment heatmap`` folder.

    python tools/heatmap_table.py results/heatmap --policy ppo:models/curriculum/model.zip
    python tools/heatmap_table.py results/heatmap-dev results/heatmap --policy ppo:runs/…/model_2400000_steps.zip

One row per policy of the folder (``--policy`` first, then the others by their mean over the grid): its strict
success (the paper rule's in brackets) averaged over each experiment's cells, the cells where it succeeds
strictly in at least ``--threshold`` of the seeds, the same on the reachable seeds (outside the dense-start
ceiling, no room to merge and boxed in: where the folder measured them), and, for every other row, the cells
where ``--policy`` is above it (ties counted apart). Cell by cell on the folder's own seeds, from its
``summary.json`` (several folders of the same seeds, e.g. a checkpoint's beside the baselines', are read as
one; a policy in two of them is refused). Issue 24's goal for the curriculum policy: ≥ 90 % strict in 50 of the
60 cells, above the best MPC in 59.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from statistics import fmean

from densesumo.evaluation.report import policy_label


def _grid(summary: dict, policy: str) -> dict[str, dict]:
    return {c: s for c, s in summary[policy].items() if s.get("n")}


def table(summary: dict, policy: str, threshold: float = 0.9) -> str:
    if policy not in summary:
        raise SystemExit(f"--policy {policy}: not in the folder (it has: {', '.join(summary)})")
    ours = _grid(summary, policy)
    experiments = sorted({s["experiment"] for s in ours.values()})

    def mean(grid: dict[str, dict], key: str) -> dict[str, float]:
        return {e: fmean(s[key] for s in grid.values() if s["experiment"] == e) for e in experiments}

    others = sorted((p for p in summary if p != policy), key=lambda p: -fmean(
        s["success_rate"] for s in _grid(summary, p).values()))
    head = ("| policy | " + " | ".join(f"{e}: strict (paper rule) %" for e in experiments)
            + f" | cells ≥ {100 * threshold:g} % strict (of {len(ours)}) | the same on the reachable seeds"
            f" | cells where {policy_label(policy)} is above it (equal) |")
    lines = [head, "|---|" + "---|" * (len(experiments) + 3)]
    for p in [policy, *others]:
        grid = _grid(summary, p)
        strict, paper = mean(grid, "success_rate"), mean(grid, "paper_success_rate")
        reach = [s.get("reachable_success_rate") for s in grid.values()]
        reach_cells = "–" if None in reach else str(sum(r >= threshold for r in reach))
        vs = "–"
        if p != policy:
            shared = ours.keys() & grid.keys()
            above = sum(ours[c]["success_rate"] > grid[c]["success_rate"] for c in shared)
            equal = sum(ours[c]["success_rate"] == grid[c]["success_rate"] for c in shared)
            vs = f"{above} of {len(shared)} ({equal})"
        lines.append(f"| `{p}` | " + " | ".join(f"**{100 * strict[e]:.1f}** ({100 * paper[e]:.1f})"
                                                for e in experiments)
                     + f" | {sum(s['success_rate'] >= threshold for s in grid.values())} | {reach_cells} | {vs} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folders", type=Path, nargs="+")
    p.add_argument("--policy", required=True, help="the policy the others are compared with, cell by cell")
    p.add_argument("--threshold", type=float, default=0.9, help="the success a cell must reach (default 0.9)")
    a = p.parse_args(argv)
    if not 0 < a.threshold <= 1:
        p.error(f"--threshold {a.threshold}: must be in (0, 1]")
    summary: dict = {}
    for folder in a.folders:
        path = folder / "summary.json"
        if not path.is_file():
            raise SystemExit(f"{path}: not found (run densesumo evaluate --experiment heatmap --out {folder} first)")
        rows = json.loads(path.read_text())
        if twice := summary.keys() & rows.keys():
            raise SystemExit(f"{folder}: {', '.join(sorted(twice))} in an earlier folder too; name each policy once")
        summary.update(rows)
    print(table(summary, a.policy, a.threshold))
    return 0


if __name__ == "__main__":
    sys.exit(main())
