"""``densesumo sweep-mpc``: all 50 MPC(s, c_f, c_m) variants on tuning seeds, E1 and E2; the top two.

    densesumo sweep-mpc --episodes 10 --workers 2 --out results/mpc_sweep

The paper ran every variant and reported its two best; so does this, on tuning seeds
(``TUNING_SEED_BASE + k``) disjoint from the evaluation seeds, mixed drivers, 3 lanes, N = 60.
Writes ``episodes.csv`` (resumable, like ``densesumo evaluate``), ``sweep.csv`` and ``sweep.md``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from pathlib import Path

from densesumo import BENCHMARK_VERSION
from densesumo.atomic import write_text
from densesumo.baselines.mpc import ALL_VARIANTS, parse_variant
from densesumo.errors import UserError
from densesumo.evaluation.experiments import DRIVERS, Cell
from densesumo.evaluation.lock import FolderLock
from densesumo.evaluation.report import summarize
from densesumo.evaluation.runner import RowWriter, plan_tasks, read_rows, run_local
from densesumo.provenance import check_benchmark_version
from densesumo.seeds import tuning_seeds


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="densesumo sweep-mpc", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=10, help="tuning episodes per variant and experiment")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--drivers", default="mixed")
    p.add_argument("--variants", nargs="+", default=list(ALL_VARIANTS))
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    if args.episodes < 1:
        raise UserError(f"--episodes {args.episodes}: must be at least 1")
    if args.workers < 1:
        raise UserError(f"--workers {args.workers}: must be at least 1")
    for v in args.variants:
        parse_variant(v)
    if args.drivers not in DRIVERS:
        raise UserError(f"--drivers {args.drivers!r}: one of {', '.join(DRIVERS)}")
    cells = [Cell("E1", args.drivers, 60, 0.5), Cell("E2", args.drivers, 60, 0.5)]
    if args.out.exists() and not args.out.is_dir():
        raise UserError(f"--out {args.out}: is a file, not a folder; choose a folder")
    args.out.mkdir(parents=True, exist_ok=True)
    with FolderLock(args.out, "densesumo sweep-mpc", "--out"):  # two sweeps into one folder would count twice
        return _sweep(args, cells)


def _sweep(args, cells) -> int:
    path = args.out / "episodes.csv"
    version = args.out / "benchmark.json"
    done_rows = read_rows(path)
    if done_rows:
        check_benchmark_version(json.loads(version.read_text())["benchmark_version"] if version.exists() else None,
                                f"--out {args.out}", "sweep into a new --out folder")
    write_text(version, json.dumps({"benchmark_version": BENCHMARK_VERSION}) + "\n")
    done = {(r["policy"], r["cell"], r["seed"]) for r in done_rows}
    tasks = [t for t in plan_tasks(args.variants, cells, tuning_seeds(args.episodes)) if t.key not in done]
    print(f"{len(args.variants)} variants × 2 experiments × {args.episodes} tuning episodes: "
          f"{len(tasks)} to run", flush=True)
    writer = RowWriter(path)
    count = 0

    def on_row(row):
        nonlocal count
        writer.write(row)
        count += 1
        if count % 25 == 0 or count == len(tasks):
            print(f"[{count}/{len(tasks)}]", flush=True)

    try:
        run_local(tasks, args.workers, on_row)
    finally:
        writer.close()
    summary = summarize([r for r in read_rows(path) if r["policy"] in args.variants])
    table = []
    for policy, cells_s in summary.items():
        for s in cells_s.values():
            table.append({"experiment": s["experiment"], "variant": policy, "n": s["n"],
                          "success_rate": s["success_rate"], "relaxed_success_rate": s["relaxed_success_rate"],
                          "time_to_merge_s": s["time_to_merge_s"]["mean"],
                          "min_distance_m": s["min_distance_m"]["mean"]})
    table.sort(key=lambda r: (r["experiment"], -r["success_rate"], -r["relaxed_success_rate"], r["variant"]))
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, list(table[0]))
    w.writeheader()
    w.writerows(table)
    write_text(args.out / "sweep.csv", buf.getvalue())
    md = ["# MPC sweep (tuning seeds, mixed drivers, 3 lanes, N = 60)", ""]
    best = {}
    for exp in ("E1", "E2"):
        rows = [r for r in table if r["experiment"] == exp]
        best[exp] = [r["variant"] for r in rows[:2]]
        md += [f"## {exp}: top two {', '.join(best[exp])}", "", "| variant | n | success | relaxed | M1 (s) | M2 (m) |",
               "|---|---|---|---|---|---|"]
        for r in rows:
            m1 = "–" if r["time_to_merge_s"] is None else f"{r['time_to_merge_s']:.2f}"
            m2 = "–" if r["min_distance_m"] is None else f"{r['min_distance_m']:.2f}"
            md.append(f"| {r['variant']} | {r['n']} | {100 * r['success_rate']:.0f}% | "
                      f"{100 * r['relaxed_success_rate']:.0f}% | {m1} | {m2} |")
        md.append("")
    write_text(args.out / "sweep.md", "\n".join(md))
    for exp, b in best.items():
        print(f"{exp}: top two {b}")
    return 0


DEFAULT_SWEEP = Path(__file__).resolve().parent.parent.parent / "results" / "mpc_sweep" / "sweep.csv"
FALLBACK_BEST = {"E1": "mpc:3,0.25,2", "E2": "mpc:3,0.1,1"}


def best_variant(experiment: str, sweep_csv: Path = DEFAULT_SWEEP) -> str:
    """The top MPC variant of ``experiment`` in a sweep's ``sweep.csv`` (its rows are sorted best first);
    without a sweep on disk, the first version's pick (``FALLBACK_BEST``)."""
    if sweep_csv.is_file():
        with sweep_csv.open(newline="") as f:
            for row in csv.DictReader(f):
                if row["experiment"] == experiment:
                    return row["variant"]
    return FALLBACK_BEST[experiment]


if __name__ == "__main__":
    sys.exit(main())
