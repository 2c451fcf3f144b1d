"""A stable-baselines3 ``VecEnv`` over batched SUMO workers: ``densesumo train --backend batched``.

:class:`BatchedVecEnv` runs ``n_envs`` scenarios as ``processes`` worker processes × ``n_envs / processes``
scenarios each; a worker holds one :class:`~densesumo.vector.DenseMergeVecEnv` (its scenarios on road
copies of one SUMO, one ``simulationStep`` for all of them). One pipe round trip per worker and step,
instead of one per scenario as with SB3's ``SubprocVecEnv``, and one process per core.

SB3's conventions hold: a scenario whose episode ends is reset in the same step (a reset needs no SUMO
step), ``infos[i]["terminal_observation"]`` is its last observation and ``"TimeLimit.truncated"`` says
whether it ended by timeout. As with :class:`~densesumo.vec.RestartingSubprocVecEnv`, a worker that dies
(killed, or SUMO crashes) is replaced: its scenarios' episodes are reported lost (``done``, reward 0,
``info["lost_episode"]``) and counted in ``lost_episodes``; the run goes on.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnv, VecEnvStepReturn

from densesumo.batch import NET_COPIES
from densesumo.vec import close_workers, reap_worker, receive_steps, send_steps


def split_envs(n_envs: int, processes: int = 0) -> tuple[int, int]:
    """(processes, scenarios per process) for ``n_envs`` scenarios; ``processes`` 0 = as many as there are
    cores (``os.cpu_count()``), reduced to the largest that divides ``n_envs`` with ≤ 16 scenarios each."""
    if not (isinstance(n_envs, int | np.integer) and n_envs >= 1):
        raise ValueError(f"n_envs={n_envs!r}: must be a positive integer")
    if processes:
        if not (isinstance(processes, int | np.integer) and 1 <= processes <= n_envs and n_envs % processes == 0):
            raise ValueError(f"processes={processes!r}: must divide n_envs={n_envs} (1 to {n_envs})")
        if n_envs // processes > NET_COPIES:
            raise ValueError(f"processes={processes}: {n_envs // processes} scenarios per process, at most "
                             f"{NET_COPIES} (the copies of the net): use more processes")
        return int(processes), n_envs // processes
    cores = max(os.cpu_count() or 1, 1)
    fits = [p for p in range(1, n_envs + 1) if n_envs % p == 0 and n_envs // p <= NET_COPIES]
    if not fits:  # pragma: no cover - every n_envs has p = n_envs
        raise ValueError(f"n_envs={n_envs}: cannot be split")
    under = [p for p in fits if p <= cores]
    return (max(under) if under else min(fits)), n_envs // (max(under) if under else min(fits))


def _worker(remote, parent_remote, make_fn: CloudpickleWrapper) -> None:
    parent_remote.close()
    venv = make_fn.var()
    try:
        while True:
            cmd, data = remote.recv()
            if cmd == "step":
                obs, rews, dones, infos = [], [], [], []
                for o, r, te, tr, info, final in venv.step_slots(data):
                    if final is not None:
                        info = {**final[1], "terminal_observation": final[0],
                                "TimeLimit.truncated": bool(tr and not te), "reset_info": info}
                    obs.append(o)
                    rews.append(r)
                    dones.append(te or tr)
                    infos.append(info)
                remote.send((venv.stack_obs(obs), np.array(rews), np.array(dones), infos))
            elif cmd == "reset":
                seeds, options = data
                obs, infos = [], []
                for env, s, opt in zip(venv.envs, seeds, options, strict=True):
                    o, info = env.reset(seed=s, options=opt or None)
                    obs.append(o)
                    infos.append(info)
                remote.send((venv.stack_obs(obs), infos))
            elif cmd == "get_attr":
                remote.send([getattr(env, data) for env in venv.envs])
            elif cmd == "set_attr":
                name, value, positions = data
                for p in positions:
                    setattr(venv.envs[p], name, value)
                remote.send(None)
            elif cmd == "env_method":
                name, args, kwargs = data
                remote.send([getattr(env, name)(*args, **kwargs) for env in venv.envs])
            elif cmd == "spaces":
                remote.send((venv.single_observation_space, venv.single_action_space))
            elif cmd == "close":
                break
            else:
                raise NotImplementedError(f"{cmd!r} is not a BatchedVecEnv worker command")
    except (KeyboardInterrupt, EOFError, BrokenPipeError, ConnectionResetError):
        pass  # Ctrl-C, or the trainer is gone (killed): stop quietly, no orphan traceback
    finally:
        venv.close()
        remote.close()


class _MakeBatch:
    """Picklable factory of one worker's DenseMergeVecEnv."""

    def __init__(self, k: int, env_kwargs: dict[str, Any]) -> None:
        self.k, self.env_kwargs = k, dict(env_kwargs)

    def __call__(self):
        from densesumo.vector import DenseMergeVecEnv

        return DenseMergeVecEnv(num_envs=self.k, **self.env_kwargs)


