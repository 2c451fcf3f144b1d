"""stable-baselines3 vector envs over batched SUMO workers: ``densesumo train --backend batched`` and ``ray``.

Both run ``n_envs`` scenarios as ``workers × n_envs / workers``: a worker (a :class:`SlotServer`) holds one
:class:`~densesumo.vector.DenseMergeVecEnv` — its scenarios on road copies of one SUMO, one ``simulationStep``
for all of them — and is asked one round trip per step for all its scenarios. :class:`BatchedVecEnv` keeps
its workers in local processes over pipes (one per core), worker 0 in the trainer's own process by default
(``local_worker``: it steps its scenarios while the others step theirs, instead of waiting for them);
:class:`RayVecEnv` in Ray actors, on this machine or a cluster. With the same layout (workers × scenarios) and
seeds they all play the same episodes.

SB3's conventions hold: a scenario whose episode ends is reset in the same step (a reset needs no SUMO
step), ``infos[i]["terminal_observation"]`` is its last observation and ``"TimeLimit.truncated"`` says
whether it ended by timeout. A worker that dies (killed, SUMO crashes, its node goes away) is replaced: its
scenarios' episodes are reported lost (``done``, reward 0, ``info["lost_episode"]``) and counted in
``lost_episodes``; the run goes on. A Ray cluster that stops answering raises :class:`BackendLost`.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from abc import abstractmethod
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnv, VecEnvStepReturn

from densesumo.batch import NET_COPIES
from densesumo.errors import UserError
from densesumo.sim import SUMO_FAILURES

_DEAD = (EOFError, ConnectionResetError, BrokenPipeError)
"""What a pipe to a dead worker raises."""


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


class BackendLost(UserError):
    """The workers' cluster went away (a Ray head that stopped answering): training stops with its checkpoint."""


class SlotServer:
    """One worker: ``k`` scenarios on one SUMO (a ``DenseMergeVecEnv``), answering in SB3's terms. Runs in a
    worker process (:class:`BatchedVecEnv`) or as a Ray actor (:class:`RayVecEnv`)."""

    def __init__(self, k: int, env_kwargs: dict[str, Any]) -> None:
        from densesumo.vector import DenseMergeVecEnv

        self.venv = DenseMergeVecEnv(num_envs=k, **env_kwargs)

    def step(self, actions):
        obs, rews, dones, infos = [], [], [], []
        for o, r, te, tr, info, final in self.venv.step_slots(actions):
            if final is not None:
                info = {**final[1], "terminal_observation": final[0],
                        "TimeLimit.truncated": bool(tr and not te), "reset_info": info}
            obs.append(o)
            rews.append(r)
            dones.append(te or tr)
            infos.append(info)
        return self.venv.stack_obs(obs), np.array(rews), np.array(dones), infos

    def reset(self, seeds, options):
        obs, infos = [], []
        for env, s, opt in zip(self.venv.envs, seeds, options, strict=True):
            o, info = env.reset(seed=s, options=opt or None)
            obs.append(o)
            infos.append(info)
        return self.venv.stack_obs(obs), infos

    def get_attr(self, name: str) -> list:
        return [getattr(env, name) for env in self.venv.envs]

    def set_attr(self, name: str, value: Any, positions) -> None:
        for p in positions:
            setattr(self.venv.envs[p], name, value)

    def env_method(self, name: str, args, kwargs) -> list:
        return [getattr(env, name)(*args, **kwargs) for env in self.venv.envs]

    def spaces(self):
        return self.venv.single_observation_space, self.venv.single_action_space

    def close(self) -> None:
        self.venv.close()


