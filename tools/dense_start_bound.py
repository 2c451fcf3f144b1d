#!/usr/bin/env python3
"""How many evaluation episodes no jerk-limited ego can win: full braking from the first step still collides.

    python tools/dense_start_bound.py --episodes 100 --json results/dense-start-bound.json
    python tools/dense_start_bound.py --experiment heatmap --episodes 50 --json results/heatmap-bound.json
    python tools/dense_start_bound.py --bound results/dense-start-bound.json --against results/v2-check/episodes.csv

For every cell of an experiment (``paper-tables``: E1/E2 × driver mix; ``heatmap``: Fig. 4's 60 cells of
N × gap_min) and the evaluation seeds of ``densesumo evaluate``
(2·10⁹ + k): the dense-start ceiling (``densesumo.ceiling``), the seeds where braking as hard as jerk
control allows from step 0 still collides before the ego stands still — nearly always lost to a policy that
acts with jerk and steering rate (steering while braking saves a few) — and the seeds whose ego starts too
close to the lane end to merge even on an empty road (``densesumo.ceiling.merge_room``), lost to every
policy. ``densesumo evaluate`` reports both per cell for the seeds it played; this tool prints them alone
and splits a result folder's at-fault collisions by the first.

``--against EPISODES.csv`` (with ``--bound`` the JSON written before) splits each policy's ego-at-fault
collisions in a ``densesumo evaluate`` folder into those on such seeds and the rest.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from densesumo.evaluation.experiments import EXPERIMENTS


def bound(cell, seeds: list[int]) -> dict:
    """The dense-start ceiling of ``seeds`` in ``cell`` (an evaluation ``Cell``; ``densesumo.ceiling``), the
    seeds boxed in by the lane-0 queue (``densesumo.ceiling.boxed_in``) and the share outside all three."""
    from densesumo.ceiling import boxed_in, boxed_seeds, dense_start_ceiling

    kw = cell.scenario_kwargs()
    out = dense_start_ceiling(seeds, **kw).to_dict()
    rooms = boxed_in(seeds, **kw)
    boxed = boxed_seeds(rooms)
    out["boxed"] = boxed
    out["boxed_room_m"] = [round(rooms[s], 3) for s in boxed]
    out["boxed_share"] = len(boxed) / len(seeds)
    out["reachable_share"] = 1.0 - len(set(out["lost"]) | set(boxed)) / len(seeds)
    return out


def key(cell) -> str:
    """A cell's key in the JSON: "E1 mixed" for the paper-tables cells (N = 60, gap 0.5 m, 3 lanes), else its id."""
    from densesumo.experiments import TABLE_GAP_M, TABLE_N

    table = (cell.n_vehicles, cell.gap_min_m, cell.lanes) == (TABLE_N, TABLE_GAP_M, 3)
    return f"{cell.experiment} {cell.drivers}" if table else cell.id


def split_at_fault(bound_json: Path, episodes_csv: Path) -> None:
    import csv

    cells = json.loads(bound_json.read_text())["cells"]
    rows = list(csv.DictReader(episodes_csv.open()))
    print("| policy | episodes | ego-at-fault collisions | on seeds full braking cannot save | in the first 8 steps |")
    print("|---|---|---|---|---|")
    for pol in dict.fromkeys(r["policy"] for r in rows):
        mine = [r for r in rows if r["policy"] == pol]
        fault = [r for r in mine if r["ego_at_fault"] == "True"]
        lost = [r for r in fault if int(r["seed"]) in set(
            (cells.get(" ".join(r["cell"].split("/")[:2])) or cells[r["cell"]])["seeds"])]
        early = [r for r in fault if int(r["steps"]) <= 8]
        print(f"| {pol} | {len(mine)} | {len(fault)} | {len(lost)} | {len(early)} |")


def main(argv: list[str] | None = None) -> int:
    from densesumo.seeds import eval_seeds

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--experiment", choices=("paper-tables", "heatmap"), default="paper-tables")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--json", type=Path, help="write the figures here (refused if the file exists)")
    p.add_argument("--bound", type=Path, help="with --against: the JSON this tool wrote")
    p.add_argument("--against", type=Path, help="a densesumo evaluate episodes.csv to split by the bound")
    args = p.parse_args(argv)
    if args.against:
        if not args.bound or not args.bound.is_file() or not args.against.is_file():
            p.error("--against needs an existing episodes.csv and --bound with an existing JSON of this tool")
        split_at_fault(args.bound, args.against)
        return 0
    if args.episodes < 1:
        p.error(f"--episodes {args.episodes}: must be at least 1")
    if args.json and args.json.exists():
        p.error(f"--json {args.json}: exists already; choose a new file")
    seeds = eval_seeds(args.episodes)
    out = {}
    print("| cell | episodes | full braking from step 0 still collides | classes | no room to merge | "
          "winnable at most | boxed in by the lane-0 queue | reachable at most |\n|---|---|---|---|---|---|---|---|")
    for cell in EXPERIMENTS[args.experiment]():
        r = out[key(cell)] = bound(cell, seeds)
        print(f"| {key(cell)} | {r['episodes']} | {r['collide']} ({100 * r['share']:.1f} %) | {r['classes']} | "
              f"{len(r['no_room'])} ({100 * r['no_room_share']:.1f} %) | {100 * (1 - r['lost_share']):.1f} % | "
              f"{len(r['boxed'])} ({100 * r['boxed_share']:.1f} %) | {100 * r['reachable_share']:.1f} % |",
              flush=True)
    if args.json:
        args.json.write_text(json.dumps({"command": " ".join(["python", "tools/dense_start_bound.py", *sys.argv[1:]]),
                                         "cells": out}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
