#!/usr/bin/env python3
"""Env speed: full env steps/s vs the bare SUMO step + read of the same scenario (issue 3 §7).

    python tools/bench_env.py                 # N = 15, 60, 100; 2000 steps each
    python tools/bench_env.py --n 60 --steps 5000

For each N, in one process and one run (this VM is noisy: compare the ratio, not absolute numbers):
- ``sumo``: the ego's moveToXY + setSpeed sync, simulationStep and reading its context subscription into
  numpy (what SUMO itself must do for this scenario), with the ego parked;
- ``core``: World.step (drivers layer + ego sync + SUMO + reads), no observation;
- ``env``: DenseMergeEnv.step with random actions (core + observation + reward + info);
and a per-step breakdown of the env step. Episodes are reset as they end (resets are not timed).

``--vector 1 4 16`` then times ``DenseMergeVec-v0`` (K scenarios in one SUMO, issue 10) at N = 60: µs per
scenario-step with random actions, autoresets included, beside the single env's step in the same run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def bench(n: int, steps: int, seed: int = 0) -> dict[str, float]:
    from densesumo.env import DenseMergeEnv

    env = DenseMergeEnv(n_vehicles=n)
    rng = np.random.default_rng(seed)
    w = env.world
    out: dict[str, float] = {}

    # bare SUMO step + read, same scenario
    elapsed, done, ep = 0.0, 0, 0
    while done < steps:
        w.reset(seed + ep)
        ep += 1
        for _ in range(200):
            t0 = time.perf_counter()
            w._sync_ego()
            w.sim.step()
            w.sim.read_context()
            elapsed += time.perf_counter() - t0
            done += 1
    out["sumo_ms"] = 1e3 * elapsed / done

    # World.step: the co-simulation without the observation
    elapsed, done, ep = 0.0, 0, 0
    while done < steps:
        f = w.reset(seed + ep)
        ep += 1
        while f.outcome is None and done < steps:
            a = (rng.uniform(-4, 2), rng.uniform(-0.4, 0.4))
            t0 = time.perf_counter()
            f = w.step(a, "jerk")
            elapsed += time.perf_counter() - t0
            done += 1
    out["core_ms"] = 1e3 * elapsed / done

    # the full env step, with a breakdown
    w.timings = {}
    spent = {"observation": 0.0, "reward": 0.0}
    elapsed, done, ep = 0.0, 0, 0

    def timed(fn, key):
        def wrapper(frame):
            t = time.perf_counter()
            r = fn(frame)
            spent[key] += time.perf_counter() - t
            return r

        return wrapper

    env._obs, env._potential = timed(env._obs, "observation"), timed(env._potential, "reward")
    while done < steps:
        env.reset(seed=seed + ep)
        if done == 0:  # the first reset's own observation and potential are not step time
            w.timings, spent["observation"], spent["reward"] = {}, 0.0, 0.0
        ep += 1
        term = trunc = False
        while not (term or trunc) and done < steps:
            a = rng.uniform(-1, 1, 2)
            t0 = time.perf_counter()
            _, _, term, trunc, _ = env.step(a)
            elapsed += time.perf_counter() - t0
            done += 1
    env.close()
    out["env_ms"] = 1e3 * elapsed / done
    for k, v in w.timings.items():
        out[f"{k}_ms"] = 1e3 * v / done
    out["observation_ms"] = 1e3 * spent["observation"] / done
    out["reward_ms"] = 1e3 * spent["reward"] / done
    return out


def bench_vector(ks: list[int], steps: int, seed: int = 0) -> None:
    import gymnasium as gym

    import densesumo

    rng = np.random.default_rng(seed)
    single = bench(60, steps, seed)["env_ms"]
    print(f"\n| K | µs per scenario-step (vector env, N = 60) | vs the single env ({1e3 * single:.0f} µs) |")
    print("|---|---|---|")
    for k in ks:
        v = gym.make_vec(densesumo.VEC_ENV_ID, num_envs=k)
        v.reset(seed=seed)
        n = max(1, steps // k)
        t0 = time.perf_counter()
        for _ in range(n):
            v.step(rng.uniform(-1, 1, (k, 2)).astype(np.float32))
        per = (time.perf_counter() - t0) / (n * k)
        v.close()
        print(f"| {k} | {1e6 * per:.0f} | {single / (1e3 * per):.2f}× |", flush=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, nargs="+", default=[15, 60, 100], help="vehicles (N)")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--vector", type=int, nargs="*", default=None, help="also time DenseMergeVec-v0 at these K")
    args = p.parse_args(argv)
    print("| N | bare SUMO sync+step+read (ms) | core step (ms) | env step (ms) | env steps/s | env / bare | "
          "breakdown of the env step (ms): SUMO step · reads · drivers · observation · reward · rest |")
    print("|---|---|---|---|---|---|---|")
    for n in args.n:
        r = bench(n, args.steps)
        rest = r["env_ms"] - r["sumo_step_ms"] - r["read_ms"] - r["drivers_ms"] - r["observation_ms"] - r["reward_ms"]
        print(f"| {n} | {r['sumo_ms']:.3f} | {r['core_ms']:.3f} | {r['env_ms']:.3f} | {1e3 / r['env_ms']:.0f} | "
              f"{r['env_ms'] / r['sumo_ms']:.2f} | {r['sumo_step_ms']:.3f} · {r['read_ms']:.3f} · "
              f"{r['drivers_ms']:.3f} · {r['observation_ms']:.3f} · {r['reward_ms']:.3f} · {rest:.3f} |",
              flush=True)
    if args.vector:
        bench_vector(args.vector, args.steps)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
