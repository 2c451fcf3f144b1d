#!/usr/bin/env python3
"""What every policy of some evaluation folders wins together: per cell, the seeds at least one of them wins.

    python tools/seed_union.py results/paper-tables results/paper-tables-shield-ahead

For each cell of the folders' ``episodes.csv``: the policies that played it and the seeds all of them
played, the share of those won (by ``--rule``, strict by default) by the best policy alone and by at least
one of them (an oracle that picks the policy per seed: what no ensemble of these policies can beat), and how
the seeds none of them wins split: the dense-start ceiling (full braking still collides), no room to merge, boxed
in by the lane-0 queue, and the rest — seeds nothing shows to be lost that every policy still loses; and the share
of the *reachable* seeds (outside all three) that the best policy and at least one of them win; and the seeds on
which most of the policies (at least half) creep — drive into a standing car after the start, before merging
(``densesumo.fault.is_creep``) — with how many of those none wins and how many are boxed in. The three bounds
come from the folders' own ``ceiling.json`` (``densesumo evaluate`` measures them for every seed it plays), or
from ``--bound`` (the JSON of ``tools/dense_start_bound.py`` for the same seeds) where given; a cell whose seeds
no folder measured all three bounds for shows – there. The same policy in two folders (a shield before and after a
change) counts as two.
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path

from densesumo.evaluation.report import row_creep

RULES = {"strict": "strict_success", "paper": "paper_success", "authors": "authors_success"}


def read(folders: list[Path]) -> dict[str, dict[str, dict[int, dict[str, str]]]]:
    """cell → "policy (folder)" → seed → its row, over every folder's episodes.csv (the same policy in two
    folders, e.g. a shield before and after a change, is two entries)."""
    out: dict[str, dict[str, dict[int, dict[str, str]]]] = defaultdict(lambda: defaultdict(dict))
    for folder in folders:
        path = folder / "episodes.csv"
        if not path.is_file():
            raise SystemExit(f"{path}: not found (a densesumo evaluate folder has one)")
        with path.open(newline="") as f:
            for row in csv.DictReader(f):
                out[row["cell"]][f"{row['policy']} ({folder.name})"][int(row["seed"])] = row
    return out


BOUNDS = ("seeds", "no_room", "boxed")
"""A bound JSON's (and ``ceiling.json``'s) seed lists: the dense-start ceiling, no room to merge, boxed in."""


def folder_bounds(folders: list[Path]) -> dict[str, dict[str, set[int]]]:
    """cell → the three bounds' seeds and the seeds all three were measured for, over the folders'
    ``ceiling.json`` (a file from before the boxed-in seeds were measured adds nothing)."""
    out: dict[str, dict[str, set[int]]] = defaultdict(lambda: {k: set() for k in (*BOUNDS, "measured")})
    for folder in folders:
        path = folder / "ceiling.json"
        if not path.is_file():
            continue
        for cell, c in json.loads(path.read_text()).items():
            measured = set(c.get("measured", [])) & set(c.get("boxed_measured", []))
            for k in BOUNDS:
                out[cell][k] |= set(c.get(k, [])) & measured
            out[cell]["measured"] |= measured
    return out


def bound_of(bound: dict, cell: str) -> dict | None:
    """The bound JSON's entry for ``cell`` (an id such as E1/mixed/N60/gap0.5/L3): keyed "E1 mixed" for the
    tables' cells, by the id otherwise."""
    cells = bound["cells"]
    return cells.get(cell) or cells.get(" ".join(cell.split("/")[:2]))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folders", type=Path, nargs="+")
    p.add_argument("--rule", choices=sorted(RULES), default="strict")
    p.add_argument("--bound", type=Path, help="the JSON of tools/dense_start_bound.py for these seeds (default: "
                   "the bounds the folders' ceiling.json measured)")
    a = p.parse_args(argv)
    if a.bound and not a.bound.is_file():
        p.error(f"--bound {a.bound}: not found (python tools/dense_start_bound.py --json writes it)")
    bound = json.loads(a.bound.read_text()) if a.bound else None
    if a.bound and "cells" not in bound:
        raise SystemExit(f"{a.bound}: not a JSON of tools/dense_start_bound.py (no 'cells')")
    column = RULES[a.rule]
    cells = read(a.folders)
    measured = folder_bounds(a.folders)

    def bounds(cell: str, seeds: set[int]) -> list[set[int]] | None:
        """The cell's three bounds (ceiling, no room, boxed in) for these seeds, or None where not all measured."""
        if bound:
            b = bound_of(bound, cell)
            if b is None:
                raise SystemExit(f"{a.bound}: no cell {cell}")
            return [set(b.get(k, [])) for k in BOUNDS]
        m = measured.get(cell)
        return [m[k] for k in BOUNDS] if m and seeds <= m["measured"] else None

    print("| cell | policies | seeds | best policy alone | won by at least one "
          f"({a.rule}) | won by none: the ceiling | no room | boxed in | the rest | reachable seeds | of them: won by "
          "the best policy | by at least one | most policies creep | of them: won by none | boxed in |")
    print("|" + "---|" * 15)
    for cell, by_policy in sorted(cells.items()):
        seeds = set.intersection(*(set(s) for s in by_policy.values()))
        if not seeds:
            continue
        wins = {policy: {s for s in seeds if rows[s][column] == "True"} for policy, rows in by_policy.items()}
        won = set().union(*wins.values())
        best = max(map(len, wins.values()))
        line = (f"| {cell} | {len(by_policy)} | {len(seeds)} | {100 * best / len(seeds):.1f} % | "
                f"{100 * len(won) / len(seeds):.1f} % |")
        creeps = {s for s in seeds if 2 * sum(row_creep(rows[s]) for rows in by_policy.values()) >= len(by_policy)}
        tail = f" {len(creeps)} | {len(creeps - won)} |"
        parts = bounds(cell, seeds)
        if parts is None:
            print(line + " – |" * 7 + tail + " – |")
            continue
        lost = seeds - won
        named = set().union(*parts)
        line += "".join(f" {len(lost & part)} |" for part in parts) + f" {len(lost - named)} |"
        reach = seeds - named
        best_reach = max(len(w & reach) for w in wins.values())
        line += (f" {len(reach)} | {100 * best_reach / len(reach):.1f} % | "
                 f"{100 * len(won & reach) / len(reach):.1f} % |") if reach else " 0 | – | – |"
        print(line + tail + f" {len(creeps & parts[2])} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
