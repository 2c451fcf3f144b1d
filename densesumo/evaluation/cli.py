"""``densesumo evaluate``: batch evaluation of policies over the paper's experiments.

    densesumo evaluate --policies ppo:models/e1/model.zip mpc:3,0.5,2 rule --experiment paper-tables \\
        --episodes 100 --workers 2 --out results/tables
    densesumo evaluate --policies mpc:3,0.25,2 --experiment heatmap --episodes 20 --out results/heatmap
    densesumo evaluate --policies random --experiments E1 --drivers mixed --n-vehicles 30 60 \\
        --gaps 0.5 4 --episodes 10 --out results/custom

Evaluation seeds are ``EVAL_SEED_BASE + k`` (k = 0 … episodes−1, ``densesumo.seeds``), the same for every
policy and cell, disjoint from training and tuning seeds. ``--seed-set validation`` plays the validation
seeds (``VALIDATION_SEED_BASE + k``) instead: for choosing a model (which checkpoint, which training seed)
without looking at the evaluation seeds; a folder holds one seed set. Running again with the same ``--out`` resumes:
finished episodes (policy, cell, seed) are skipped, nothing is rewritten. ``--backend ray --address
ray://HOST:10001`` (or ``auto``) sends the same episodes to a Ray cluster.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

from densesumo import BENCHMARK_VERSION
from densesumo.atomic import write_text
from densesumo.env import scenario_from_kwargs
from densesumo.errors import UserError
from densesumo.evaluation import experiments as ex
from densesumo.evaluation.lock import FolderLock
from densesumo.evaluation.report import policy_label, write_report
from densesumo.evaluation.runner import IncompatibleResults, RowWriter, plan_tasks, read_rows, run_local, run_ray
from densesumo.provenance import check_benchmark_version
from densesumo.seeds import EVAL_SEED_BASE, VALIDATION_SEED_BASE, eval_seeds, validation_seeds

SEED_SETS = {"evaluation": (EVAL_SEED_BASE, eval_seeds), "validation": (VALIDATION_SEED_BASE, validation_seeds)}


def _seeds(args, n: int) -> list[int]:
    return SEED_SETS[args.seed_set][1](n)


def _meta(args, policies, cells) -> dict:
    from densesumo.provenance import git_commit, package_versions

    return {"command": sys.argv, "benchmark_version": BENCHMARK_VERSION, "git_commit": git_commit(),
            "packages": package_versions(),
            "policies": policies, "episodes_per_cell": args.episodes,
            # every scenario parameter of every cell, defaults included
            "cells": [{**c.to_dict(), "scenario": scenario_from_kwargs(**c.env_kwargs()).to_dict()} for c in cells],
            "seeds": f"{SEED_SETS[args.seed_set][0]} + k, k < {args.episodes}", "seed_set": args.seed_set,
            "backend": args.backend,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S")}


def build_cells(args) -> list[ex.Cell]:
    """The cells to run, each one's scenario validated (a bad --n-vehicles, --gaps, --experiments or --drivers
    is a one-line user error here, before any folder or file is made)."""
    try:
        if args.experiment == "custom":
            cells = ex.custom(args.experiments, args.drivers, args.n_vehicles, args.gaps, args.lanes)
        else:
            cells = ex.EXPERIMENTS[args.experiment](args.lanes)
        for c in cells:
            scenario_from_kwargs(**c.env_kwargs())
    except ValueError as exc:
        raise UserError(f"{exc}") from None
    return cells


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="densesumo evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policies", nargs="+", required=True,
                   help="ppo:PATH, ppo-mode:PATH, ppo-ensemble:PATH+PATH, sb3:PATH, mpc:S,CF,CM, mpc-paper:S,CF,CM, "
                        "rule, rule:sumo, probe, "
                        "random, scripted, sgan-mpc[:cv|:perfect|:PATH], shield:SPEC, shield@D:SPEC, shield-ahead:SPEC "
                        "(docs/api.md, \"Policy specs\")")
    p.add_argument("--trust-model-files", action="store_true",
                   help="let sb3:PATH unpickle a stable-baselines3 model file from elsewhere, which can run code: "
                        "only for a file you trust (docs/training.md, \"What a model file may contain\")")
    p.add_argument("--experiment", choices=["paper-tables", "heatmap", "custom"], default="paper-tables")
    p.add_argument("--experiments", nargs="+", default=["E1", "E2"], help="custom grid: E1 and/or E2")
    p.add_argument("--drivers", nargs="+", default=["mixed"], help="custom grid: driver modes")
    p.add_argument("--n-vehicles", nargs="+", type=int, default=[60], help="custom grid: N values")
    p.add_argument("--gaps", nargs="+", type=float, default=[0.5], help="custom grid: gap_min values (m)")
    p.add_argument("--lanes", type=int, default=3, choices=(2, 3))
    p.add_argument("--episodes", type=int, default=100, help="episodes per cell and policy")
    p.add_argument("--seed-set", choices=list(SEED_SETS), default="evaluation",
                   help="evaluation (default: the tables' seeds) or validation (for model selection)")
    p.add_argument("--out", type=Path, required=True, help="output folder (resumed if it exists)")
    p.add_argument("--workers", type=int, default=2, help="processes for the local backend")
    p.add_argument("--slots", type=int, default=16,
                   help="scenarios per SUMO in each worker (1–16; 1: the single-env runner, one episode at a time)")
    p.add_argument("--backend", choices=["local", "ray"], default="local")
    p.add_argument("--address", default=None, help="Ray cluster address (ray backend)")
    p.add_argument("--no-renders", action="store_true", help="skip the example scene images")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    if args.episodes < 1:
        raise UserError(f"--episodes {args.episodes}: must be at least 1")
    if args.workers < 1:
        raise UserError(f"--workers {args.workers}: must be at least 1")
    if not 1 <= args.slots <= 16:
        raise UserError(f"--slots {args.slots}: must be from 1 to 16")
    from densesumo.evaluation.policy import TRUST_MODEL_FILES, make_policy

    if args.trust_model_files:
        os.environ[TRUST_MODEL_FILES] = "1"  # inherited by the workers
    policies = list(dict.fromkeys(args.policies))  # a policy named twice runs once
    if len(policies) < len(args.policies):
        print(f"note: each policy runs once: {' '.join(policies)}", flush=True)
    args.policies = policies
    for spec in policies:  # fail fast on a bad spec or a missing model, before any work
        make_policy(spec)
    cells = build_cells(args)
    if args.out.exists() and not args.out.is_dir():
        raise UserError(f"--out {args.out}: is a file, not a folder; choose a folder")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        lock = FolderLock(args.out).acquire()
    except OSError as exc:  # read-only, a file on the way, no space
        raise UserError(f"--out {args.out}: cannot write there ({exc.strerror}); choose a writable folder") from None
    try:
        return _run(args, cells, lock)
    finally:
        lock.release()


def _run(args, cells, lock) -> int:
    csv_path = args.out / "episodes.csv"
    try:
        done_rows = read_rows(csv_path)
    except IncompatibleResults as exc:
        raise UserError(str(exc)) from None
    done = {(r["policy"], r["cell"], r["seed"]) for r in done_rows}
    tasks = [t for t in plan_tasks(args.policies, cells, _seeds(args, args.episodes)) if t.key not in done]
    meta_path = args.out / "meta.json"
    try:
        runs = json.loads(meta_path.read_text())["runs"] if meta_path.exists() else []
    except (ValueError, KeyError, TypeError):
        raise UserError(f"{meta_path} is not a densesumo meta.json (torn or edited?); its episodes.csv is kept "
                        f"as it is: evaluate into a new --out folder") from None
    for r in runs:
        check_benchmark_version(r.get("benchmark_version"), f"--out {args.out}", "evaluate into a new --out folder")
        if r.get("seed_set", "evaluation") != args.seed_set:
            raise UserError(f"--out {args.out} holds episodes of the {r.get('seed_set', 'evaluation')} seeds, not "
                            f"the {args.seed_set} seeds (--seed-set): evaluate into a new --out folder")
    runs.append(_meta(args, args.policies, cells))
    write_text(meta_path, json.dumps({"runs": runs}, indent=2))
    total = len(tasks) + sum(1 for r in done_rows if r["policy"] in args.policies)
    print(f"{len(cells)} cells × {len(args.policies)} policies × {args.episodes} episodes: "
          f"{len(done)} already in {csv_path}, {len(tasks)} to run on {args.workers} "
          f"{'worker' if args.workers == 1 else 'workers'} ({args.backend})", flush=True)

    wins: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    for r in done_rows:
        wins[r["policy"]][0] += r["strict_success"] == "True"
        wins[r["policy"]][1] += 1
    writer = RowWriter(csv_path)
    bar = None
    if not args.quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=total, initial=total - len(tasks), unit="ep", dynamic_ncols=True)
    t0, count = time.time(), 0

    def on_row(row: dict) -> None:
        nonlocal count
        writer.write(row)
        count += 1
        w = wins[row["policy"]]
        w[0] += bool(row["strict_success"])
        w[1] += 1
        rates = "  ".join(f"{policy_label(k)} {v[0] / v[1]:.0%}" for k, v in wins.items())
        if bar is not None:
            bar.set_postfix_str(rates)
            bar.update(1)
        elif count % 10 == 0 or count == len(tasks):
            el = time.time() - t0
            eta = el / count * (len(tasks) - count)
            print(f"[{count}/{len(tasks)}] {el:.0f}s elapsed, ETA {eta:.0f}s — success {rates}", flush=True)

    try:
        if args.backend == "ray":
            run_ray(tasks, on_row, address=args.address, num_cpus=args.workers, slots=args.slots)
        else:
            run_local(tasks, args.workers, on_row, slots=args.slots)
    finally:
        writer.close()
        if bar is not None:
            bar.close()
    wall = time.time() - t0
    if tasks:
        print(f"ran {len(tasks)} episodes in {wall:.0f}s ({60 * len(tasks) / max(wall, 1e-9):.1f} episodes/min)")
    # the summary covers every row on disk (every policy and cell ever run into this folder) for the
    # requested episode count; rows beyond it are said, not mixed in
    wanted = {str(s) for s in _seeds(args, args.episodes)}
    all_rows = read_rows(csv_path)
    rows = [r for r in all_rows if r["seed"] in wanted]
    beyond = len(all_rows) - len(rows)
    # the folder's order, kept when it resumes: each policy where the commands of meta.json first named it (a renamed
    # one, named by none, last in its rows' order)
    on_disk = dict.fromkeys(r["policy"] for r in rows)
    named = dict.fromkeys(p for run in runs for p in run.get("policies", []))
    order = [p for p in named if p in on_disk] + [p for p in on_disk if p not in named]
    ceilings = cell_ceilings(args.out, cells, _seeds(args, args.episodes), args.slots)
    summary = write_report(args.out, rows, order, cells, runs[-1],
                           None if args.no_renders else _seeds(args, 1)[0], beyond=beyond, ceilings=ceilings)
    print_table(summary, order)
    if beyond:
        print(f"note: {beyond} rows on disk are for seeds beyond the {args.episodes} requested episodes per cell; "
              f"they are not in the summary (rerun with a larger --episodes to include them)")
    print(f"report: {args.out / 'report.md'}")
    return 0


def cell_ceilings(out: Path, cells: list[ex.Cell], seeds: list[int], slots: int) -> dict[str, dict]:
    """Each cell's dense-start ceiling on ``seeds`` (``densesumo.ceiling``), kept in ``ceiling.json`` of the
    folder: per cell, the seeds ``measured``, those lost to the dense start (``seeds``) and those with no room
    to merge (``no_room``); and, measured apart (``boxed_measured``), the seeds boxed in by the lane-0 queue
    (``boxed``, :func:`~densesumo.ceiling.boxed_in`). Measured once per cell and seed, and again only for seeds
    it lacks (all of a cell's seeds where a file written before ``no_room`` existed lacks that list; a file
    written before ``boxed`` existed gains it)."""
    from densesumo.ceiling import boxed_in, boxed_seeds, dense_start_ceiling

    path = out / "ceiling.json"
    known: dict[str, dict] = json.loads(path.read_text()) if path.exists() else {}
    changed = False
    k = max(1, min(slots, 16))
    for c in cells:
        have = known.get(c.id, {"measured": [], "seeds": [], "no_room": []})
        if "no_room" not in have:
            have = {**have, "measured": [], "no_room": []}
        kw = c.scenario_kwargs()
        new = sorted(set(seeds) - set(have["measured"]))
        if new:
            print(f"dense-start ceiling of {c.id}: {len(new)} seeds", flush=True)
            got = dense_start_ceiling(new, k=k, **kw)
            have = {**have, "measured": sorted({*have["measured"], *new}),
                    "seeds": sorted({*have["seeds"], *got.collided}),
                    "no_room": sorted({*have["no_room"], *got.no_room})}
            changed = True
        todo = sorted(set(seeds) - set(have.get("boxed_measured", [])))
        if todo:
            print(f"seeds boxed in by the lane-0 queue in {c.id}: {len(todo)} seeds", flush=True)
            rooms = boxed_in(todo, k=k, **kw)
            have = {**have, "boxed_measured": sorted({*have.get("boxed_measured", []), *todo}),
                    "boxed": sorted({*have.get("boxed", []), *boxed_seeds(rooms)})}
            changed = True
        known[c.id] = have
    if changed:
        write_text(path, json.dumps(known) + "\n")
    return known


def print_table(summary: dict, policies: list[str]) -> None:
    print(f"\n{'policy':<24} {'cell':<34} {'n':>4} {'strict':>8} {'M1 merge (s)':>14} {'M2 (m)':>12}")
    for p in policies:
        for cell, s in summary.get(p, {}).items():
            m1, m2 = s["time_to_merge_s"], s["min_distance_m"]
            m1s = f"{m1['mean']:.2f}±{m1['std']:.2f}" if m1["mean"] is not None else "–"
            m2s = f"{m2['mean']:.2f}±{m2['std']:.2f}" if m2["mean"] is not None else "–"
            label = policy_label(p)[:24]
            print(f"{label:<24} {cell:<34} {s['n']:>4} {100 * s['success_rate']:>7.1f}% {m1s:>14} {m2s:>12}")


if __name__ == "__main__":
    sys.exit(main())
