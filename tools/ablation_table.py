#!/usr/bin/env python3
"""docs/ablation.md's table from a ``densesumo evaluate`` folder of the ablation's runs.

    python tools/ablation_table.py results/ablation-e1 --control ppo:runs/abl-paper-e1/model.zip

One row per policy of the folder (its one cell): the preset it was trained with and that preset's change
(``training/presets.py``, ``RECIPES``; read from the run's ``config.json`` for ``ppo:runs/<run>/…``), strict
success with its 95 % interval, the paper rule's, and the seeds it wins and loses against ``--control`` (the
same seeds, so a change shows beside the seeds' own luck: "+12 / −5" = 12 seeds the row wins that the control
loses, 5 the other way); then ego-at-fault collisions, the same on winnable seeds (outside the dense-start
ceiling), hard-brake episodes and M1 (time to merge over strict successes). A variant of a policy — ``shield:``,
``shield-ahead:`` (behind a safety shield) or ``ppo-mode:`` (acting on the Beta mode) — stands under its
policy's row and is paired against the control played the same way where the folder has that row.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from densesumo.stats import paired_wins
from training.presets import description

REPO = Path(__file__).resolve().parent.parent


VARIANTS = {"shield:": "behind the shield", "shield-ahead:": "behind the shield that watches ahead",
            "ppo-mode:": "acting on the Beta mode"}
"""The spec prefixes that play a trained policy another way, and how a row says so: the shields wrap a policy
spec, ``ppo-mode:`` stands for ``ppo:``."""
PAIRED = {"shield:": "shielded", "shield-ahead:": "both behind shield-ahead", "ppo-mode:": "both on the mode"}
WRAPPERS = ("shield:", "shield-ahead:")


def _split(spec: str) -> tuple[str, str]:
    """(how it is played, the policy it plays): ``shield:ppo-mode:P`` → ("shield:ppo-mode:", "ppo:P")."""
    prefix = ""
    while True:
        for v in VARIANTS:
            if spec.startswith(v):
                prefix += v
                spec = spec[len(v):] if v in WRAPPERS else "ppo:" + spec[len(v):]
                break
        else:
            return prefix, spec


def _played(prefix: str, spec: str) -> str:
    """``spec`` (a ``ppo:`` policy) played as ``prefix`` says: the inverse of ``_split``."""
    if not prefix:
        return spec
    v = next(v for v in VARIANTS if prefix.startswith(v))
    rest = _played(prefix[len(v):], spec)
    return v + rest if v in WRAPPERS else v + rest.removeprefix("ppo:")


def _run_of(spec: str) -> Path | None:
    """The run folder of ``ppo:runs/<run>/…`` (or of a variant over it), if it has a config.json."""
    kind, _, path = _split(spec)[1].partition(":")
    parts = Path(path).parts
    if kind != "ppo" or "runs" not in parts:
        return None
    run = REPO.joinpath(*parts[: parts.index("runs") + 2])
    return run if (run / "config.json").is_file() else None


def describe(spec: str, start: str = "") -> str:
    """The preset a run was trained with, its change in words, its steps, and where it started if not ``start``
    (the control's start, which the table's other rows share): another policy, or from scratch."""
    run = _run_of(spec)
    if run is None:
        return "–"
    cfg = json.loads((run / "config.json").read_text())["config"]
    change = description(cfg["preset"])
    prefix = _split(spec)[0]
    steps = f", {cfg['total_steps'] / 1e6:g}M steps"
    init, start_at = cfg.get("init_from", ""), Path(start).resolve()
    is_start = Path(_split(spec)[1].partition(":")[2]).resolve() == start_at
    if start and init and not is_start and Path(init).resolve() != start_at:
        steps += f" from `{init}`"
    elif start and not init and not is_start:
        steps += " from scratch"
    steps += "".join(f", {how}" for v, how in VARIANTS.items() if v in prefix)
    change = change.replace("|", "\\|")  # a table cell: |t| would split it
    return f"`{cfg['preset']}`: {change}{steps}" if change else f"`{cfg['preset']}`{steps}"


def _wins(rows: list[dict], spec: str, control: str) -> tuple[int, int]:
    won = {}
    for r in rows:
        won.setdefault(r["policy"], {})[r["seed"]] = r["strict_success"] == "True"
    return paired_wins(won[spec], won[control])


def _pct(cell: dict, key: str) -> str:
    """A rate as %, or – where the folder's summary predates it (``densesumo evaluate --out`` rebuilds it)."""
    return "–" if cell.get(key) is None else f"{100 * cell[key]:.1f}"


