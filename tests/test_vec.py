"""Vector envs: SB3 SubprocVecEnv / gymnasium AsyncVectorEnv with spawn and forkserver; a killed
worker is replaced and its episode reported lost."""

import os
import signal

import gymnasium as gym
import numpy as np
import pytest

import densesumo


def make(n_vehicles=15):
    def _f():
        import gymnasium as gym


        return gym.make(densesumo.ENV_ID, n_vehicles=n_vehicles)

    return _f


@pytest.mark.slow
@pytest.mark.parametrize("method", ["spawn", "forkserver"])
def test_gymnasium_async_vector_env(method):
    actions = np.random.default_rng(0).uniform(-1, 1, (5, 2, 2)).astype(np.float32)
    venv = gym.vector.AsyncVectorEnv([make(), make()], context=method)
    try:
        obs, info = venv.reset(seed=[1, 2])
        assert list(info["episode_seed"]) == [1, 2]
        grids, rewards = [obs["grid"]], []
        for a in actions:
            obs, r, term, trunc, info = venv.step(a)
            grids.append(obs["grid"])
            rewards.append(r)
    finally:
        venv.close()
    # each worker plays exactly the episode a single env plays with the same seed and actions
    for k, seed in enumerate((1, 2)):
        env = make()()
        try:
            o, _ = env.reset(seed=seed)
            assert np.array_equal(o["grid"], grids[0][k])
            for t, a in enumerate(actions):
                o, r, term, trunc, _ = env.step(a[k])
                assert np.array_equal(o["grid"], grids[t + 1][k]) and r == rewards[t][k]
                if term or trunc:
                    break
        finally:
            env.close()


@pytest.mark.slow
@pytest.mark.parametrize("method", ["spawn", "forkserver"])
def test_sb3_subproc_vec_env_restarts_a_killed_worker(method):
    from densesumo.vec import RestartingSubprocVecEnv

    venv = RestartingSubprocVecEnv([make(), make()], start_method=method)
    try:
        venv.seed(3)
        venv.reset()
        actions = np.zeros((2, 2), dtype=np.float32)
        venv.step(actions)
        victim = venv.processes[1]
        os.kill(victim.pid, signal.SIGKILL)
        victim.join(timeout=10)
        obs, rewards, dones, infos = venv.step(actions)
        assert dones[1] and infos[1].get("lost_episode") and rewards[1] == 0.0
        assert not infos[0].get("lost_episode")
        assert venv.lost_episodes == 1 and venv.processes[1].pid != victim.pid
        for _ in range(3):  # the run goes on, on both workers
            obs, rewards, dones, infos = venv.step(actions)
        assert obs["grid"].shape == (2, 4, 3, 101) and not any(i.get("lost_episode") for i in infos)
    finally:
        venv.close()


@pytest.mark.slow
@pytest.mark.parametrize("method", ["spawn", "forkserver"])
def test_gymnasium_async_vector_env_restarts_a_killed_worker(method):
    from densesumo.vec import RestartingAsyncVectorEnv

    venv = RestartingAsyncVectorEnv([make(), make()], context=method)
    try:
        venv.reset(seed=[1, 2])
        actions = np.zeros((2, 2), dtype=np.float32)
        venv.step(actions)
        victim = venv.processes[0]
        os.kill(victim.pid, signal.SIGKILL)
        victim.join(timeout=10)
        obs, r, term, trunc, info = venv.step(actions)
        assert trunc[0] and r[0] == 0.0 and info["lost_episode"][0] and not info["_lost_episode"][1]
        assert venv.lost_episodes == 1 and venv.processes[0].pid != victim.pid
        for _ in range(3):
            obs, r, term, trunc, info = venv.step(actions)
        assert obs["grid"].shape == (2, 4, 3, 101) and np.isfinite(r).all()
    finally:
        venv.close()
