#!/usr/bin/env python3
"""Two policies seed by seed: on how many of the same episodes one wins and the other loses, and whether that is luck.

    python tools/paired_seeds.py results/selection-v3-curriculum \\
        ppo:runs/v3-curriculum-s1-20m/model.zip ppo:models/curriculum/model.zip

Two policies evaluated on the same seeds face the same traffic, so most episodes end alike for both; what
tells them apart is the episodes where exactly one of them succeeds. This pairs the rows of the folders'
``episodes.csv`` by (experiment, cell, seed), counts ``+`` (A succeeds and B fails) and ``−`` (B succeeds
and A fails), and gives the exact two-sided sign test on those (the chance of a split at least this uneven
if either policy were as likely to win each such seed: ``p < 0.05`` is better beyond the seeds' luck) and A's rate
minus B's in points with its 95 % interval (how large a difference these seeds can still hide: ±1 point on
900 pairs that differ on 23). One line per experiment and one for all (where there are two); ``--rule`` picks
the success rule (strict by default, as the headline). ``--event hard_brake`` (or ``ego_at_fault``, or ``creep``:
the ego drove into a standing car after the start, before it merged) pairs an episode's event instead of its
success: ``+`` where A's episode has it and B's not (for these, fewer is better).
The policies may lie in different folders (a checkpoint evaluated apart from the shipped policy), on the same seed
set; a policy's episodes must come from one folder only.

    python tools/paired_seeds.py results/ablation-e1 ppo:runs/abl-e1-combined/model.zip \
        ppo:runs/abl-paper-e1/model.zip --event hard_brake
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from densesumo.evaluation.report import RULE_COLUMNS, row_creep
from densesumo.evaluation.runner import read_rows
from densesumo.stats import paired_difference, paired_wins, sign_test


def outcomes(folders: list[Path], policy: str, column: str) -> dict[tuple[str, str, str], bool]:
    """``policy``'s success (or event: ``column``) by (experiment, cell, seed), from the one folder that holds its
    episodes."""
    found: dict[Path, dict] = {}
    for folder in folders:
        path = folder / "episodes.csv"
        if not path.is_file():
            raise SystemExit(f"{path}: not found (is {folder} a densesumo evaluate folder?)")
        rows = [r for r in read_rows(path, repair=False) if r["policy"] == policy]
        if rows:
            found[folder] = {(r["experiment"], r["cell"], r["seed"]): _value(r, column) for r in rows}
    if not found:
        raise SystemExit(f"{policy}: no episodes in {', '.join(map(str, folders))}")
    if len(found) > 1:
        raise SystemExit(f"{policy}: episodes in {' and '.join(map(str, found))}; name one of them")
    (by_seed,) = found.values()
    if "" in by_seed.values():
        raise SystemExit(f"{policy}: rows without {column} (written by an older densesumo); try another --rule")
    return {k: v == "True" for k, v in by_seed.items()}


EVENTS = ("hard_brake", "ego_at_fault", "creep")
"""Per-episode events ``--event`` pairs: a yielder braked harder than 4.5 m/s², the ego was at fault, the ego drove
into a standing car after the start, before it merged (``densesumo.fault.is_creep``)."""


def _value(row: dict[str, str], column: str) -> str:
    """The row's ``column``; ``ego_at_fault`` is left empty for an episode without a collision: not at fault."""
    if column == "creep":
        return str(row_creep(row))
    if column == "ego_at_fault" and row["outcome"] != "collision":
        return "False"
    return row[column]


def table(a: dict, b: dict, label_a: str, label_b: str, event: str | None = None) -> str:
    plus, minus = (("A succeeds, B fails", "B succeeds, A fails") if event is None else
                   (f"{event} in A's, not B's", f"{event} in B's, not A's"))
    lines = [f"A = {label_a}", f"B = {label_b}", "",
             f"| | paired episodes | {plus} (+) | {minus} (−) | sign test p (two-sided) | A − B, points [95 %] |",
             "|---|---|---|---|---|---|"]
    groups = sorted({key[0] for key in a.keys() & b.keys()})  # the experiments
    for group in groups + ["all"] * (len(groups) > 1):  # one experiment: its line is the total
        keys = [k for k in a.keys() & b.keys() if group in (k[0], "all")]
        plus, minus = paired_wins({k: a[k] for k in keys}, {k: b[k] for k in keys})
        diff, half = paired_difference(plus, minus, len(keys))
        lines.append(f"| {group} | {len(keys)} | {plus} | {minus} | {sign_test(plus, minus):.3g} | "
                     f"{100 * diff:+.1f} ± {100 * half:.1f} |")
    if alone := len(a.keys() ^ b.keys()):
        lines += ["", f"{alone} episodes of one policy only (no pair on that seed) left out"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folders", type=Path, nargs="+", help="densesumo evaluate folders (--out)")
    p.add_argument("a", metavar="A", help="a policy as evaluate named it, e.g. ppo:runs/x/model.zip")
    p.add_argument("b", metavar="B", help="the policy A is compared with")
    p.add_argument("--rule", choices=sorted(RULE_COLUMNS), default="strict", help="the success rule (default strict)")
    p.add_argument("--event", choices=EVENTS, help="pair this event of each episode instead of its success")
    a = p.parse_args(argv)
    if a.a == a.b:
        p.error(f"{a.a}: A and B are the same policy")
    column = a.event or RULE_COLUMNS[a.rule][0]
    wins_a, wins_b = outcomes(a.folders, a.a, column), outcomes(a.folders, a.b, column)
    if not wins_a.keys() & wins_b.keys():
        raise SystemExit(f"{a.a} and {a.b}: no seed in common (another --seed-set, or other cells?)")
    print(table(wins_a, wins_b, a.a, a.b, a.event))
    return 0


if __name__ == "__main__":
    sys.exit(main())
