#!/usr/bin/env python3
"""A policy's creeps replayed, and the same episodes with the ego held at its standstill: would waiting have paid?

    python tools/creep_wait.py results/ablation-e1 ppo:runs/abl-paper-e1/model.zip

A *creep* (``densesumo.fault.is_creep``) is the ego, before it merged, driving into a standing car after the dense
start. This takes the episodes of ``episodes.csv`` in which ``policy`` crept and plays each twice on its own seed
and cell (the evaluation's env; a policy's draws are seeded by the episode, so the first play is the row's episode):

- **alone**: as evaluated. It says where the ego first stood still before merging (step, and the gap from its front
  bumper to the rear of the car ahead in its lane), and how many steps the authors' stall penalty charged;
- **held**: the same policy, but full jerk-limited braking (``densesumo.ceiling.brake_action``) on every step on
  which the ego, not yet merged, stands still (below 0.3 m/s) with a car ahead in its lane within ``--within`` m
  (1 m by default): the ego waits until that car leaves. The outcome says whether waiting wins, times out or
  still collides.

Each play's return is the one PPO maximises: the paper preset's reward discounted at γ = 0.995 from step 0 (the
authors' stall rule: −2 on every step braking would take v below 0 without easing, a standstill held included),
and beside it the return with ``stall_on_stop_only`` (the ``e1-stall-on-stop`` recipe: charged only on the step the
ego comes to a stop). Where ``held`` returns less than ``alone`` under a reward, that reward pays a creep
better than a wait.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

from densesumo.evaluation.experiments import Cell
from densesumo.evaluation.policy import env_options, make_policy
from densesumo.evaluation.report import row_creep
from densesumo.evaluation.runner import IncompatibleResults, read_rows
from densesumo.fault import START_STEPS, is_creep
from densesumo.safety import gaps_ahead

GAMMA = 0.995
"""The paper presets' discount (``training.presets.TrainConfig.gamma``)."""
STANDSTILL_MPS = 0.3


def gap_ahead(frame, length_m: float) -> float:
    """Front bumper of the ego to the rear of the nearest car ahead in its lane (m; inf: none)."""
    x, lane = np.append(frame.x, frame.ego.x), np.append(frame.lane, frame.ego_lane)
    return float(gaps_ahead(x, lane, length_m)[-1])


def play(policy, env, seed: int, within: float | None) -> dict:
    """One episode; ``within``: hold the ego at a standstill behind a car that close (None: the policy alone)."""
    from densesumo.ceiling import brake_action

    policy.reset(seed)
    obs, info = env.reset(seed=seed)
    merged, first_stop, held, charged = False, None, 0, 0
    ret = {"authors": 0.0, "on_stop": 0.0}
    target, length = env.road.target_lane, env.scenario.vehicle_length_m
    for t in itertools.count():
        frame = env.state
        merged = merged or frame.ego_lane == target
        action = policy.act(obs, env)
        standing = not merged and frame.step > START_STEPS and frame.ego.v < STANDSTILL_MPS
        gap = gap_ahead(frame, length) if standing else float("inf")
        if standing and first_stop is None:
            first_stop = (frame.step, gap)
        if within is not None and gap < within:
            action, held = brake_action(env), held + 1
        v_before = frame.ego.v
        obs, r, term, trunc, info = env.step(action)
        stall = info["reward_terms"]["stall_penalty"]
        charged += stall != 0.0
        ret["authors"] += GAMMA**t * r
        ret["on_stop"] += GAMMA**t * (r - stall if v_before == 0.0 else r)  # the recipe charges a stop only
        if term or trunc:
            break
    return {"outcome": info["outcome"], "strict": bool(info.get("strict_success")), "steps": info["steps"],
            "creep": is_creep(info.get("collision_class") or "", info["steps"], info.get("time_to_merge") is not None),
            "first_stop": first_stop, "held": held, "charged": charged, **ret}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", type=Path, help="a densesumo evaluate folder")
    p.add_argument("policy", help="the policy spec as in the folder, e.g. ppo:runs/abl-paper-e1/model.zip")
    p.add_argument("--within", type=float, default=1.0, help="hold the ego behind a car this close (m; default 1)")
    p.add_argument("--limit", type=int, default=0, help="at most this many creeps (0: all)")
    a = p.parse_args(argv)
    path = a.results / "episodes.csv"
    if not path.is_file():
        p.error(f"{path}: not found (is {a.results} a densesumo evaluate folder?)")
    if not 0.0 < a.within <= 50.0:
        p.error(f"--within {a.within}: must be in (0, 50] m")
    try:
        rows = [r for r in read_rows(path, repair=False) if r["policy"] == a.policy]
    except IncompatibleResults as exc:  # a file of another densesumo version
        p.error(str(exc))
    if not rows:
        p.error(f"{a.policy}: no episodes in {path}")
    creeps = [r for r in rows if row_creep(r)][: a.limit or None]
    print(f"{a.policy}: {len(creeps)} creeps in {len(rows)} episodes of {a.results}", flush=True)
    if not creeps:
        return 0
    policy = make_policy(a.policy)
    from densesumo.env import DenseMergeEnv

    envs: dict[Cell, DenseMergeEnv] = {}
    totals = {"alone": [], "held": []}
    print("| cell | seed | first standstill (step, gap m) | alone | stall charges | held (steps held) | return alone "
          "/ held, authors' stall rule | the same, stall on stopping only |\n|---|---|---|---|---|---|---|---|")
    try:
        for r in creeps:
            cell = Cell(r["experiment"], r["drivers"], int(r["n_vehicles"]), float(r["gap_min_m"]), int(r["lanes"]))
            if cell not in envs:
                envs[cell] = DenseMergeEnv(**env_options(policy), **cell.env_kwargs())
            env, seed = envs[cell], int(r["seed"])
            alone, held = play(policy, env, seed, None), play(policy, env, seed, a.within)
            totals["alone"].append(alone)
            totals["held"].append(held)
            stop = alone["first_stop"]
            where = f"{stop[0]}, {stop[1]:.2f}" if stop else "–"
            print(f"| {cell.id} | {seed} | {where} | {alone['outcome']}{' (creep)' if alone['creep'] else ''} "
                  f"| {alone['charged']} | {held['outcome']} ({held['held']}) | {alone['authors']:.1f} / "
                  f"{held['authors']:.1f} | {alone['on_stop']:.1f} / {held['on_stop']:.1f} |", flush=True)
    finally:
        for env in envs.values():
            env.close()
    n = len(creeps)
    alone, held = totals["alone"], totals["held"]
    ends = [h["outcome"] for h in held]
    outcomes = ", ".join(f"{o} {ends.count(o)}" for o in dict.fromkeys(ends))
    print(f"\nreplayed as creeps: {sum(x['creep'] for x in alone)} of {n}; held: {outcomes}; "
          f"strict successes held {sum(h['strict'] for h in held)}")
    for rule in ("authors", "on_stop"):
        better = sum(h[rule] > x[rule] for h, x in zip(held, alone, strict=True))
        print(f"{'authors stall rule' if rule == 'authors' else 'stall on stopping only'}: mean return alone "
              f"{np.mean([x[rule] for x in alone]):.1f}, held {np.mean([h[rule] for h in held]):.1f}; "
              f"waiting pays on {better} of {n}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
