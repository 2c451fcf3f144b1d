#!/usr/bin/env python3
"""Where a training step's time goes: ``densesumo train`` with a timer on each phase of SB3's learning loop.

    python tools/profile_train.py -- --preset paper-e1 --total-steps 16384 --eval-every 1000000000 \\
        --checkpoint-every 1000000000 --run-dir /tmp/profile_run [--no-local-worker]
    python tools/profile_train.py --interleave
    python tools/profile_train.py --layouts --rounds 3

The first form runs ``densesumo train`` with the arguments after ``--`` (the run folder must be new) and prints,
per phase, its total seconds, calls and milliseconds a call: the local worker's step, the wait for the worker
processes, sending them the actions, the policy's forward pass, the rollout buffer, the PPO update, the whole
rollout. Plain timers (``time.perf_counter``), not a profiler, so the Python-heavy phases are not inflated.

``--interleave`` steps 4 scenarios of one SUMO (a worker's ``SlotServer``, random actions) in alternating blocks
of 150 steps with nothing, the policy's forward pass, a 1 ms busy loop or a sweep of 32 MB between two steps, and
prints each side's median and minimum step time over 12 rounds: what the work beside SUMO in the same process
costs its step (the caches it leaves cold).

``--layouts`` times env stepping and forward passes alone (no SB3, no update), 8 scenarios of paper-e1, in
alternating fresh processes: ``local`` (``densesumo train``'s layout: 4 scenarios in this process, 4 in a worker
process, one forward pass for all 8 a step), ``pipelined`` (two worker processes of 4, each stepping while the
other half's forward pass is computed: a prototype of stepping one process while the other's actions are
computed) and ``pipelined-pinned`` (the same, both workers on core 1 and this process on core 0).
"""

from __future__ import annotations

import argparse
import collections
import functools
import statistics
import sys
import time

TIMES: dict[str, float] = collections.defaultdict(float)
CALLS: dict[str, int] = collections.defaultdict(int)


def timed(owner, name: str, label: str) -> None:
    """Wrap ``owner.name`` (a class's method or a module's function) with a timer adding to ``label``."""
    f = getattr(owner, name)

    @functools.wraps(f)
    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            TIMES[label] += time.perf_counter() - t
            CALLS[label] += 1

    setattr(owner, name, wrapper)


def profile_train(train_args: list[str]) -> int:
    import stable_baselines3.common.buffers as buffers
    import stable_baselines3.common.on_policy_algorithm as on_policy
    import stable_baselines3.common.policies as policies
    import stable_baselines3.ppo.ppo as ppo

    import densesumo.sb3 as sb3
    from training.train import main

    timed(sb3.SlotServer, "step", "local worker's step")
    timed(sb3, "receive_steps", "wait for the worker processes")
    timed(sb3, "send_steps", "send the actions")
    timed(policies.ActorCriticPolicy, "forward", "policy forward pass")
    timed(buffers.DictRolloutBuffer, "add", "rollout buffer")
    timed(ppo.PPO, "train", "PPO update")
    timed(on_policy.OnPolicyAlgorithm, "collect_rollouts", "rollouts (all of the above but the update)")
    t0 = time.perf_counter()
    code = main(train_args)
    print(f"\n{time.perf_counter() - t0:.1f} s in all (start-up included)")
    print("| phase | s | calls | ms a call |")
    print("|---|---|---|---|")
    for label, total in TIMES.items():
        print(f"| {label} | {total:.2f} | {CALLS[label]} | {total / max(CALLS[label], 1) * 1e3:.3f} |")
    return code


def _paper_e1():
    """(paper-e1's env kwargs, the actions a fresh Beta policy of its spaces samples for a batch of observations),
    torch on one thread: what ``--interleave`` and ``--layouts`` step and act with."""
    import gymnasium as gym
    import torch as th

    from densesumo.env import DenseMergeEnv
    from densesumo.policies import BetaPolicy
    from training.presets import PRESETS

    th.set_num_threads(1)
    cfg = PRESETS["paper-e1"]
    kwargs = dict(cfg.env, curriculum=cfg.curriculum)
    probe = DenseMergeEnv(**kwargs)  # (its spaces; it never starts SUMO)
    policy = BetaPolicy(gym.spaces.Dict(dict(probe.observation_space.items())), probe.action_space, lambda _: 2.5e-4)
    probe.close()

    def act(obs):
        with th.no_grad():
            return policy({k: th.as_tensor(v) for k, v in obs.items()})[0].numpy()

    return kwargs, act


