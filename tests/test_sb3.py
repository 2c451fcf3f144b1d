"""The stable-baselines3 adapter of the batched core (``densesumo.sb3``, ``densesumo train --backend batched``)."""

import os
import signal

import numpy as np
import pytest

from densesumo.env import DenseMergeEnv
from densesumo.sb3 import BatchedVecEnv, split_envs

KWARGS = {"stop_and_go": 0.5, "n_vehicles": 40}


def test_split_envs_uses_the_cores_and_refuses_what_cannot_be_split():
    cores = os.cpu_count() or 1
    p, k = split_envs(8)
    assert p * k == 8 and p <= max(cores, 1) and 8 % p == 0
    assert split_envs(8, 2) == (2, 4) and split_envs(32, 2) == (2, 16) and split_envs(1) == (1, 1)
    assert split_envs(34)[1] <= 16  # 34 = 2 × 17 does not fit: more processes
    with pytest.raises(ValueError, match="processes=3: must divide n_envs=8"):
        split_envs(8, 3)
    with pytest.raises(ValueError, match="17 scenarios per process, at most 16"):
        split_envs(34, 2)
    with pytest.raises(ValueError, match="n_envs=0"):
        split_envs(0)


@pytest.mark.slow
def test_each_env_plays_the_single_envs_episodes_in_sb3s_conventions():
    """Env i of a 2 × 2 BatchedVecEnv seeded s is DenseMergeEnv seeded s + i: observations, rewards,
    dones, terminal observations and the episodes after the same-step autoreset."""
    n, seed, steps = 4, 900, 90
    acts = np.random.default_rng(5).uniform(-1, 1, (steps, n, 2)).astype(np.float32)
    acts[..., 0] = np.abs(acts[..., 0])  # mostly accelerating: episodes end soon
    venv = BatchedVecEnv(n, KWARGS, processes=2)
    try:
        assert (venv.processes, venv.per_process) == (2, 2)
        venv.seed(seed)
        obs = venv.reset()
        log = [[("reset", obs["grid"][i].copy(), obs["ego"][i].copy())] for i in range(n)]
        for t in range(steps):
            obs, rew, done, infos = venv.step(acts[t])
            for i in range(n):
                if done[i]:
                    last = infos[i]["terminal_observation"]
                    assert infos[i]["outcome"] is not None and "TimeLimit.truncated" in infos[i]
                    log[i].append(("step", last["grid"], last["ego"], rew[i], True, acts[t, i]))
                    log[i].append(("reset", obs["grid"][i].copy(), obs["ego"][i].copy()))
                else:
                    log[i].append(("step", obs["grid"][i].copy(), obs["ego"][i].copy(), rew[i], False, acts[t, i]))
        assert venv.get_attr("episode_seed", indices=[3])[0] is not None
    finally:
        venv.close()
    assert sum(e[0] == "reset" for lg in log for e in lg) >= n + 3  # some envs ran several episodes
    for i in range(n):
        env = DenseMergeEnv(**KWARGS)
        try:
            for j, entry in enumerate(log[i]):
                if entry[0] == "reset":
                    o, _ = env.reset(seed=seed + i) if j == 0 else env.reset()
                else:
                    o, r, te, tr, _ = env.step(entry[5])
                    assert (r, te or tr) == (entry[3], entry[4])
                assert np.array_equal(o["grid"], entry[1]) and np.array_equal(o["ego"], entry[2])
        finally:
            env.close()


def test_the_local_worker_plays_the_episodes_the_worker_processes_play():
    """Worker 0 in this process (the default of ``densesumo train``) or in a process of its own: the same
    observations, rewards, dones and outcomes, episode ends and autoresets included."""
    n, steps = 4, 70
    acts = np.random.default_rng(8).uniform(-1, 1, (steps, n, 2)).astype(np.float32)
    acts[..., 0] = np.abs(acts[..., 0])  # mostly accelerating: episodes end soon
    logs = []
    for local in (True, False):
        venv = BatchedVecEnv(n, KWARGS, processes=2, local_worker=local)
        try:
            assert (venv._local is not None) == local and (venv.procs[0] is None) == local
            venv.seed(31)
            obs = venv.reset()
            log = [obs]
            for t in range(steps):
                obs, rew, done, infos = venv.step(acts[t])
                log.append((obs, rew, done, [i.get("outcome") for i in infos]))
            logs.append(log)
        finally:
            venv.close()
    assert sum(d.sum() for _, _, d, _ in logs[0][1:]) >= 2  # episodes ended and were reset
    for a, b in zip(logs[0][1:], logs[1][1:], strict=True):
        assert all(np.array_equal(a[0][k], b[0][k]) for k in a[0])
        assert np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2]) and a[3] == b[3]


