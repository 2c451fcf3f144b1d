#!/usr/bin/env python3
"""Safety-shield decision time per step (issue 12: median ≤ 3 ms), and how often it intervenes.

    python tools/bench_shield.py                                   # shield:ppo of the shipped E1 policy
    python tools/bench_shield.py --policy shield@9:ppo:models/paper-e1/model.zip --episodes 20

Plays whole episodes (evaluation seeds, mixed drivers, E1 unless ``--experiment E2``) with the shielded
policy and times, per step, the shield alone: the shielded policy's ``act`` minus the inner policy's
``act`` on the same observation (CPU time of this thread, ``time.thread_time``). Torch runs one thread.
Stop other work on the machine for numbers worth quoting.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", default="shield:ppo:models/paper-e1/model.zip")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--experiment", choices=("E1", "E2"), default="E1")
    a = p.parse_args()
    import torch

    from densesumo.env import DenseMergeEnv
    from densesumo.evaluation.policy import ShieldPolicy, env_options, make_policy
    from densesumo.experiments import stop_and_go
    from densesumo.seeds import eval_seeds

    torch.set_num_threads(1)
    pol = make_policy(a.policy)
    if not isinstance(pol, ShieldPolicy):
        raise SystemExit(f"--policy {a.policy!r}: expected shield:SPEC or shield@D:SPEC")
    env = DenseMergeEnv(**env_options(pol), drivers="mixed", stop_and_go=stop_and_go(a.experiment))
    shield_ms, rates = [], []
    try:
        for seed in eval_seeds(a.episodes):
            pol.reset(seed)
            obs, _ = env.reset(seed=seed)
            while True:
                t0 = time.thread_time()
                pol.inner.act(obs, env)
                t1 = time.thread_time()
                action = pol.act(obs, env)
                t2 = time.thread_time()
                shield_ms.append(1e3 * ((t2 - t1) - (t1 - t0)))
                obs, _, term, trunc, _ = env.step(action)
                if term or trunc:
                    break
            rates.append(pol.episode_stats()["shield_intervention_rate"])
    finally:
        env.close()
    ms = np.asarray(shield_ms)
    print(f"{a.policy}, {a.episodes} episodes ({a.experiment} mixed N = 60), {len(ms)} steps: shield decision "
          f"median {np.median(ms):.2f} ms, p95 {np.percentile(ms, 95):.2f} ms, max {ms.max():.2f} ms; "
          f"interventions {100 * np.mean(rates):.0f} % of steps (mean over episodes)")


if __name__ == "__main__":
    main()