def interleave(rounds: int = 12, block: int = 150) -> int:
    import numpy as np

    from densesumo.sb3 import SlotServer

    kwargs, act = _paper_e1()
    server = SlotServer(4, kwargs)
    try:
        obs = server.reset([1, 2, 3, 4], [None] * 4)[0]
        rng = np.random.default_rng(0)
        junk = np.zeros(4_000_000)

        def between(side: str) -> None:
            if side == "forward pass":
                act(obs)
            elif side == "1 ms busy loop":
                t = time.perf_counter()
                while time.perf_counter() - t < 1e-3:
                    pass
            elif side == "32 MB swept":
                np.add(junk, 1.0, out=junk)

        sides: dict[str, list[float]] = {s: [] for s in ("nothing", "forward pass", "1 ms busy loop", "32 MB swept")}
        for _ in range(rounds):
            for side, times in sides.items():
                spent = 0.0
                for _ in range(block):
                    between(side)
                    actions = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
                    t = time.perf_counter()
                    obs = server.step(actions)[0]
                    spent += time.perf_counter() - t
                times.append(spent / block * 1e3)
    finally:
        server.close()
    print(f"a step of 4 scenarios (ms), {rounds} rounds of {block} steps a side, alternating")
    print("| between two steps | median | min |")
    print("|---|---|---|")
    for side, times in sides.items():
        print(f"| {side} | {statistics.median(times):.3f} | {min(times):.3f} |")
    return 0


LAYOUTS = ("local", "pipelined", "pipelined-pinned")


def time_layout(layout: str, steps: int = 2000, warmup: int = 200) -> float:
    """ms per step of 8 scenarios of the layout (in this process: it starts SUMO)."""
    import os

    from densesumo.sb3 import BatchedVecEnv

    kwargs, act = _paper_e1()
    if layout == "local":
        venv = BatchedVecEnv(8, kwargs, processes=2, local_worker=True)
        venv.seed(1)
        obs = venv.reset()
        try:
            for i in range(steps + warmup):
                if i == warmup:
                    t0 = time.perf_counter()
                obs = venv.step(act(obs))[0]
            return (time.perf_counter() - t0) / steps * 1e3
        finally:
            venv.close()
    a, b = BatchedVecEnv(4, kwargs, processes=1), BatchedVecEnv(4, kwargs, processes=1)
    try:
        if layout == "pipelined-pinned":  # (the first two cores this process may use: 0 and 1 on this VM)
            trainer_core, worker_core = sorted(os.sched_getaffinity(0))[:2]
            os.sched_setaffinity(a.procs[0].pid, {worker_core})
            os.sched_setaffinity(b.procs[0].pid, {worker_core})
            os.sched_setaffinity(0, {trainer_core})
        a.seed(1)
        b.seed(5)
        obs_a, obs_b = a.reset(), b.reset()
        a.step_async(act(obs_a))
        for i in range(steps + warmup):
            if i == warmup:
                t0 = time.perf_counter()
            b.step_async(act(obs_b))  # B's actions sent while A steps, then A's while B steps
            obs_a = a.step_wait()[0]
            a.step_async(act(obs_a))
            obs_b = b.step_wait()[0]
        spent = (time.perf_counter() - t0) / steps * 1e3
        a.step_wait()
        return spent
    finally:
        a.close()
        b.close()


def layouts(rounds: int, steps: int) -> int:
    import os
    import subprocess

    names = LAYOUTS if len(os.sched_getaffinity(0)) >= 2 else LAYOUTS[:2]  # (pinning needs two cores)
    times: dict[str, list[float]] = {name: [] for name in names}
    for r in range(rounds):
        for name in names:
            out = subprocess.run([sys.executable, __file__, "--layout", name, "--steps", str(steps)],
                                 capture_output=True, text=True, check=True)
            times[name].append(float(out.stdout.split()[-1]))
            print(f"round {r + 1}: {name} {times[name][-1]:.3f} ms a step of 8", flush=True)
    first = statistics.median(times[LAYOUTS[0]])
    print(f"\nenv steps and forward passes, 8 scenarios, {steps} steps a run, {rounds} runs each, alternating")
    print("| layout | ms a step of 8 (each run) | env steps/s (median) | median / local |")
    print("|---|---|---|---|")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"| {name} | {' · '.join(f'{t:.2f}' for t in ts)} | {8e3 / med:.0f} | {first / med:.2f}× |")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ours, train_args = (argv[:argv.index("--")], argv[argv.index("--") + 1:]) if "--" in argv else (argv, [])
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--interleave", action="store_true", help="the step's cost with other work between steps")
    p.add_argument("--layouts", action="store_true", help="env stepping and forward passes in three layouts")
    p.add_argument("--rounds", type=int, default=3, help="--layouts: runs of each layout")
    p.add_argument("--steps", type=int, default=2000, help="--layouts: steps of 8 scenarios a run")
    p.add_argument("--layout", choices=LAYOUTS, help=argparse.SUPPRESS)  # one run, in a fresh process
    args = p.parse_args(ours)
    if args.layout:
        print(f"{time_layout(args.layout, args.steps, warmup=min(200, args.steps)):.4f}")
        return 0
    if args.layouts:
        return layouts(args.rounds, args.steps)
    if args.interleave:
        return interleave()
    if not train_args:
        p.error("give densesumo train's arguments after --, or --interleave")
    return profile_train(train_args)


if __name__ == "__main__":  # (the guard matters: the worker processes import this module as __mp_main__)
    raise SystemExit(main())