def test_a_sumo_error_in_the_local_worker_loses_its_episodes_and_restarts_its_sumo():
    import libsumo

    venv = BatchedVecEnv(4, KWARGS, processes=2, local_worker=True)
    try:
        venv.reset()
        actions = np.zeros((4, 2), dtype=np.float32)
        venv.step(actions)
        broken = venv._local

        def fail(actions):
            raise libsumo.TraCIException("vehicle 'x' is not known")

        broken.step = fail
        obs, rewards, dones, infos = venv.step(actions)
        assert list(dones[:2]) == [True, True] and all(i.get("lost_episode") for i in infos[:2])
        assert not any(i.get("lost_episode") for i in infos[2:]) and venv.lost_episodes == 2
        assert venv._local is not broken and not broken.venv.batch.sim.running  # closed, and a new SUMO
        for _ in range(3):
            obs, rewards, dones, infos = venv.step(actions)
        assert obs["grid"].shape == (4, 4, 3, 101) and not any(i.get("lost_episode") for i in infos)
    finally:
        venv.close()
    assert venv._local is None


@pytest.mark.slow
@pytest.mark.parametrize("local", [False, True])
def test_a_killed_worker_loses_its_episodes_and_the_run_goes_on(local):
    from stable_baselines3.common.vec_env import VecMonitor

    inner = BatchedVecEnv(4, KWARGS, processes=2, local_worker=local)
    venv = VecMonitor(inner, info_keywords=("is_success", "time_to_merge"))  # as densesumo train logs episodes
    try:
        venv.reset()
        actions = np.zeros((4, 2), dtype=np.float32)
        venv.step(actions)
        victim = inner.procs[1]
        os.kill(victim.pid, signal.SIGKILL)
        victim.join(timeout=10)
        obs, rewards, dones, infos = venv.step(actions)
        assert list(dones[2:]) == [True, True] and all(i.get("lost_episode") for i in infos[2:])
        assert rewards[2] == 0.0 and not any(i.get("lost_episode") for i in infos[:2])
        assert inner.lost_episodes == 2 and inner.procs[1].pid != victim.pid
        for _ in range(3):
            obs, rewards, dones, infos = venv.step(actions)
        assert obs["grid"].shape == (4, 4, 3, 101) and not any(i.get("lost_episode") for i in infos)
        with pytest.raises(ValueError, match="3 rows for 4 envs"):
            venv.step(actions[:3])
    finally:
        venv.close()


def test_bad_env_arguments_fail_in_the_calling_process():
    with pytest.raises(ValueError, match="n_vehicles"):
        BatchedVecEnv(2, {"n_vehicles": -3}, processes=1)


def test_rays_own_errors_on_any_call_to_the_cluster_end_the_run_as_a_lost_backend():
    """Ray says the head is gone in several ways and places (a timed-out lookup when an actor is registered, a
    dead connection at a ``get``): each is :class:`BackendLost` (the run stops with its checkpoint, exit 2);
    an error of anything else is left as it is."""
    from densesumo.sb3 import BackendLost, RayVecEnv

    GetTimeoutError = type("GetTimeoutError", (TimeoutError,), {"__module__": "ray.exceptions"})
    lost = RayVecEnv._lost(GetTimeoutError("There was timeout in getting the actor handle"))
    assert isinstance(lost, BackendLost) and "GetTimeoutError" in str(lost) and "--resume" in str(lost)
    bug = KeyError("obs")
    assert RayVecEnv._lost(bug) is bug
