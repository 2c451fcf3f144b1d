"""The env in gymnasium's own AsyncVectorEnv (spawn and forkserver): each worker plays the single env's episode.
(densesumo's vector envs: tests/test_batch.py, tests/test_sb3.py, tests/test_train_ray.py.)"""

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
