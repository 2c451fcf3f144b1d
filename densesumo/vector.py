"""``densesumo/DenseMergeVec-v0``: K merge scenarios in one process and one SUMO, as a gymnasium vector env.

Each of the K slots is a :class:`~densesumo.env.DenseMergeEnv` on one road copy of a
:class:`~densesumo.batch.BatchWorld`: the same observation and action spaces, rewards and infos as the
single env, and slot i seeded ``seed + i`` plays exactly the episodes ``DenseMergeEnv`` seeded
``seed + i`` plays (``tests/test_batch.py``). One ``simulationStep`` advances all slots.

Autoreset is gymnasium's ``SAME_STEP`` mode: a slot whose episode ends in a step is reset in that step
(a reset places the scene and needs no SUMO step); its last observation and info are in
``infos["final_obs"]`` / ``infos["final_info"]``, and the observation returned is the next episode's first.
``densesumo.sb3`` wraps it for stable-baselines3.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from densesumo.batch import BatchWorld
from densesumo.env import DenseMergeEnv
from densesumo.state import Control

_MISSING = object()


class DenseMergeVecEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 8, **env_kwargs: Any) -> None:
        probe = DenseMergeEnv(**env_kwargs)  # validates the arguments; never starts SUMO
        self.batch = BatchWorld(num_envs, probe.scenario, probe.ego_cfg, probe.sumo_cfg,
                                ego_mode="sumo" if probe.control == Control.SUMO else "external")
        self.envs = [DenseMergeEnv(world=w, **env_kwargs) for w in self.batch.slots]
        self.num_envs = num_envs
        self.single_observation_space = probe.observation_space
        self.single_action_space = probe.action_space
        self.observation_space = batch_space(probe.observation_space, num_envs)
        self.action_space = batch_space(probe.action_space, num_envs)

    def _check_open(self) -> None:
        if self.closed:
            raise RuntimeError("this DenseMergeVecEnv is closed (its SUMO has ended): make a new one")

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        self._check_open()
        seeds = [None if seed is None else seed + i for i in range(self.num_envs)] if not isinstance(seed, list) \
            else seed
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed: {len(seeds)} seeds for {self.num_envs} envs")
        infos: dict[str, Any] = {}
        obs = []
        for i, (env, s) in enumerate(zip(self.envs, seeds, strict=True)):
            o, info = env.reset(seed=s, options=options)
            obs.append(o)
            infos = self._add_info(infos, info, i)
        return self.stack_obs(obs), infos

    def step(self, actions):
        self._check_open()
        out = self.step_slots(actions)
        obs, rewards, terms, truncs, infos, finals = zip(*out, strict=True)
        batched = self.batch_infos(list(infos))
        for i, final in enumerate(finals):
            if final is not None:
                batched = self._add_info(batched, {"final_obs": final[0], "final_info": final[1]}, i)
        return (self.stack_obs(obs), np.array(rewards, dtype=np.float64), np.array(terms, dtype=bool),
                np.array(truncs, dtype=bool), batched)

    def batch_infos(self, infos: list[dict[str, Any]]) -> dict[str, Any]:
        """The slots' infos as gymnasium's vector infos (``VectorEnv._add_info``: an array per key and a mask
        ``_key``), each key every slot has with values of one plain type set in one go, the rest slot by slot."""
        out: dict[str, Any] = {}
        k = self.num_envs
        keys = list(infos[0])
        uniform = all(list(i) == keys for i in infos)
        if uniform:  # the usual case: the same keys in the same order, by column
            columns = zip(*(i.values() for i in infos), strict=True)
        else:
            columns = ([i.get(key, _MISSING) for i in infos] for key in keys)
        done = set()
        for key, values in zip(keys, columns, strict=True):
            kinds = set(map(type, values))
            if len(kinds) != 1:
                continue
            kind = kinds.pop()
            if kind is dict:
                out[key] = self.batch_infos(list(values))
            elif kind in (int, float, bool) or issubclass(kind, np.number):
                out[key] = np.array(values, dtype=kind)
            elif kind is str or values[0] is None:
                out[key] = np.empty(k, dtype=object)
                out[key][:] = values
            else:
                continue
            out[f"_{key}"] = np.ones(k, dtype=np.bool_)
            done.add(key)
        if uniform and len(done) == len(keys):
            return out
        for i, info in enumerate(infos):
            r = {key: value for key, value in info.items() if key not in done}
            if r:
                out = self._add_info(out, r, i)
        return out

    def step_slots(self, actions, next_seed: Callable[[int], int | None] | None = None
                   ) -> list[tuple[Any, float, bool, bool, dict, tuple[Any, dict] | None]]:
        """One step of every slot, as a list of (observation, reward, terminated, truncated, info, final)
        per slot; a slot whose episode ended is reset at once: its observation and info are then the next
        episode's first and ``final`` holds the ended episode's last (observation, info), else None.
        ``next_seed(i)``: the seed of slot i's next episode (default: drawn from the slot's generator)."""
        out = []
        for i, (o, r, te, tr, info) in enumerate(self.advance(actions)):
            final = None
            if te or tr:
                final = (o, info)
                o, info = self.envs[i].reset(seed=None if next_seed is None else next_seed(i))
            out.append((o, r, te, tr, info, final))
        return out

    def advance(self, actions) -> list[tuple[Any, float, bool, bool, dict]]:
        """One step of every slot without the autoreset: (observation, reward, terminated, truncated, info)
        per slot. A slot whose episode ended must be reset (``envs[i].reset``) before the next step."""
        self._check_open()
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(f"actions: expected shape {self.action_space.shape} (num_envs={self.num_envs}, "
                             f"action dims), got {actions.shape}")
        first = self.envs[0]  # all slots' controls at once: the slots share one action mapping
        controls = [None] * self.num_envs if first.control == Control.SUMO else first.controls_of(actions).tolist()
        for env, c in zip(self.envs, controls, strict=True):
            env.begin_step(None, traffic=False, controls=c)
        self.batch.drive_traffic()  # every slot's drivers layer in one pass
        self.batch.sim.step()
        frames = self.batch.finish_step()
        builder = self.envs[0]._obs  # every slot's observation in one pass (the slots share the road)
        grids, egos = builder.grids(frames, self.batch.scene), builder.ego_vectors(frames)
        return [env.finish_step(frame, grid, ego)
                for env, frame, grid, ego in zip(self.envs, frames, grids, egos, strict=True)]

    def stack_obs(self, obs) -> dict[str, np.ndarray]:
        """The slots' observations as one batched observation of ``observation_space``."""
        return {key: np.stack([o[key] for o in obs]) for key in self.single_observation_space.spaces}

    def close_extras(self, **kwargs: Any) -> None:
        self.batch.close()
