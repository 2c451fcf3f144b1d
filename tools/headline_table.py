#!/usr/bin/env python3
"""The headline table of a ``densesumo evaluate`` folder: success per policy and paper-tables cell, strict
(paper rule · authors' scoring), the paper's numbers beside, and the seeds' dense-start ceiling.

    python tools/headline_table.py results/paper-tables [--policy SPEC ...] [--bound results/success-bound.json]

Prints markdown (what the README and docs/results.md show, from the folder's ``summary.json``), with the seeds
boxed in by the lane-0 queue and the share outside all three bounds where the folder has them (its
``ceiling.json``); ``--bound`` (the JSON of ``tools/dense_start_bound.py`` for the same seeds) gives them for a
folder that lacks them.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from densesumo.evaluation.report import PAPER, policy_label
from densesumo.experiments import DRIVERS, EXPERIMENTS

SHORT = {"cooperative": "coop.", "mixed": "mixed", "aggressive": "aggr."}


def table(summary: dict, policies: list[str], bound: dict | None = None) -> str:
    cols = [(e, d) for e in EXPERIMENTS for d in DRIVERS]
    lines = ["| policy | " + " | ".join(f"{e} {SHORT[d]}" for e, d in cols) + " |", "|---|" + "---|" * len(cols)]

    def cell(p, e, d):
        for s in summary.get(p, {}).values():
            if s["experiment"] == e and s["drivers"] == d and s["n_vehicles"] == 60 and s["gap_min_m"] == 0.5:
                return s
        return None

    for p in policies:
        row = []
        for e, d in cols:
            s = cell(p, e, d)
            row.append("–" if s is None else f"**{100 * s['success_rate']:.0f}** "
                       f"({100 * s['paper_success_rate']:.0f} · {100 * s['authors_success_rate']:.0f})")
        lines.append(f"| {policy_label(p)} | " + " | ".join(row) + " |")
    for name in ("PPO (paper)", "MPC"):
        row = []
        for e, d in cols:
            key = next(((ee, k) for ee, k in PAPER if ee == e and k.startswith(name.split(" ")[0])
                        and "SGAN" not in k), None)
            row.append(f"({PAPER[key][d][0]:g})" if key else "–")
        label = "PPO (paper, authors' scoring)" if name.startswith("PPO") else \
            "MPC (paper, relaxed): E1 MPC(3,0.5,2), E2 MPC(3,0.25,2)"
        lines.append(f"| {label} | " + " | ".join(row) + " |")
    firsts = [next((cell(p, e, d) for p in policies if cell(p, e, d) is not None), None) for e, d in cols]

    def share(key: str, of: list[dict | None] = firsts) -> list[str]:
        return ["–" if c is None or c.get(key) is None else f"{100 * c[key]:.1f} %" for c in of]

    lines.append("| dense-start ceiling of these seeds | " + " | ".join(share("dense_start_ceiling")) + " |")
    if any(s is not None and s.get("success_bound") is not None for s in firsts):
        lines.append("| no room to merge (too close to the lane end) | " + " | ".join(share("no_room_share")) + " |")
        lines.append("| winnable: outside both (a policy wins no more, but for a few ceiling seeds) | "
                     + " | ".join(share("success_bound")) + " |")
    of = firsts  # the boxed-in seeds: from the bound where one is given, else from the folder where it has them
    if bound is not None:
        missing = [f"{e} {d}" for e, d in cols if f"{e} {d}" not in bound["cells"]]
        if missing:
            raise ValueError(f"the bound has no cell {', '.join(missing)}")
        of = [bound["cells"][f"{e} {d}"] for e, d in cols]
    if any(c is not None and c.get("reachable_share") is not None for c in of):
        lines.append("| boxed in by the lane-0 queue (measured, not proven: docs/benchmark.md) | "
                     + " | ".join(share("boxed_share", of)) + " |")
        lines.append("| reachable at most: outside all three | " + " | ".join(share("reachable_share", of)) + " |")
    n = {s["n"] for p in policies for s in summary.get(p, {}).values()}
    lines.append("")
    lines.append(f"Success in % over {', '.join(map(str, sorted(n)))} evaluation seeds per cell: **strict** "
                 "(paper rule · authors' scoring), every rule from the same run.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", type=Path, help="a densesumo evaluate --out folder")
    p.add_argument("--policy", nargs="+", help="policies to show, in order (default: every one in the folder)")
    p.add_argument("--bound", type=Path, help="the JSON of tools/dense_start_bound.py for the same seeds")
    args = p.parse_args(argv)
    path = args.folder / "summary.json"
    if not path.is_file():
        p.error(f"{path}: not found; run densesumo evaluate into {args.folder} first")
    summary = json.loads(path.read_text())
    bound = None
    if args.bound:
        if not args.bound.is_file():
            p.error(f"--bound {args.bound}: not found (python tools/dense_start_bound.py --json writes it)")
        bound = json.loads(args.bound.read_text())
        if "cells" not in bound or any({"boxed_share", "reachable_share"} - set(c) for c in bound["cells"].values()):
            p.error(f"--bound {args.bound}: not a JSON of tools/dense_start_bound.py with the boxed-in seeds")
    try:
        print(table(summary, args.policy or list(summary), bound))
    except ValueError as e:
        p.error(f"--bound {args.bound}: {e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
