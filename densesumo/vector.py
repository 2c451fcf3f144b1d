"""``densesumo/DenseMergeVec-v0``: K merge scenarios in one process and one SUMO, as a gymnasium vector env.

Each of the K slots is a :class:`~densesumo.env.DenseMergeEnv` on one road copy of a
:class:`~densesumo.batch.BatchWorld`: the same observation and action spaces, rewards and infos as the
single env, and slot i seeded ``seed + i`` plays exactly the episodes ``DenseMergeEnv`` seeded
``seed + i`` plays (``tests/test_batch.py``). One ``simulationStep`` advances all slots.

Autoreset is gymnasium's ``NEXT_STEP`` mode: the step after a slot's episode ended starts its next
episode (the action given for that slot is ignored, its reward is 0, ``terminated`` and ``truncated``
false) — a reset needs a SUMO step of its own, which the next step provides for every slot at once.

Not yet: the drivers layer and the observation run per slot (not batched over K), so this is not faster
than K single envs (``densesumo.batch``); stable-baselines3's vector env resets in the same step, which a
reset that needs a SUMO step cannot do without a stray transition — the SB3 adapter is issue 10's next step.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array

from densesumo.batch import BatchWorld
from densesumo.env import DenseMergeEnv
from densesumo.state import Control


class DenseMergeVecEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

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
        self._needs_reset = np.ones(num_envs, dtype=bool)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        seeds = [None if seed is None else seed + i for i in range(self.num_envs)] if not isinstance(seed, list) \
            else seed
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed: {len(seeds)} seeds for {self.num_envs} envs")
        for env, s in zip(self.envs, seeds, strict=True):
            env.begin_reset(seed=s, options=options)
        self.batch.sim.step()
        infos: dict[str, Any] = {}
        obs = []
        for i, env in enumerate(self.envs):
            o, info = env.finish_reset()
            obs.append(o)
            infos = self._add_info(infos, info, i)
        self._needs_reset[:] = False
        return self._stack(obs), infos

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.float32)
        resetting = self._needs_reset.copy()
        for i, env in enumerate(self.envs):
            if resetting[i]:
                env.begin_reset()
            else:
                env.begin_step(actions[i])
        self.batch.sim.step()
        obs, infos = [], {}
        rewards = np.zeros(self.num_envs)
        terms = np.zeros(self.num_envs, dtype=bool)
        truncs = np.zeros(self.num_envs, dtype=bool)
        for i, env in enumerate(self.envs):
            if resetting[i]:
                o, info = env.finish_reset()
            else:
                o, rewards[i], terms[i], truncs[i], info = env.finish_step()
            obs.append(o)
            infos = self._add_info(infos, info, i)
        self._needs_reset = terms | truncs
        return self._stack(obs), rewards, terms, truncs, infos

    def _stack(self, obs: list) -> Any:
        out = create_empty_array(self.single_observation_space, self.num_envs)
        return concatenate(self.single_observation_space, obs, out)

    def close_extras(self, **kwargs: Any) -> None:
        self.batch.close()
