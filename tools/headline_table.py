#!/usr/bin/env python3
"""The headline table of a ``densesumo evaluate`` folder: success per policy and paper-tables cell, strict
(paper rule · authors' scoring), the paper's numbers beside, and the seeds' dense-start ceiling.

    python tools/headline_table.py results/paper-tables [--policy SPEC ...]

Prints markdown (what the README and docs/results.md show, from the folder's ``summary.json``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from densesumo.evaluation.report import PAPER, policy_label
from densesumo.experiments import DRIVERS, EXPERIMENTS

SHORT = {"cooperative": "coop.", "mixed": "mixed", "aggressive": "aggr."}


def table(summary: dict, policies: list[str]) -> str:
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

    def share(key: str) -> list[str]:
        return ["–" if s is None or s.get(key) is None else f"{100 * s[key]:.1f} %" for s in firsts]

    lines.append("| dense-start ceiling of these seeds | " + " | ".join(share("dense_start_ceiling")) + " |")
    if any(s is not None and s.get("success_bound") is not None for s in firsts):
        lines.append("| no room to merge (too close to the lane end) | " + " | ".join(share("no_room_share")) + " |")
        lines.append("| winnable: outside both (a policy wins no more, but for a few ceiling seeds) | "
                     + " | ".join(share("success_bound")) + " |")
    n = {s["n"] for p in policies for s in summary.get(p, {}).values()}
    lines.append("")
    lines.append(f"Success in % over {', '.join(map(str, sorted(n)))} evaluation seeds per cell: **strict** "
                 "(paper rule · authors' scoring), every rule from the same run.")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", type=Path, help="a densesumo evaluate --out folder")
    p.add_argument("--policy", nargs="+", help="policies to show, in order (default: every one in the folder)")
    args = p.parse_args(argv)
    path = args.folder / "summary.json"
    if not path.is_file():
        p.error(f"{path}: not found; run densesumo evaluate into {args.folder} first")
    summary = json.loads(path.read_text())
    print(table(summary, args.policy or list(summary)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
