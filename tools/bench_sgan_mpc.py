#!/usr/bin/env python3
"""SGAN+MPC decision time per step, on one core (issue 11: median ≤ 20 ms, p95 ≤ 50 ms).

    python tools/bench_sgan_mpc.py                              # sgan-mpc, cv, perfect; E2 mixed N = 60
    python tools/bench_sgan_mpc.py --policies sgan-mpc --episodes 20 --experiment E1

Times ``policy.act`` (CPU time of this thread, ``time.thread_time``, and wall time) over whole episodes on
the evaluation seeds; the decisions taken while the history fills (IDM lane keeping, 7 per episode) are
reported apart. Torch runs one thread. Stop other work on the machine for numbers worth quoting.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policies", nargs="+", default=["sgan-mpc", "sgan-mpc:cv", "sgan-mpc:perfect"])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--experiment", choices=("E1", "E2"), default="E2")
    a = p.parse_args()
    import torch

    from densesumo.env import DenseMergeEnv
    from densesumo.evaluation.policy import make_policy
    from densesumo.experiments import stop_and_go
    from densesumo.seeds import eval_seeds

    torch.set_num_threads(1)
    env = DenseMergeEnv(control="jerk", drivers="mixed", stop_and_go=stop_and_go(a.experiment))
    print(f"{a.episodes} episodes, {a.experiment} mixed N = 60; ms per decision (CPU of this thread / wall)")
    print(f"{'policy':<22} {'decisions':>9} {'median':>13} {'p95':>13} {'max':>13}  lane keeping (median)")
    try:
        for spec in a.policies:
            pol = make_policy(spec)
            cpu, warm = [], []
            for seed in eval_seeds(a.episodes):
                pol.reset(seed)
                obs, _ = env.reset(seed=seed)
                while True:
                    c0, w0 = time.thread_time(), time.perf_counter()
                    action = pol.act(obs, env)
                    c1, w1 = time.thread_time(), time.perf_counter()
                    (cpu if pol._ctrl.last_mode != "idm" else warm).append((c1 - c0, w1 - w0))
                    obs, _, term, trunc, _ = env.step(action)
                    if term or trunc:
                        break
            t = np.array(cpu) * 1e3
            w = np.array(warm) * 1e3
            q = [np.percentile(t, x, axis=0) for x in (50, 95, 100)]
            print(f"{spec:<22} {len(t):>9} " + " ".join(f"{c:5.1f} / {wl:5.1f}" for c, wl in q)
                  + f"  {np.median(w[:, 0]) if len(w) else float('nan'):.2f}")
    finally:
        env.close()


if __name__ == "__main__":
    main()
