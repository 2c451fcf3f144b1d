#!/usr/bin/env python3
"""Env speed: the env step against the bare SUMO floor, K scenarios per SUMO, and PPO's fps (issues 3, 10).

    python tools/bench_env.py                          # N = 15, 60, 100; 2000 steps each
    python tools/bench_env.py --n 60 --vector 1 4 16 --floor 1 16

For each N, in one process and one run (this VM is noisy: compare the ratio, not absolute numbers):
- ``sumo``: the ego's moveToXY + setSpeed sync, simulationStep and the getters of every vehicle of the
  scenario into numpy (what SUMO itself must do for this scenario), with the ego parked;
- ``core``: World.step (drivers layer + ego sync + SUMO + reads), no observation;
- ``env``: DenseMergeEnv.step with random actions (core + observation + reward + info);
and a per-step breakdown of the env step. Episodes are reset as they end (resets are not timed).

``--floor 1 16``: the bare floor with K scenarios in one SUMO (N = 60, egos parked): µs per scenario-step
for the step alone, + the K ego syncs, + the getters of all vehicles. ``--vector 1 4 16``: ``DenseMergeVec-v0``
at N = 60, µs per scenario-step with random actions over ``--steps`` steps of every slot (so that each slot
lives through several episodes: autoresets included at their own rate), beside the single env and the
floor. (Training throughput, the PPO update
included: ``tools/bench_train.py``.) ``--phases 16``: the vector env's
step at K = 16 phase by phase (each phase's function wrapped with a timer; the read includes the getters,
the drivers' phases are timed inside the drivers layer). ``--net-copies 32 --vector 16 32``
times K = 32 on a 32-copy net (``tools/make_net.py --lanes 3 --copies 32`` first; not committed: K = 16 is
the fastest per scenario).

``--interleave 0 16 --rounds 10 --block 2000``: the single env and the vector env at K = 16 each against its
own floor in alternating blocks on the same SUMO (the ratio no longer depends on when the VM was slow).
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
        ids = w.traffic.alive_ids()
        for _ in range(200):
            t0 = time.perf_counter()
            w._sync_ego()
            w.sim.step()
            gone = w.sim.arrived()
            if gone:
                ids = [i for i in ids if i not in set(gone)]
            w.sim.read_vehicles(ids)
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


def bench_floor(k: int, steps: int, seed: int = 0) -> dict[str, float]:
    """Bare SUMO with K scenarios (N = 60) in one simulation, egos parked: µs per scenario-step."""
    from densesumo.batch import BatchWorld

    b = BatchWorld(k)
    out = {"step": 0.0, "sync": 0.0, "read": 0.0}
    done = 0
    try:
        while done < steps:
            for i in range(k):
                b.reset(i, seed + done + i)
            ids = [w.traffic.alive_ids() for w in b.slots]
            for _ in range(100):
                t0 = time.perf_counter()
                for w in b.slots:
                    w._sync_ego()
                t1 = time.perf_counter()
                b.sim.step()
                t2 = time.perf_counter()
                gone = set(b.sim.arrived())
                for j, w in enumerate(b.slots):
                    if gone:
                        ids[j] = [i for i in ids[j] if i not in gone]
                    w.sim.read_vehicles(ids[j])
                t3 = time.perf_counter()
                out["sync"] += t1 - t0
                out["step"] += t2 - t1
                out["read"] += t3 - t2
                done += k
    finally:
        b.close()
    return {key: 1e6 * v / done for key, v in out.items()}


def bench_vector(ks: list[int], steps: int, seed: int = 0) -> dict[int, float]:
    import gymnasium as gym

    import densesumo

    rng = np.random.default_rng(seed)
    res = {}
    for k in ks:
        v = gym.make_vec(densesumo.VEC_ENV_ID, num_envs=k)
        v.reset(seed=seed)
        n = steps  # steps of every slot: each slot lives through several episodes, resets included
        t0 = time.perf_counter()
        for _ in range(n):
            v.step(rng.uniform(-1, 1, (k, 2)).astype(np.float32))
        res[k] = 1e6 * (time.perf_counter() - t0) / (n * k)
        v.close()
    return res


PHASES = (  # (module, attribute, label): the vector env step's phases, in the order they run
    ("densesumo.env", "DenseMergeEnv.controls_of", "action → controls"),
    ("densesumo.world", "World.move_ego", "ego bicycle step (per slot)"),
    ("densesumo.traffic", "_Registries", "drivers: registries joined"),
    ("densesumo.traffic", "_lateral", "drivers: lateral PD"),
    ("densesumo.traffic", "_cooperate", "drivers: cooperation"),
    ("densesumo.traffic", "_stop_and_go", "drivers: stop-and-go"),
    ("densesumo.traffic", "_random_lane_changes", "drivers: lane changer"),
    ("densesumo.traffic", "Traffic._refill", "drivers: refills (per slot)"),
    ("densesumo.world", "World.sync_ego", "ego sync (per slot)"),
    ("densesumo.sim", "SumoSim.step", "SUMO's simulationStep"),
    ("densesumo.sim", "SumoSim.read_vehicles", "getters of all vehicles"),
    ("densesumo.batch", "read_scene", "read (getters included)"),
    ("densesumo.batch", "min_distances", "minimum distances"),
    ("densesumo.world", "World.finish_step", "tracker, outcome (per slot)"),
    ("densesumo.observation", "ObservationBuilder.grids", "grids"),
    ("densesumo.observation", "ObservationBuilder.ego_vectors", "ego vectors"),
    ("densesumo.env", "DenseMergeEnv.finish_step", "reward, info (per slot)"),
    ("densesumo.env", "DenseMergeEnv.reset", "autoresets"),
    ("densesumo.vector", "DenseMergeVecEnv.batch_infos", "infos"),
    ("densesumo.vector", "DenseMergeVecEnv.stack_obs", "observations stacked"),
)


def bench_phases(k: int, steps: int, seed: int = 0) -> tuple[dict[str, float], float]:
    """µs per scenario-step of each phase of ``DenseMergeVec-v0``'s step at K (N = 60, random actions),
    each function wrapped with a timer (nested phases are counted in both), and the whole step."""
    import importlib

    from densesumo.vector import DenseMergeVecEnv

    spent: dict[str, float] = {}

    def timed(fn, label):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[label] = spent.get(label, 0.0) + time.perf_counter() - t0
        return wrapper

    undo = []
    for mod_name, attr, label in PHASES:
        owner = importlib.import_module(mod_name)
        *path, name = attr.split(".")
        for part in path:
            owner = getattr(owner, part)
        undo.append((owner, name, getattr(owner, name)))
        setattr(owner, name, timed(getattr(owner, name), label))
    try:
        v = DenseMergeVecEnv(k)
        rng = np.random.default_rng(seed)
        v.reset(seed=seed)
        for _ in range(20):
            v.step(rng.uniform(-1, 1, (k, 2)).astype(np.float32))
        spent.clear()
        n = steps  # steps of every slot: each slot lives through several episodes, resets included
        t0 = time.perf_counter()
        for _ in range(n):
            v.step(rng.uniform(-1, 1, (k, 2)).astype(np.float32))
        total = time.perf_counter() - t0
        v.close()
    finally:
        for owner, name, fn in undo:
            setattr(owner, name, fn)
    return {label: 1e6 * spent.get(label, 0.0) / (n * k) for _, _, label in PHASES}, 1e6 * total / (n * k)


def bench_interleaved(k: int, rounds: int, block: int, seed: int = 0) -> dict[str, list[float]]:
    """The floor and the env at N = 60 in alternating blocks on one SUMO, so that the VM's drift hits both
    alike: ``rounds`` rounds of ``block`` scenario-steps each (the order swapped every round). ``k = 0``: the
    single env against the bare sync + step + read of its own scenario; ``k ≥ 1``: DenseMergeVec-v0 with K
    slots against the bare step of its BatchWorld (K ego syncs, one SUMO step, the getters of all slots).
    Returns µs per scenario-step of each block, per side."""
    rng = np.random.default_rng(seed)
    if k == 0:
        from densesumo.env import DenseMergeEnv

        env = DenseMergeEnv(n_vehicles=60)
        worlds = [env.world]
    else:
        from densesumo.vector import DenseMergeVecEnv

        env = DenseMergeVecEnv(k)
        worlds = env.batch.slots
    sim = worlds[0].sim
    episode = [seed]

    def floor_block() -> float:
        elapsed, done = 0.0, 0
        while done < block:
            for i, w in enumerate(worlds):
                if k == 0:
                    w.reset(episode[0])
                else:
                    env.batch.reset(i, episode[0] + i)
            episode[0] += k + 1
            ids = [w.traffic.alive_ids() for w in worlds]
            for _ in range(100):
                t0 = time.perf_counter()
                for w in worlds:
                    w._sync_ego()
                sim.step()
                gone = set(sim.arrived())
                for j in range(len(worlds)):
                    if gone:
                        ids[j] = [i for i in ids[j] if i not in gone]
                    sim.read_vehicles(ids[j])
                elapsed += time.perf_counter() - t0
                done += max(k, 1)
        return 1e6 * elapsed / done

    def env_block() -> float:
        elapsed, done = 0.0, 0
        env.reset(seed=episode[0])
        episode[0] += k + 1
        while done < block:
            if k == 0:
                a = rng.uniform(-1, 1, 2)
                t0 = time.perf_counter()
                _, _, term, trunc, _ = env.step(a)
                elapsed += time.perf_counter() - t0
                done += 1
                if term or trunc:
                    env.reset(seed=episode[0])
                    episode[0] += 1
            else:  # autoresets included, at their own rate
                a = rng.uniform(-1, 1, (k, 2)).astype(np.float32)
                t0 = time.perf_counter()
                env.step(a)
                elapsed += time.perf_counter() - t0
                done += k
        return 1e6 * elapsed / done

    out: dict[str, list[float]] = {"floor": [], "env": []}
    floor_block(), env_block()  # warm-up
    try:
        for r in range(rounds):
            for side in ("floor", "env") if r % 2 == 0 else ("env", "floor"):
                out[side].append(floor_block() if side == "floor" else env_block())
    finally:
        env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--n", type=int, nargs="+", default=[15, 60, 100], help="vehicles (N)")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--vector", type=int, nargs="*", default=None, help="also time DenseMergeVec-v0 at these K")
    p.add_argument("--floor", type=int, nargs="*", default=None, help="also time the bare floor at these K")
    p.add_argument("--net-copies", type=int, default=None, metavar="C",
                   help="run the vector env on the C-copy net (built first with tools/make_net.py --copies C), "
                        "e.g. 32 to time K = 32")
    p.add_argument("--phases", type=int, default=None, metavar="K",
                   help="also time each phase of the vector env's step at K scenarios")
    p.add_argument("--interleave", type=int, nargs="*", default=None, metavar="K",
                   help="the env against its floor in alternating blocks on one SUMO (0: the single env, K ≥ 1: "
                        "the vector env with K slots); --rounds blocks of --block scenario-steps each")
    p.add_argument("--rounds", type=int, default=10)
    p.add_argument("--block", type=int, default=2000)
    args = p.parse_args(argv)
    if args.interleave is not None:
        print(f"| env, N = 60 ({args.rounds} rounds of {args.block} scenario-steps, floor and env alternating) "
              "| floor µs (min · median) | env µs (min · median) | env / floor (ratio of the medians; per round: "
              "min … max) | scenario-steps/s (the env's median) |\n|---|---|---|---|---|")
        for k in args.interleave:
            r = bench_interleaved(k, args.rounds, args.block)
            f, e = np.array(r["floor"]), np.array(r["env"])
            per = e / f
            name = "single env" if k == 0 else f"vector env, K = {k}"
            print(f"| {name} | {f.min():.0f} · {np.median(f):.0f} | {e.min():.0f} · {np.median(e):.0f} | "
                  f"**{np.median(e) / np.median(f):.2f}×** ({per.min():.2f} … {per.max():.2f}) | "
                  f"{1e6 / np.median(e):,.0f} |", flush=True)
        return 0
    if args.net_copies:
        import densesumo.batch

        densesumo.batch.NET_COPIES = args.net_copies  # the slots BatchWorld may run, and the net it loads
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
    floor = {k: bench_floor(k, args.steps) for k in args.floor or []}
    if floor:
        print("\n| K scenarios in one SUMO (N = 60) | step only | + K ego syncs "
              "| + getters of all vehicles (the floor) |")
        print("|---|---|---|---|")
        for k, f in floor.items():
            print(f"| {k} | {f['step']:.0f} µs | {f['step'] + f['sync']:.0f} µs | "
                  f"{f['step'] + f['sync'] + f['read']:.0f} µs |", flush=True)
    if args.vector:
        single = 1e3 * bench(60, args.steps)["env_ms"]
        floor_us = {k: f["step"] + f["sync"] + f["read"] for k, f in floor.items()}
        vec = bench_vector(args.vector, args.steps)
        print(f"\n| K | vector env µs per scenario-step (N = 60) | scenario-steps/s "
              f"| vs the single env ({single:.0f} µs) | vs the floor at the same K (× its µs) |")
        print("|---|---|---|---|---|")
        for k, us in vec.items():
            fl = f"{us / floor_us[k]:.2f}× ({floor_us[k]:.0f} µs)" if k in floor_us else "(floor not timed)"
            print(f"| {k} | {us:.0f} | {1e6 / us:.0f} | {single / us:.2f}× faster | {fl} |", flush=True)
    if args.phases:
        phases, total = bench_phases(args.phases, args.steps)
        print(f"\n| phase of the vector env's step, K = {args.phases} (timers on: {total:.0f} µs in all) "
              f"| µs per scenario-step |\n|---|---|")
        for label, us in phases.items():
            print(f"| {label} | {us:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
