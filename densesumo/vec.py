"""A stable-baselines3 ``SubprocVecEnv`` that survives a dead worker.

libsumo runs one simulation per process, so vector envs are subprocess envs. If a worker dies (killed,
or SUMO crashes), :class:`RestartingSubprocVecEnv` starts a new one in its place, resets it, and
reports that worker's episode as lost: ``done=True``, reward 0 and ``info["lost_episode"] = True``.
The run goes on; ``lost_episodes`` counts them.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnvStepReturn
from stable_baselines3.common.vec_env.subproc_vec_env import SubprocVecEnv, _stack_obs, _worker

_DEAD = (EOFError, ConnectionResetError, BrokenPipeError)


class RestartingSubprocVecEnv(SubprocVecEnv):
    def __init__(self, env_fns: list[Callable[[], gym.Env]], start_method: str | None = "forkserver"):
        self._env_fns = list(env_fns)
        self._start_method = start_method or "forkserver"
        self.lost_episodes = 0
        super().__init__(env_fns, start_method=start_method)

    def _respawn(self, i: int):
        """Replace worker ``i`` with a fresh process; return its first observation."""
        old = self.processes[i]
        if old.is_alive():
            old.kill()
        old.join(timeout=5)
        try:
            self.remotes[i].close()
        except OSError:
            pass
        ctx = mp.get_context(self._start_method)
        remote, work_remote = ctx.Pipe()
        proc = ctx.Process(target=_worker, args=(work_remote, remote, CloudpickleWrapper(self._env_fns[i])),
                           daemon=True)
        proc.start()
        work_remote.close()
        remotes = list(self.remotes)
        remotes[i] = remote
        self.remotes = tuple(remotes)
        self.processes[i] = proc
        remote.send(("reset", (None, {})))
        obs, reset_info = remote.recv()
        return obs, reset_info

    def step_async(self, actions: np.ndarray) -> None:
        self._sent = []
        for remote, action in zip(self.remotes, actions, strict=True):
            try:
                remote.send(("step", action))
                self._sent.append(True)
            except _DEAD:
                self._sent.append(False)
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        results = []
        for i, remote in enumerate(self.remotes):
            try:
                if not self._sent[i]:
                    raise EOFError
                results.append(remote.recv())
            except _DEAD:
                self.lost_episodes += 1
                obs, reset_info = self._respawn(i)
                info = {"lost_episode": True, "terminal_observation": obs, "TimeLimit.truncated": False}
                results.append((obs, 0.0, True, info, reset_info))
        self.waiting = False
        obs, rews, dones, infos, self.reset_infos = zip(*results, strict=True)
        return _stack_obs(obs, self.observation_space), np.stack(rews), np.stack(dones), infos

    def close(self) -> None:
        """Close the live workers; dead ones are only reaped (no respawn on the way out)."""
        if self.closed:
            return
        if self.waiting:
            for remote in self.remotes:
                try:
                    remote.recv()
                except _DEAD:
                    pass
        for remote in self.remotes:
            try:
                remote.send(("close", None))
            except _DEAD:
                pass
        for process in self.processes:
            process.join(timeout=10)
            if process.is_alive():
                process.kill()
        for remote in self.remotes:
            remote.close()
        self.closed = True
