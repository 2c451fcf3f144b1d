"""``densesumo plot-training``: the paper's Fig. 2 — training reward (median of the last 10 episodes), or the
success rate on the validation seeds, against env steps, one curve per experiment, from the runs' logs.

    densesumo plot-training --run E1=runs/paper-e1:750000,runs/paper-e1-aligned \\
                            --run E2=runs/paper-e1:750000,runs/paper-e2-aligned --out docs/fig2.png
    densesumo plot-training --metric strict --run E1=runs/calibrated-e1-s1 --run E1=runs/calibrated-e1-s2 \\
                            --level "E1=0.905:paper (its rule)" --out docs/fig2_seeds.png

A curve is a chain of run folders, ``DIR[:MAX_STEPS]``: a run initialised from another's checkpoint
continues that run's step count (MAX_STEPS cuts a run at the checkpoint the next one started from). An
existing ``--out`` is redrawn only with ``--force``.
Several ``--run`` with the same label are training seeds of one experiment: the plot shows their mean and,
shaded, their range (min to max) over the steps all of them reached. ``--metric``: ``reward`` (monitor
files), ``success`` or ``strict`` (the paper's or the strict rule, ``eval.csv``: validation seeds, since benchmark
version 3 100 every 500k steps, before 20 every 200k). ``--level LABEL=VALUE[:TEXT]`` marks a reported level,
e.g. the paper's success rate; ``--title`` names the figure (default: the paper's Fig. 2).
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


def eval_curve(run: Path, column: str) -> tuple[np.ndarray, np.ndarray]:
    """(steps, value) of one column of a run's ``eval.csv`` (validation success every ``eval_every`` steps)."""
    path = run / "eval.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{run}: no eval.csv (is it a training run folder?)")
    rows = [r for r in csv.DictReader(path.open()) if r.get(column)]
    if not rows:
        raise ValueError(f"{path}: no {column!r} column with values")
    return np.array([int(r["timesteps"]) for r in rows]), np.array([float(r[column]) for r in rows])


METRICS = {"reward": None, "success": "success_rate", "strict": "strict_success_rate"}


def chain(spec: str, metric: str = "reward") -> tuple[np.ndarray, np.ndarray]:
    xs, ys, offset = [], [], 0
    for part in spec.split(","):
        path, _, cut = part.partition(":")
        s, r = monitor_episodes(Path(path)) if metric == "reward" else eval_curve(Path(path), METRICS[metric])
        if cut:
            keep = s <= int(cut)
            s, r = s[keep], r[keep]
        xs.append(s + offset)
        ys.append(r)
        offset += int(cut) if cut else (int(s[-1]) if len(s) else 0)
    return np.concatenate(xs), np.concatenate(ys)


def seed_band(curves: list[tuple[np.ndarray, np.ndarray]], points: int = 200
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x, mean, min, max) of several seeds' curves on a common grid over the steps every one of them reached."""
    lo = max(float(x[0]) for x, _ in curves)
    hi = min(float(x[-1]) for x, _ in curves)
    if hi < lo:
        raise ValueError("the runs of a label share no range of steps")
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    ys = np.array([np.interp(grid, x, y) for x, y in curves])
    return grid, ys.mean(axis=0), ys.min(axis=0), ys.max(axis=0)


def rolling_median(y: np.ndarray, window: int = 10) -> np.ndarray:
    return np.array([np.median(y[max(0, i - window + 1): i + 1]) for i in range(len(y))])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="densesumo plot-training", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", action="append", required=True, metavar="LABEL=DIR[:MAX],DIR...",
                   help="a curve; the same LABEL again adds a training seed to it")
    p.add_argument("--metric", choices=sorted(METRICS), default="reward")
    p.add_argument("--out", type=Path, default=Path("fig2_training.png"))
    p.add_argument("--window", type=int, default=10, help="median over this many last episodes (reward)")
    p.add_argument("--mark", action="append", default=[], metavar="STEPS:LABEL",
                   help="a vertical line at STEPS, e.g. 750000:'aligned success rule'")
    p.add_argument("--level", action="append", default=[], metavar="LABEL=VALUE[:TEXT]",
                   help="a horizontal line for LABEL's curve, e.g. 'E1=0.905:paper'")
    p.add_argument("--title", default="Training (paper Fig. 2)", help="the figure's title")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    args = p.parse_args(argv)
    if args.out.exists() and not args.force:
        p.error(f"--out {args.out}: exists already; choose another file or pass --force to redraw it")
    if args.window < 1:
        p.error(f"--window {args.window}: must be at least 1")
    groups: dict[str, list[str]] = {}
    for spec in args.run:
        label, _, dirs = spec.partition("=")
        if not dirs:
            p.error(f"--run {spec!r}: expected LABEL=DIR[,DIR...]")
        groups.setdefault(label, []).append(dirs)
    levels = []
    for lv in args.level:
        label, _, rest = lv.partition("=")
        value, _, text = rest.partition(":")
        try:
            levels.append((label, float(value), text or f"{label} reported"))
        except ValueError:
            p.error(f"--level {lv!r}: expected LABEL=VALUE[:TEXT] with a number")
        if label not in groups:
            p.error(f"--level {lv!r}: no --run has the label {label!r}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    if len(groups) > 10:  # past the default cycle's 10 colours two curves would share one
        ax.set_prop_cycle(color=plt.get_cmap("tab20").colors)
    colours = {}
    for label, specs in groups.items():
        try:
            curves = [chain(d, args.metric) for d in specs]
        except (FileNotFoundError, ValueError) as exc:
            p.error(str(exc))
        if args.metric == "reward":
            curves = [(x, rolling_median(y, args.window)) for x, y in curves]
        if len(curves) == 1:
            x, y = curves[0]
            (line,) = ax.plot(x, y, label=label, linewidth=1.0)
            last = y[-1] if len(y) else float("nan")
            print(f"{label}: 1 run, {int(x[-1]) if len(x) else 0} steps, last {args.metric} {last:.3f}")
        else:
            x, mean, lo, hi = seed_band(curves)
            (line,) = ax.plot(x, mean, label=f"{label} (mean of {len(curves)} seeds)", linewidth=1.2)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
            print(f"{label}: {len(curves)} runs over {int(x[0])}–{int(x[-1])} steps, "
                  f"last {args.metric} mean {mean[-1]:.3f} (range {lo[-1]:.3f}–{hi[-1]:.3f})")
        colours[label] = line.get_color()
    for label, value, text in levels:
        ax.axhline(value, color=colours[label], linestyle=":", linewidth=1.0)
        ax.annotate(text, (0.01, value), xycoords=("axes fraction", "data"), fontsize=8, color=colours[label],
                    va="bottom")
    for m in args.mark:
        steps, _, label = m.partition(":")
        ax.axvline(float(steps), color="grey", linestyle="--", linewidth=0.8)
        ax.annotate(label, (float(steps), 0.02), xycoords=("data", "axes fraction"), rotation=90,
                    fontsize=8, color="grey", ha="right", va="bottom")
    ax.set_xlabel("env steps")
    ylabel = {"reward": f"reward (median of last {args.window} episodes)",
              "success": "success on the validation seeds (paper rule)",
              "strict": "success on the validation seeds (strict rule)"}[args.metric]
    ax.set_ylabel(ylabel)
    ax.set_title(args.title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right" if args.metric != "reward" else "best")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120, bbox_inches="tight")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