class BatchedVecEnv(VecEnv):
    """``n_envs`` merge scenarios for stable-baselines3, ``processes`` SUMO processes × ``n_envs/processes``
    scenarios (0 = one process per core: :func:`split_envs`). ``env_kwargs``: those of ``DenseMerge-v0``."""

    def __init__(self, n_envs: int, env_kwargs: dict[str, Any] | None = None, processes: int = 0,
                 start_method: str = "forkserver") -> None:
        from densesumo.env import DenseMergeEnv

        self.env_kwargs = dict(env_kwargs or {})
        DenseMergeEnv(**self.env_kwargs)  # bad arguments fail here, in this process, with the env's own message
        self.processes, self.per_process = split_envs(n_envs, processes)
        self._ctx = mp.get_context(start_method)
        self._make = _MakeBatch(self.per_process, self.env_kwargs)
        self.remotes: list = [None] * self.processes
        self.procs: list = [None] * self.processes
        for w in range(self.processes):
            self._spawn(w)
        self.remotes[0].send(("spaces", None))
        obs_space, act_space = self.remotes[0].recv()
        super().__init__(n_envs, obs_space, act_space)
        self.lost_episodes = 0
        self.waiting = False
        self.closed = False
        self._sent: list[bool] = []

    def _spawn(self, w: int) -> None:
        remote, work_remote = self._ctx.Pipe()
        proc = self._ctx.Process(target=_worker, args=(work_remote, remote, CloudpickleWrapper(self._make)),
                                 daemon=True)
        proc.start()
        work_remote.close()
        self.remotes[w], self.procs[w] = remote, proc

    def _respawn(self, w: int):
        """Replace worker ``w`` by a fresh process; return its scenarios' first observations and infos."""
        reap_worker(self.procs[w], self.remotes[w])
        self._spawn(w)
        self.remotes[w].send(("reset", ([None] * self.per_process, [None] * self.per_process)))
        return self.remotes[w].recv()

    def _chunks(self, x) -> list:
        k = self.per_process
        return [x[w * k:(w + 1) * k] for w in range(self.processes)]

    # --- the VecEnv interface ----------------------------------------------------------------------
    def reset(self):
        seeds = [None if s is None else int(s) for s in self._seeds]  # VecEnv.seed(s) sets s + i for env i
        for remote, s, o in zip(self.remotes, self._chunks(seeds), self._chunks(self._options), strict=True):
            remote.send(("reset", (s, o)))
        results = [remote.recv() for remote in self.remotes]
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [info for _, infos in results for info in infos]
        return {k: np.concatenate([obs[k] for obs, _ in results]) for k in results[0][0]}

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if actions.shape[0] != self.num_envs:
            raise ValueError(f"actions: {actions.shape[0]} rows for {self.num_envs} envs")
        self._sent = send_steps(self.remotes, self._chunks(actions))
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        def lost(w: int):
            self.lost_episodes += self.per_process
            obs, reset_infos = self._respawn(w)
            infos = [{"lost_episode": True, "TimeLimit.truncated": False,
                      "terminal_observation": {k: v[i] for k, v in obs.items()}, "reset_info": reset_infos[i]}
                     for i in range(self.per_process)]
            return obs, np.zeros(self.per_process), np.ones(self.per_process, dtype=bool), infos

        results = receive_steps(self.remotes, self._sent, lost)
        self.waiting = False
        obs = {k: np.concatenate([r[0][k] for r in results]) for k in results[0][0]}
        rews = np.concatenate([r[1] for r in results])
        dones = np.concatenate([r[2] for r in results])
        infos = [info for r in results for info in r[3]]
        self.reset_infos = [info.get("reset_info", {}) if d else {} for info, d in zip(infos, dones, strict=True)]
        return obs, rews, dones, infos

    def close(self) -> None:
        if self.closed:
            return
        close_workers(self.remotes, self.procs, self.waiting)
        self.closed = True

    def _targets(self, indices) -> list[tuple[int, list[int]]]:
        """(worker, positions within it) for the env ``indices``."""
        by: dict[int, list[int]] = {}
        for i in self._get_indices(indices):
            by.setdefault(i // self.per_process, []).append(i % self.per_process)
        return sorted(by.items())

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        out = []
        for w, pos in self._targets(indices):
            self.remotes[w].send(("get_attr", attr_name))
            vals = self.remotes[w].recv()
            out.extend(vals[p] for p in pos)
        return out

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for w, pos in self._targets(indices):
            self.remotes[w].send(("set_attr", (attr_name, value, pos)))
            self.remotes[w].recv()

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        out = []
        for w, pos in self._targets(indices):
            self.remotes[w].send(("env_method", (method_name, method_args, method_kwargs)))
            vals = self.remotes[w].recv()
            out.extend(vals[p] for p in pos)
        return out

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._get_indices(indices))