def table(folder: Path, control: str | None, cell: str | None = None) -> str:
    summary = json.loads((folder / "summary.json").read_text())
    cells = sorted({c for p in summary.values() for c in p})
    if cell is None and len(cells) != 1:
        raise SystemExit(f"{folder}: cells {', '.join(cells)}; choose one with --cell")
    cell = cell or cells[0]
    if cell not in cells:
        raise SystemExit(f"--cell {cell}: not in {folder} (it has: {', '.join(cells)})")
    if control is not None and control not in summary:
        raise SystemExit(f"--control {control}: not in {folder} (it has: {', '.join(summary)})")
    with (folder / "episodes.csv").open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["cell"] == cell]
    meta = folder / "meta.json"
    seed_set = json.loads(meta.read_text())["runs"][-1].get("seed_set", "evaluation") if meta.is_file() else "?"
    out = [f"{cell}, {next(iter(summary.values()))[cell]['n']} {seed_set} seeds",
           "",
           "| policy | trained with | strict % [95 %] | paper % | vs the control | at fault % | "
           "at fault, winnable % | hard-brake % | M1 (s) |",
           "|---|---|---|---|---|---|---|---|---|"]
    # the start (the control's --init-from, or a policy of no run) first, then the control, then the changes;
    # each variant (shield:, ppo-mode:) under its policy's row, paired with the control played the same way
    control_run = _run_of(control) if control is not None else None
    start = json.loads((control_run / "config.json").read_text())["config"].get("init_from", "") if control_run else ""

    def rank(p: str) -> int:
        if _run_of(p) is None or (start and Path(p.partition(":")[2]).resolve() == Path(start).resolve()):
            return -1
        return 0 if p == control else 1

    played = {p: _split(p) for p in summary}  # spec → (how it is played, the policy it plays)
    first: dict[str, int] = {}
    for i, p in sorted(enumerate(summary), key=lambda ip: (bool(played[ip[1]][0]), ip[0])):  # played plain first
        first.setdefault(played[p][1], i)
    order = sorted(summary, key=lambda p: (rank(played[p][1]), first[played[p][1]], played[p][0]))
    for spec in order:
        c = summary[spec][cell]
        lo, hi = c["success_ci95"]
        prefix = played[spec][0]
        twin = _played(prefix, control) if control is not None and prefix else None
        paired = twin if twin in summary else control
        vs = "–"
        if paired is not None and spec != paired:
            w, lost = _wins(rows, spec, paired)
            vs = f"+{w} / −{lost}" + (f" ({', '.join(PAIRED[v] for v in VARIANTS if v in prefix)})"
                                      if paired != control else "")
        out.append(f"| `{spec}` | {describe(spec, start)} "
                   f"| **{100 * c['success_rate']:.1f}** [{100 * lo:.0f}–{100 * hi:.0f}] "
                   f"| {100 * c['paper_success_rate']:.1f} | {vs} | {100 * c['at_fault_collision_rate']:.1f} "
                   f"| {_pct(c, 'at_fault_winnable_rate')} | {100 * c['hard_brake_rate']:.0f} "
                   f"| {c['time_to_merge_s']['mean']:.1f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", type=Path)
    p.add_argument("--control", help="the policy the others are paired against (the paper preset's run)")
    p.add_argument("--cell", help="the cell of a folder with several (e.g. E1/mixed/N60/gap0.5/L3)")
    a = p.parse_args(argv)
    if not (a.folder / "summary.json").is_file():
        raise SystemExit(f"{a.folder / 'summary.json'}: not found (run densesumo evaluate --out {a.folder} first)")
    print(table(a.folder, a.control, a.cell))
    return 0


if __name__ == "__main__":
    sys.exit(main())
