"""Vector envs that survive a dead worker: for stable-baselines3 and for gymnasium.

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
        reap_worker(self.processes[i], self.remotes[i])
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
        self._sent = send_steps(self.remotes, actions)
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        def lost(i: int):
            self.lost_episodes += 1
            obs, reset_info = self._respawn(i)
            info = {"lost_episode": True, "terminal_observation": obs, "TimeLimit.truncated": False}
            return obs, 0.0, True, info, reset_info

        results = receive_steps(self.remotes, self._sent, lost)
        self.waiting = False
        obs, rews, dones, infos, self.reset_infos = zip(*results, strict=True)
        return _stack_obs(obs, self.observation_space), np.stack(rews), np.stack(dones), infos

    def close(self) -> None:
        if self.closed:
            return
        close_workers(self.remotes, self.processes, self.waiting)
        self.closed = True


def send_steps(remotes, actions) -> list[bool]:
    """Send each worker its ``("step", action)``; False where the worker is dead (``receive_steps`` replaces it)."""
    sent = []
    for remote, action in zip(remotes, actions, strict=True):
        try:
            remote.send(("step", action))
            sent.append(True)
        except _DEAD:
            sent.append(False)
    return sent


def receive_steps(remotes, sent: list[bool], lost: Callable[[int], object]) -> list:
    """Each worker's reply to ``send_steps``; for a dead worker ``i``, ``lost(i)`` (which replaces it)."""
    results = []
    for i, remote in enumerate(remotes):
        try:
            if not sent[i]:
                raise EOFError
            results.append(remote.recv())
        except _DEAD:
            results.append(lost(i))
    return results


def reap_worker(process, remote) -> None:
    """Make sure a worker being replaced is gone, and close its pipe."""
    if process.is_alive():
        process.kill()
    process.join(timeout=5)
    try:
        remote.close()
    except OSError:
        pass


def close_workers(remotes, processes, waiting: bool) -> None:
    """Close the live workers of a subprocess vector env; dead ones are only reaped (no respawn on the way
    out). ``waiting``: a step was sent and not received yet."""
    if waiting:  # a step under way: take its replies, but only those still to come (an interrupt may have come
        for remote in remotes:  # after some were received: a blocking recv would then wait for ever)
            try:
                if remote.poll(10):
                    remote.recv()
            except _DEAD:
                pass
    for remote in remotes:
        try:
            remote.send(("close", None))
        except _DEAD:
            pass
    for process in processes:
        process.join(timeout=10)
        if process.is_alive():
            process.kill()
    for remote in remotes:
        remote.close()


class RestartingAsyncVectorEnv(gym.vector.AsyncVectorEnv):
    """gymnasium's ``AsyncVectorEnv`` that replaces a dead worker and reports its episode lost.

    The lost env's slot in that step comes back as the first observation of a fresh episode with
    reward 0, ``truncated=True`` and ``info["lost_episode"]`` set; the run goes on. Observations go
    through the pipes (``shared_memory=False``), so a new worker needs nothing of the old one's.
    """

    def __init__(self, env_fns, context: str | None = "forkserver", **kwargs) -> None:
        kwargs["shared_memory"] = False
        self._context_name = context or "forkserver"
        self.lost_episodes = 0
        super().__init__(env_fns, context=context, **kwargs)

    def _respawn(self, i: int):
        from gymnasium.vector.async_vector_env import _async_worker
        from gymnasium.vector.utils import CloudpickleWrapper as GymCloudpickleWrapper

        old = self.processes[i]
        if old.is_alive():
            old.kill()
        old.join(timeout=5)
        ctx = mp.get_context(self._context_name)
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_async_worker, name=f"Worker<{type(self).__name__}>-{i}", daemon=True,
                           args=(i, GymCloudpickleWrapper(self.env_fns[i]), child, parent, None, self.error_queue,
                                 self.autoreset_mode, None))
        proc.start()
        child.close()
        self.parent_pipes[i] = parent
        self.processes[i] = proc
        parent.send(("reset", {}))
        (obs, info), ok = parent.recv()
        if not ok:
            raise RuntimeError(f"worker {i} failed to reset after a restart")
        return obs, info

    def step_async(self, actions) -> None:
        from gymnasium.vector.async_vector_env import AsyncState
        from gymnasium.vector.utils import iterate

        self._assert_is_running()
        for pipe, action in zip(self.parent_pipes, iterate(self.action_space, actions), strict=True):
            try:
                pipe.send(("step", action))
            except _DEAD:  # a dead worker: step_wait replaces it; the others still get their action
                pass
        self._state = AsyncState.WAITING_STEP

    def step_wait(self, timeout: float | None = None):
        from gymnasium.vector.async_vector_env import AsyncState
        from gymnasium.vector.utils import concatenate

        obs_list, rewards, terms, truncs, infos, successes = [], [], [], [], {}, []
        for i, pipe in enumerate(self.parent_pipes):
            try:
                if not self.processes[i].is_alive() and not pipe.poll():
                    raise EOFError
                (ret, ok) = pipe.recv()
            except _DEAD:
                self.lost_episodes += 1
                obs, info = self._respawn(i)
                ret, ok = (obs, 0.0, False, True, {**info, "lost_episode": True}), True
            successes.append(ok)
            if ok:
                obs_list.append(ret[0])
                rewards.append(ret[1])
                terms.append(ret[2])
                truncs.append(ret[3])
                infos = self._add_info(infos, ret[4], i)
        self._raise_if_errors(successes)
        self.observations = concatenate(self.single_observation_space, obs_list, self.observations)
        self._state = AsyncState.DEFAULT
        return (self.observations, np.array(rewards, dtype=np.float64), np.array(terms, dtype=np.bool_),
                np.array(truncs, dtype=np.bool_), infos)
