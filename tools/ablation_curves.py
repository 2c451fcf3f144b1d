#!/usr/bin/env python3
"""docs/ablation.md's curves: one small panel per ablation run, its validation curve over the control's.

    python tools/ablation_curves.py runs/abl-paper-e1 runs/abl-e1-* --results results/ablation-e1 \\
        --out docs/ablation_curves.png --force

The first run is the control; every other one gets a panel with its strict validation success (``eval.csv``:
100 validation seeds every 500k steps) in colour and the control's in grey, and — where ``--results`` has the
run's final model — its strict success on that folder's seeds (the 300 that decide) as a star at its last step,
the control's as a grey one. A run whose training env put the shield in charge (``e1-shield-trained``) was
validated behind it, and its panel says so. A run without an ``eval.csv`` yet (just started) is left out, named.
An existing ``--out`` is redrawn only with ``--force`` (the docs' own figure: as above).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import textwrap
from pathlib import Path

from training.plot import eval_curve

REPO = Path(__file__).resolve().parent.parent


def final_rate(summary: dict, run: Path) -> float | None:
    """The strict success of ``ppo:<run>/model.zip`` in the results folder's one cell (None: not played)."""
    try:
        spec = f"ppo:{run.resolve().relative_to(REPO)}/model.zip"
    except ValueError:  # a run outside the repository is named by its path as given
        spec = f"ppo:{run}/model.zip"
    cells = summary.get(spec) or {}
    return next(iter(cells.values()))["success_rate"] if len(cells) == 1 else None


def title(run: Path) -> str:
    cfg = json.loads((run / "config.json").read_text())["config"]
    env = cfg.get("env", {})
    shielded = env.get("shield") and env.get("shield_overrides", True)
    name = run.name.removeprefix("abl-")  # a second run of a preset is named for its folder too
    label = cfg["preset"] if name == cfg["preset"] else f"{cfg['preset']} ({name})"
    return label + (", validated behind the shield" if shielded else "")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", type=Path, help="the control's run folder first, then the others")
    p.add_argument("--results", type=Path, help="the evaluate folder of the 300 validation seeds (its stars)")
    p.add_argument("--out", type=Path, default=Path("ablation_curves.png"))
    p.add_argument("--cols", type=int, default=4, help="panels per row (default 4)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    a = p.parse_args(argv)
    if a.cols < 1:
        p.error(f"--cols {a.cols}: must be at least 1")
    if a.out.exists() and not a.force:
        p.error(f"--out {a.out}: exists already; choose another file or pass --force to redraw it")
    for run in a.runs:
        if not (run / "config.json").is_file():
            p.error(f"{run}: no config.json (is it a training run folder?)")
    summary = {}
    if a.results is not None:
        path = a.results / "summary.json"
        if not path.is_file():
            p.error(f"{path}: not found (run densesumo evaluate --out {a.results} first)")
        summary = json.loads(path.read_text())
    control, others = a.runs[0], []
    for run in dict.fromkeys(a.runs[1:]):  # a run named twice (a glob and by hand) gets one panel
        if run.resolve() == control.resolve():
            continue
        if not (run / "eval.csv").is_file():
            print(f"{run}: no eval.csv yet; left out")
            continue
        others.append(run)
    if not others:
        p.error("no run to compare with the control")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = math.ceil(len(others) / a.cols)
    cols = min(a.cols, len(others))
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.3 * rows), sharex=True, sharey=True, squeeze=False)
    cx, cy = eval_curve(control, "strict_success_rate")
    c_final = final_rate(summary, control)
    for ax, run in zip(axes.flat, others, strict=False):
        x, y = eval_curve(run, "strict_success_rate")
        ax.plot(cx / 1e6, cy, color="0.6", linewidth=1.2, marker=".", label="control")
        ax.plot(x / 1e6, y, color="tab:blue", linewidth=1.4, marker=".", label="this run")
        if c_final is not None:
            ax.plot(cx[-1] / 1e6, c_final, "*", color="0.6", markersize=9)
        final = final_rate(summary, run)
        if final is not None:
            ax.plot(x[-1] / 1e6, final, "*", color="tab:blue", markersize=9, label="300 seeds")
        ax.set_title(title(run), fontsize=7)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(others):]:
        ax.axis("off")
    for col in range(cols):  # the lowest panel of each column carries the steps
        ax = axes[(len(others) - 1 - col) // cols, col]
        ax.xaxis.set_tick_params(labelbottom=True)
        ax.set_xlabel("M env steps", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("strict success", fontsize=8)
    axes.flat[0].legend(fontsize=7, loc="lower right")
    heading = (f"Validation strict success (100 seeds every 500k) against the control, {title(control)}"
               + ("; stars: the 300 seeds of " + str(a.results) if summary else ""))
    fig.suptitle(textwrap.fill(heading, width=int(3.0 * cols * 14)), fontsize=9)  # ≈ 14 characters an inch
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=120)
    print(f"wrote {a.out} ({len(others)} panel{'' if len(others) == 1 else 's'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