def _worker(remote, parent_remote, make_fn: CloudpickleWrapper) -> None:
    parent_remote.close()
    server = make_fn.var()
    try:
        while True:
            cmd, data = remote.recv()
            if cmd == "close":
                break
            if cmd == "step":  # (vec.send_steps' message)
                remote.send(server.step(data))
            elif cmd in _COMMANDS:
                remote.send(getattr(server, cmd)(*data))
            else:
                raise ValueError(f"{cmd!r} is not a SlotServer command")  # a bug of the caller
    except (KeyboardInterrupt, EOFError, BrokenPipeError, ConnectionResetError):
        pass  # Ctrl-C, or the trainer is gone (killed): stop quietly, no orphan traceback
    finally:
        server.close()
        remote.close()


_COMMANDS = ("reset", "get_attr", "set_attr", "env_method", "spaces")


class _MakeServer:
    """Picklable factory of one worker's SlotServer."""

    def __init__(self, k: int, env_kwargs: dict[str, Any]) -> None:
        self.k, self.env_kwargs = k, dict(env_kwargs)

    def __call__(self) -> SlotServer:
        return SlotServer(self.k, self.env_kwargs)


class _SlotVecEnv(VecEnv):
    """The VecEnv of ``workers`` SlotServers; a subclass says how a worker is started, asked and stopped."""

    def __init__(self, n_envs: int, env_kwargs: dict[str, Any] | None, workers: int) -> None:
        from densesumo.env import DenseMergeEnv

        self.env_kwargs = dict(env_kwargs or {})
        DenseMergeEnv(**self.env_kwargs)  # bad arguments fail here, in this process, with the env's own message
        self.processes, self.per_process = split_envs(n_envs, workers)
        self.lost_episodes = 0
        self.waiting = False
        self.closed = False
        for w in range(self.processes):
            self._start(w)
        obs_space, act_space = self._call(0, "spaces")
        super().__init__(n_envs, obs_space, act_space)

    # --- the transport (a subclass) -------------------------------------------------------------
    @abstractmethod
    def _start(self, w: int) -> None:
        """Start worker ``w``."""

    @abstractmethod
    def _replace(self, w: int) -> None:
        """Worker ``w`` is dead: start a fresh one in its place."""

    @abstractmethod
    def _call(self, w: int, cmd: str, *args):
        """Worker ``w``'s answer to the SlotServer method ``cmd``."""

    @abstractmethod
    def _call_all(self, cmd: str, args: list[tuple]) -> list:
        """Every worker's answer to ``cmd`` (with its own ``args``), the workers at work at once."""

    @abstractmethod
    def _send_steps(self, chunks: list) -> None:
        """Send each worker its actions."""

    @abstractmethod
    def _receive_steps(self, lost) -> list:
        """Each worker's step; ``lost(w)`` for a dead worker ``w``."""

    @abstractmethod
    def _stop_workers(self) -> None:
        """Stop every worker (a step may be under way: ``waiting``)."""

    # --- the VecEnv interface ----------------------------------------------------------------------
    def _respawn(self, w: int):
        """Replace worker ``w``; return its scenarios' first observations and infos."""
        self._replace(w)
        return self._call(w, "reset", [None] * self.per_process, [None] * self.per_process)

    def _chunks(self, x) -> list:
        k = self.per_process
        return [x[w * k:(w + 1) * k] for w in range(self.processes)]

    def reset(self):
        seeds = [None if s is None else int(s) for s in self._seeds]  # VecEnv.seed(s) sets s + i for env i
        results = self._call_all("reset", list(zip(self._chunks(seeds), self._chunks(self._options), strict=True)))
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [info for _, infos in results for info in infos]
        return {k: np.concatenate([obs[k] for obs, _ in results]) for k in results[0][0]}

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if actions.shape[0] != self.num_envs:
            raise ValueError(f"actions: {actions.shape[0]} rows for {self.num_envs} envs")
        self._send_steps(self._chunks(actions))
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        def lost(w: int):
            self.lost_episodes += self.per_process
            obs, reset_infos = self._respawn(w)
            # (is_success, time_to_merge: what the monitors log of every finished episode)
            infos = [{"lost_episode": True, "TimeLimit.truncated": False, "is_success": False, "time_to_merge": None,
                      "terminal_observation": {k: v[i] for k, v in obs.items()}, "reset_info": reset_infos[i]}
                     for i in range(self.per_process)]
            print(f"note: worker {w} died and was replaced; its {self.per_process} episodes under way are lost "
                  f"({self.lost_episodes} so far)", flush=True)
            return obs, np.zeros(self.per_process), np.ones(self.per_process, dtype=bool), infos

        results = self._receive_steps(lost)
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
        self._stop_workers()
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
            vals = self._call(w, "get_attr", attr_name)
            out.extend(vals[p] for p in pos)
        return out

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for w, pos in self._targets(indices):
            self._call(w, "set_attr", attr_name, value, pos)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        out = []
        for w, pos in self._targets(indices):
            vals = self._call(w, "env_method", method_name, method_args, method_kwargs)
            out.extend(vals[p] for p in pos)
        return out

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._get_indices(indices))


