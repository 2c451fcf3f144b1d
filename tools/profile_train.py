#!/usr/bin/env python3
"""Where a training step's time goes: ``densesumo train`` with a timer on each phase of SB3's learning loop.

    python tools/profile_train.py -- --preset paper-e1 --total-steps 16384 --eval-every 1000000000 \\
        --checkpoint-every 1000000000 --run-dir /tmp/profile_run [--no-local-worker]
    python tools/profile_train.py --interleave

The first form runs ``densesumo train`` with the arguments after ``--`` (the run folder must be new) and prints,
per phase, its total seconds, calls and milliseconds a call: the local worker's step, the wait for the worker
processes, sending them the actions, the policy's forward pass, the rollout buffer, the PPO update, the whole
rollout. Plain timers (``time.perf_counter``), not a profiler, so the Python-heavy phases are not inflated.

``--interleave`` steps 4 scenarios of one SUMO (a worker's ``SlotServer``, random actions) in alternating blocks
of 150 steps with nothing, the policy's forward pass, a 1 ms busy loop or a sweep of 32 MB between two steps, and
prints each side's median and minimum step time over 12 rounds: what the work beside SUMO in the same process
costs its step (the caches it leaves cold).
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


def interleave(rounds: int = 12, block: int = 150) -> int:
    import gymnasium as gym
    import numpy as np
    import torch as th

    from densesumo.policies import BetaPolicy
    from densesumo.sb3 import SlotServer
    from training.presets import PRESETS

    th.set_num_threads(1)
    cfg = PRESETS["paper-e1"]
    server = SlotServer(4, dict(cfg.env, curriculum=cfg.curriculum))
    try:
        obs = server.reset([1, 2, 3, 4], [None] * 4)[0]
        obs_space, act_space = server.spaces()
        policy = BetaPolicy(gym.spaces.Dict(dict(obs_space.items())), act_space, lambda _: 2.5e-4)
        rng = np.random.default_rng(0)
        junk = np.zeros(4_000_000)

        def between(side: str) -> None:
            if side == "forward pass":
                with th.no_grad():
                    policy({k: th.as_tensor(v) for k, v in obs.items()})
            elif side == "1 ms busy loop":
                t = time.perf_counter()
                while time.perf_counter() - t < 1e-3:
                    pass
            elif side == "32 MB swept":
                junk.__iadd__(1.0)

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


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ours, train_args = (argv[:argv.index("--")], argv[argv.index("--") + 1:]) if "--" in argv else (argv, [])
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--interleave", action="store_true", help="the step's cost with other work between steps")
    args = p.parse_args(ours)
    if args.interleave:
        return interleave()
    if not train_args:
        p.error("give densesumo train's arguments after --, or --interleave")
    return profile_train(train_args)


if __name__ == "__main__":  # (the guard matters: the worker processes import this module as __mp_main__)
    raise SystemExit(main())
