#!/usr/bin/env python3
"""Evaluation speed of a policy with memory (frames or an LSTM): one instance for all slots against one per slot.

    python tools/bench_memory_eval.py runs/abl-e1-recurrent/model.zip
    python tools/bench_memory_eval.py runs/scratch-e1-frame-history-3/model.zip --seeds 64 --repeats 3

Plays the same evaluation seeds (E1, mixed drivers, N = 60, gap_min 0.5 m) on ``--slots`` slots of one SUMO, in
turn: with one ``ppo:`` instance acting for every slot in one forward pass (its ``ActorSession`` keeping each
slot's past: what the runner does) and with an instance per slot acting one observation at a time (what it did
before). Both must give the same episodes (checked); the best wall time of each and their ratio are printed.
Stop other work on the machine for numbers worth quoting, or compare only ratios of one run.
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", help="a model.zip (or state-dict file) of a policy with memory")
    p.add_argument("--seeds", type=int, default=32)
    p.add_argument("--slots", type=int, default=16)
    p.add_argument("--repeats", type=int, default=2)
    a = p.parse_args()
    if a.seeds < 1 or a.slots < 1 or a.repeats < 1:
        p.error("--seeds, --slots and --repeats must be at least 1")
    from densesumo.evaluation import policy as policies
    from densesumo.evaluation.experiments import Cell
    from densesumo.evaluation.runner import plan_tasks, run_local
    from densesumo.seeds import eval_seeds

    probe = policies.PPOPolicy(a.model)
    if probe.session is None:
        raise SystemExit(f"{a.model}: a policy without memory (one frame, no LSTM); nothing to compare")
    tasks = list(plan_tasks([f"ppo:{a.model}"], [Cell("E1", "mixed", 60, 0.5)], eval_seeds(a.seeds)))
    best: dict[str, float] = {}
    episodes: dict[str, list] = {}
    try:
        for rep in range(a.repeats):
            for mode in ("per slot", "one for all"):
                policies.PPOPolicy.shared = mode == "one for all"  # not shared: the runner makes one per slot
                rows: list[dict] = []
                t0 = time.perf_counter()
                run_local(tasks, 1, rows.append, slots=a.slots)
                dt = time.perf_counter() - t0
                best[mode] = min(best.get(mode, dt), dt)
                episodes[mode] = sorted(tuple((k, str(v)) for k, v in r.items() if k != "wall_s") for r in rows)
                print(f"{mode:>12}  run {rep + 1}: {dt:6.1f} s for {len(rows)} episodes", flush=True)
    finally:
        policies.PPOPolicy.shared = True
    if episodes["per slot"] != episodes["one for all"]:
        raise SystemExit("the two ways played different episodes: a bug")
    print(f"same episodes; best {best['per slot']:.1f} s per slot, {best['one for all']:.1f} s one for all: "
          f"{best['per slot'] / best['one for all']:.2f}x")


if __name__ == "__main__":
    main()