class BatchedVecEnv(_SlotVecEnv):
    """``n_envs`` merge scenarios for stable-baselines3, ``processes`` SUMO processes × ``n_envs/processes``
    scenarios (0 = one process per core: :func:`split_envs`), over pipes. ``env_kwargs``: those of
    ``DenseMerge-v0``.

    ``local_worker``: worker 0 runs in this process (its SUMO in libsumo beside the policy) and steps its
    scenarios while the worker processes step theirs; the others are ``processes - 1`` worker processes. The
    episodes are the same either way; the trainer's wait becomes work, and a step needs one process fewer to
    wake (1.26–1.32× the env steps/s of ``densesumo train`` on 2 cores: docs/performance.md). This
    process must not run another SUMO meanwhile (validation runs in a child process: ``training.train``). A
    SUMO error in worker 0 loses its episodes and restarts its SUMO, as a dead worker process is replaced."""

    def __init__(self, n_envs: int, env_kwargs: dict[str, Any] | None = None, processes: int = 0,
                 start_method: str = "forkserver", local_worker: bool = False) -> None:
        self._ctx = mp.get_context(start_method)
        self.local_worker = bool(local_worker)
        self._first = int(self.local_worker)
        """The first worker that is a process (1 with the local worker)."""
        self._local: SlotServer | None = None
        self._local_actions = None
        self.remotes: list = []
        self.procs: list = []
        self._sent: list[bool] = []
        super().__init__(n_envs, env_kwargs, processes)

    def _is_local(self, w: int) -> bool:
        return self.local_worker and w == 0

    def _start(self, w: int) -> None:
        if self._is_local(w):
            self._local = SlotServer(self.per_process, self.env_kwargs)
            remote = proc = None
        else:
            remote, work_remote = self._ctx.Pipe()
            make = CloudpickleWrapper(_MakeServer(self.per_process, self.env_kwargs))
            proc = self._ctx.Process(target=_worker, args=(work_remote, remote, make), daemon=True)
            proc.start()
            work_remote.close()
        if w < len(self.remotes):
            self.remotes[w], self.procs[w] = remote, proc
        else:
            self.remotes.append(remote)
            self.procs.append(proc)

    def _replace(self, w: int) -> None:
        if self._is_local(w):
            try:
                self._local.close()
            except Exception:  # its SUMO is broken already: the new one replaces it
                pass
        else:
            reap_worker(self.procs[w], self.remotes[w])
        self._start(w)

    def _call(self, w: int, cmd: str, *args):
        if self._is_local(w):
            return getattr(self._local, cmd)(*args)
        self.remotes[w].send((cmd, args))
        return self.remotes[w].recv()

    def _call_all(self, cmd: str, args: list[tuple]) -> list:
        first = self._first
        for remote, a in zip(self.remotes[first:], args[first:], strict=True):  # every worker at work at once
            remote.send((cmd, a))
        local = [getattr(self._local, cmd)(*args[0])] if self.local_worker else []
        return local + [remote.recv() for remote in self.remotes[first:]]

    def _send_steps(self, chunks: list) -> None:
        first = self._first
        self._local_actions = chunks[0] if self.local_worker else None
        self._sent = send_steps(self.remotes[first:], chunks[first:])  # (the worker processes')

    def _receive_steps(self, lost) -> list:
        first = self._first
        out = []
        if self.local_worker:  # stepped here while the worker processes step theirs
            actions, self._local_actions = self._local_actions, None
            try:
                out.append(self._local.step(actions))
            except SUMO_FAILURES as exc:
                print(f"note: worker 0's SUMO failed ({type(exc).__name__}: {str(exc).strip()[:200]})", flush=True)
                out.append(lost(0))
        return out + receive_steps(self.remotes[first:], self._sent, lambda i: lost(i + first))

    def _stop_workers(self) -> None:
        close_workers(self.remotes[self._first:], self.procs[self._first:], self.waiting)
        if self._local is not None:
            self._local.close()
            self._local = None


