#!/usr/bin/env python3
"""The README's Tables II/III from a ``densesumo evaluate`` folder, with training seeds pooled into mean ± std.

    python tools/seed_table.py results/paper-tables \\
        --group "PPO E1=ppo:runs/calibrated-e1-s2/model.zip,ppo:runs/calibrated-e1-s3/model.zip" \\
        --policy mpc:3,0.25,2 rule

For every row (a policy, or a group of policies = the training seeds of one recipe) and every cell of the
folder's ``summary.json``: strict success % (bold) with the paper's rule in brackets; a group shows the mean
± the standard deviation over its members (ddof = 1) for both. ``--metric`` adds other rows per policy:
``m1`` (time to merge, s, over strictly successful episodes), ``hard-brake`` (% of episodes), ``at-fault``
(% of episodes with an ego-at-fault collision), ``at-fault-winnable`` (the same on the seeds outside the
dense-start ceiling: where braking in time would have saved the ego; needs the folder's ceiling.json),
``creep`` (% of episodes in which the ego drove into a standing car after the start, before it merged:
``densesumo.fault.is_creep``),
``winnable`` (strict success on the seeds outside the ceiling and with room to merge, where a policy can win),
``reachable`` (the same outside the seeds boxed in by the lane-0 queue too; needs a ceiling.json that has them).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def _pct(key: str):
    """A cell's share ``key`` in %, None where the folder lacks it (no ceiling.json, or an older one)."""
    return lambda c: None if c.get(key) is None else 100 * c[key]


METRICS = {
    "m1": ("M1 time to merge (s)", lambda c: c["time_to_merge_s"]["mean"], "{:.1f}"),
    "hard-brake": ("hard-brake episodes (%)", _pct("hard_brake_rate"), "{:.0f}"),
    "at-fault": ("ego-at-fault collisions (%)", _pct("at_fault_collision_rate"), "{:.0f}"),
    "at-fault-winnable": ("ego-at-fault collisions on winnable seeds (%)", _pct("at_fault_winnable_rate"), "{:.1f}"),
    "creep": ("creeps: into a standing car after the start, unmerged (%)", _pct("creep_rate"), "{:.1f}"),
    "winnable": ("strict success on the winnable seeds (%)", _pct("winnable_success_rate"), "{:.1f}"),
    "reachable": ("strict success on the reachable seeds (%)", _pct("reachable_success_rate"), "{:.1f}"),
}


def _fmt(values: list[float], fmt: str) -> str:
    vals = [v for v in values if v is not None and np.isfinite(v)]
    if not vals:
        return "–"
    if len(values) == 1:
        return fmt.format(vals[0])
    return f"{fmt.format(np.mean(vals))} ± {fmt.format(np.std(vals, ddof=1))}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", type=Path)
    p.add_argument("--group", action="append", default=[], metavar="LABEL=SPEC,SPEC,…")
    p.add_argument("--policy", nargs="*", default=[], help="single policies, one row each")
    p.add_argument("--metric", nargs="*", default=[], choices=sorted(METRICS))
    p.add_argument("--experiment", choices=("E1", "E2"), default=None, help="only this experiment's cells")
    a = p.parse_args(argv)
    path = a.folder / "summary.json"
    if not path.is_file():
        raise SystemExit(f"{path}: not found (run densesumo evaluate --out {a.folder} first)")
    summary = json.loads(path.read_text())
    rows: list[tuple[str, list[str]]] = []
    for g in a.group:
        label, sep, specs = g.partition("=")
        if not sep or not specs:
            raise SystemExit(f"--group {g!r}: expected LABEL=SPEC,SPEC,…")
        rows.append((label, specs.split(",")))
    rows += [(s, [s]) for s in a.policy]
    for _, specs in rows:
        for s in specs:
            if s not in summary:
                raise SystemExit(f"{s!r} is not in {path}; it has: {', '.join(summary)}")
    order = {"cooperative": 0, "mixed": 1, "aggressive": 2}
    # the cells any row's policy has; a row shows – in a cell one of its policies was not played in
    cells = sorted({c for _, specs in rows for s in specs for c in summary[s]}
                   if rows else set(next(iter(summary.values()), {})))
    cells = [c for c in cells if a.experiment is None or c.startswith(a.experiment + "/")]
    cells.sort(key=lambda c: (c.split("/")[0], order.get(c.split("/")[1], 3), c))
    names = [" ".join(c.split("/")[:2]).replace("cooperative", "coop.").replace("aggressive", "aggr.") for c in cells]
    print("| policy | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(cells))
    for label, specs in rows:
        played = {c: all(c in summary[s] for s in specs) for c in cells}
        out = []
        for c in cells:
            if not played[c]:
                out.append("–")
                continue
            strict = [100 * summary[s][c]["success_rate"] for s in specs]
            paper = [100 * summary[s][c]["paper_success_rate"] for s in specs]
            out.append(f"**{_fmt(strict, '{:.0f}')}** ({_fmt(paper, '{:.0f}')})")
        print(f"| {label} | " + " | ".join(out) + " |")
        for m in a.metric:
            name, get, fmt = METRICS[m]
            vals = [_fmt([get(summary[s][c]) for s in specs], fmt) if played[c] else "–" for c in cells]
            print(f"| {label}: {name} | " + " | ".join(vals) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
