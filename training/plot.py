"""``densesumo plot-training``: the paper's Fig. 2 — training reward (median of the last 10 episodes)
against env steps, one curve per experiment, from the runs' monitor files.

    densesumo plot-training --run E1=runs/paper-e1:750000,runs/paper-e1-aligned \\
                            --run E2=runs/paper-e1:750000,runs/paper-e2-aligned --out docs/fig2.png

A curve is a chain of run folders, ``DIR[:MAX_STEPS]``: a run initialised from another's checkpoint
continues that run's step count (MAX_STEPS cuts a run at the checkpoint the next one started from).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np


def monitor_episodes(run: Path) -> tuple[np.ndarray, np.ndarray]:
    """(cumulative env steps at each episode end, episode reward), over all segments of a run."""
    def segment(p: Path) -> int:
        return 0 if p.name == "monitor.csv" else int(p.name[len("resume"):-len(".monitor.csv")])

    files = sorted(run.glob("*monitor.csv"), key=segment)
    if not files:
        raise FileNotFoundError(f"{run}: no monitor.csv (is it a training run folder?)")
    steps, rewards, total = [], [], 0
    for f in files:
        start = run / f"resume{segment(f)}.json"
        if start.is_file():  # a resumed segment redoes what the killed one did past its checkpoint
            total = int(json.loads(start.read_text())["from_steps"])
            keep = [k for k, s in enumerate(steps) if s <= total]
            steps, rewards = [steps[k] for k in keep], [rewards[k] for k in keep]
        lines = f.read_text().splitlines()
        for row in csv.DictReader(ln for ln in lines if not ln.startswith("#")):
            # SubprocVecEnv workers run in parallel: an episode's steps add to the run's total
            total += int(row["l"])
            steps.append(total)
            rewards.append(float(row["r"]))
    return np.array(steps), np.array(rewards)


def chain(spec: str) -> tuple[np.ndarray, np.ndarray]:
    xs, ys, offset = [], [], 0
    for part in spec.split(","):
        path, _, cut = part.partition(":")
        s, r = monitor_episodes(Path(path))
        if cut:
            keep = s <= int(cut)
            s, r = s[keep], r[keep]
        xs.append(s + offset)
        ys.append(r)
        offset += int(cut) if cut else (int(s[-1]) if len(s) else 0)
    return np.concatenate(xs), np.concatenate(ys)


def rolling_median(y: np.ndarray, window: int = 10) -> np.ndarray:
    return np.array([np.median(y[max(0, i - window + 1): i + 1]) for i in range(len(y))])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="densesumo plot-training", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", action="append", required=True, metavar="LABEL=DIR[:MAX],DIR...")
    p.add_argument("--out", type=Path, default=Path("fig2_training.png"))
    p.add_argument("--window", type=int, default=10, help="median over this many last episodes")
    p.add_argument("--mark", action="append", default=[], metavar="STEPS:LABEL",
                   help="a vertical line at STEPS, e.g. 750000:'aligned success rule'")
    args = p.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for spec in args.run:
        label, _, dirs = spec.partition("=")
        if not dirs:
            p.error(f"--run {spec!r}: expected LABEL=DIR[,DIR...]")
        x, y = chain(dirs)
        ax.plot(x, rolling_median(y, args.window), label=label, linewidth=1.0)
        print(f"{label}: {len(y)} episodes, {int(x[-1]) if len(x) else 0} steps, "
              f"last median reward {rolling_median(y, args.window)[-1]:.1f}")
    for m in args.mark:
        steps, _, label = m.partition(":")
        ax.axvline(float(steps), color="grey", linestyle="--", linewidth=0.8)
        ax.annotate(label, (float(steps), 0.02), xycoords=("data", "axes fraction"), rotation=90,
                    fontsize=8, color="grey", ha="right", va="bottom")
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"reward (median of last {args.window} episodes)")
    ax.set_title("Training reward (paper Fig. 2)")
    ax.grid(alpha=0.3)
    ax.legend()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120, bbox_inches="tight")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