class RayVecEnv(_SlotVecEnv):
    """``n_envs`` merge scenarios for stable-baselines3 in ``actors`` Ray actors × ``n_envs/actors`` scenarios
    (0 = as many as this machine has cores: :func:`split_envs`), each actor a :class:`SlotServer` asked one
    round trip per step. ``address``: a running cluster (``auto``, ``HOST:PORT``); none starts Ray on this
    machine. ``timeout_s`` (default ``$DENSESUMO_RAY_TIMEOUT_S`` or 120): a step that does not come back in this
    long means the cluster is gone (:class:`BackendLost`)."""

    def __init__(self, n_envs: int, env_kwargs: dict[str, Any] | None = None, actors: int = 0,
                 address: str | None = None, timeout_s: float | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise UserError("--backend ray needs Ray: pip install 'densesumo[ray]'") from None
        self._ray = ray
        self._owns_ray = not ray.is_initialized()
        # Ray ends this whole process 60 s after it loses its cluster's head (GCS), before any call returns an
        # error: give it longer than a step's timeout, so that the run can stop with its checkpoint instead
        os.environ.setdefault("RAY_gcs_rpc_server_reconnect_timeout_s", "86400")
        if timeout_s is None:
            timeout_s = float(os.environ.get(RAY_TIMEOUT_VARIABLE, "120"))
        if self._owns_ray:
            try:
                ray.init(address=address or "local", include_dashboard=False, log_to_driver=False,
                         namespace=RAY_NAMESPACE)
            except ConnectionError as exc:
                raise UserError(f"--address {address}: no Ray cluster answers there ({exc})") from None
        self._server = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(SlotServer)
        self.timeout_s = float(timeout_s)
        self._wait_s = max(self.timeout_s, 600.0)  # until the actors are up: starting them can take a while
        self.actors: list = []
        self._refs: list = []
        self._tag = f"{os.getpid()}-{id(self):x}"
        self._started = 0
        self._respawned: dict[int, tuple] = {}
        """Workers replaced between two steps: their new actors' first observations, for the next step."""
        super().__init__(n_envs, env_kwargs, actors)
        self._wait_s = self.timeout_s

    def _start(self, w: int) -> None:
        # named (namespace RAY_NAMESPACE), so another driver can find the actors: ray.util.list_named_actors()
        self._started += 1
        name = f"densesumo-train-{self._tag}-w{w}-{self._started}"
        try:  # (a named actor is registered with the head: with the head gone this is where Ray says so first)
            actor = self._server.options(name=name).remote(self.per_process, self.env_kwargs)
        except Exception as exc:
            raise self._lost(exc) from None
        if w < len(self.actors):
            self.actors[w] = actor
        else:
            self.actors.append(actor)

    def _replace(self, w: int) -> None:
        try:
            self._ray.kill(self.actors[w], no_restart=True)
        except Exception:  # already gone
            pass
        self._start(w)

    def _get(self, refs):
        from ray.exceptions import GetTimeoutError, RayActorError

        try:
            return self._ray.get(refs, timeout=self._wait_s)
        except RayActorError:
            raise
        except GetTimeoutError:
            raise BackendLost(f"the Ray cluster did not answer a step in {self._wait_s:.0f} s: training stops "
                              f"with its checkpoint (resume with --resume, on any backend)") from None
        except Exception as exc:
            raise self._lost(exc) from None

    def _remote(self, w: int, cmd: str, *args):
        """Ask actor ``w`` for ``cmd(*args)``: its object ref."""
        try:
            return getattr(self.actors[w], cmd).remote(*args)
        except Exception as exc:
            raise self._lost(exc) from None

    @staticmethod
    def _lost(exc: Exception) -> Exception:
        """What to raise for ``exc`` from a call that needs the cluster: Ray's own errors (the head or the
        connection to it gone, a lookup in it timed out) are :class:`BackendLost`; anything else is itself."""
        if type(exc).__module__.startswith("ray"):
            return BackendLost(f"the Ray cluster went away ({type(exc).__name__}: {str(exc).strip()[:200]}): "
                               f"training stops with its checkpoint (resume with --resume, on any backend)")
        return exc

    def _call(self, w: int, cmd: str, *args):
        return self._call_all_of([w], cmd, [args])[0]

    def _call_all(self, cmd: str, args: list[tuple]) -> list:
        return self._call_all_of(range(self.processes), cmd, args)

    def _call_all_of(self, workers, cmd: str, args: list[tuple]) -> list:
        from ray.exceptions import RayActorError

        workers = list(workers)
        refs = [self._remote(w, cmd, *a) for w, a in zip(workers, args, strict=True)]
        out = []
        for w, a, ref in zip(workers, args, refs, strict=True):
            try:
                out.append(self._get(ref))
                continue
            except RayActorError:
                pass
            # died between two steps: replaced now; unless this is a reset, its episodes under way are reported
            # lost at the next step (_respawned), and the call goes to the new actor
            if cmd == "reset":
                self._replace(w)
                print(f"note: worker {w} died and was replaced (at a reset: no episode was under way)", flush=True)
            else:
                self._respawned[w] = self._respawn(w)
            try:
                out.append(self._get(self._remote(w, cmd, *a)))
            except RayActorError:
                raise BackendLost(f"Ray actor {w} died twice during {cmd!r}") from None
        return out

    def _send_steps(self, chunks: list) -> None:
        self._refs = [None if w in self._respawned else self._remote(w, "step", c) for w, c in enumerate(chunks)]

    def _receive_steps(self, lost) -> list:
        from ray.exceptions import RayActorError

        refs, self._refs = self._refs, []
        if None not in refs:
            try:
                return self._get(refs)  # every actor's step in one wait (the usual case)
            except RayActorError:
                pass
        out = []
        for w, ref in enumerate(refs):
            try:
                if ref is None:  # replaced since the last step: its episodes are lost, its new ones begun
                    raise RayActorError()
                out.append(self._get(ref))
            except RayActorError:
                out.append(lost(w))
        return out

    def _respawn(self, w: int):
        if w in self._respawned:
            return self._respawned.pop(w)
        # (within a step's timeout, not the start-up's: with the head gone no replacement can start, and the run
        # must end with its checkpoint)
        return super()._respawn(w)

    def _stop_workers(self) -> None:
        for a in self.actors:
            try:
                a.close.remote()
            except Exception:  # the cluster is gone
                pass
        for a in self.actors:
            try:
                self._ray.kill(a, no_restart=True)
            except Exception:
                pass
        if self._owns_ray:  # started here for this env: nothing of it outlives the run
            self._ray.shutdown()


RAY_TIMEOUT_VARIABLE = "DENSESUMO_RAY_TIMEOUT_S"
"""Seconds a Ray step (or call) may take before the cluster counts as gone (default 120)."""
RAY_NAMESPACE = "densesumo"
"""The Ray namespace of the training actors (so another driver can find one by name: the actor-kill test)."""
