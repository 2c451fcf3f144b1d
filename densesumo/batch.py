"""K merge scenarios in one SUMO simulation (issue 10): the batch-first core.

:class:`BatchWorld` runs K independent scenario slots on the copies of a ``--copies`` net
(``tools/make_net.py``; copy k lies 200 m beside copy k − 1, connected to none), one
:class:`~densesumo.world.World` per slot sharing one :class:`~densesumo.sim.SumoSim`, and a single
``simulationStep`` per step for all of them. A slot that ends is reset between two steps (a reset places
the scene and needs no SUMO step); its episode is the single env's episode of the same seed, bit for bit,
whatever the other slots do and whenever they reset (``tests/test_batch.py``): SUMO draws no random
numbers with these vTypes (``docs/performance.md``), every Python draw comes from the slot's own episode
streams, the copies cannot see each other, and every position is moved into the copy's own frame exactly
(offsets are whole metres).

Each step, every phase that works on vehicles runs once for all slots, in one numpy pass over all their
vehicles: the read (``traffic.read_scene``: every slot's frame arrays end to end, a
:class:`~densesumo.state.Scene` kept here as :attr:`BatchWorld.scene` with the frames it was split into),
the minimum distance (``world.min_distances``), in the vector env the grid and the ego vector
(``ObservationBuilder.grids`` / ``ego_vectors``), and the next step's drivers layer (``traffic.step_slots``),
which all reuse that scene rather than join the frames again. What is still per slot is scalar: the ego's
move and sync, the episode tracker, the reward and info (``python tools/bench_env.py --n 60 --floor 1 16
--vector 1 4 16 --phases 16``; README, Measured).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from densesumo.config import EgoConfig, ScenarioConfig, SumoConfig
from densesumo.net import SumoNames, load_copies, net_path
from densesumo.sim import SumoSim, vtypes_xml
from densesumo.state import Control, Frame, Scene
from densesumo.traffic import read_scene, step_slots
from densesumo.world import World, min_distances

NET_COPIES = 16
"""Copies in the committed ``merge_<L>lane_x16.net.xml`` nets: the most slots one BatchWorld runs."""


class BatchWorld:
    """K scenario slots in one SUMO. Not thread-safe; one per process (libsumo)."""

    def __init__(self, k: int, scenario: ScenarioConfig | None = None, ego: EgoConfig | None = None,
                 sumo: SumoConfig | None = None, ego_mode: str = "external") -> None:
        if not (isinstance(k, int | np.integer) and 1 <= k <= NET_COPIES):
            raise ValueError(f"k={k!r}: from 1 to {NET_COPIES} scenarios per SUMO (the copies of the net)")
        self.cfg = scenario or ScenarioConfig()
        self.model = self.cfg.world_model
        """Fixed with this simulation (every slot's ``World.model``)."""
        self.ego_cfg = ego or EgoConfig()
        self.sumo_cfg = sumo or SumoConfig()
        copies = load_copies(self.model.lanes, NET_COPIES, self.sumo_cfg.net_dir)[:k]
        self.sim = SumoSim(vtypes_xml(self.model, self.ego_cfg, sumo_ego=ego_mode == "sumo"))
        self.sim.start(str(net_path(self.model.lanes, self.sumo_cfg.net_dir, NET_COPIES)), 0, self.model.dt_s,
                       self.sumo_cfg.extra_args)
        self.slots: list[World] = []
        for c in copies:
            names = SumoNames(c, prefix=f"s{c.index}e0.")
            if c.index:
                self.sim.add_routes(names)
            self.slots.append(World(self.cfg, self.ego_cfg, self.sumo_cfg, ego_mode, shared_sim=self.sim,
                                    names=names))
        streams = np.zeros((len(self.slots), *self.slots[0].traffic._streams_of[0].shape[1:]), dtype=np.uint64)
        for i, w in enumerate(self.slots):  # the slots' run-time streams as rows of one array: drawn all at once
            w.traffic._streams_of = (streams, i)
        self.scene: Scene | None = None
        """The last read of every slot's vehicles, with the frames it made (``state.Scene``)."""

    @property
    def k(self) -> int:
        return len(self.slots)

    def reset(self, i: int, seed: int, scenario: ScenarioConfig | None = None) -> Frame:
        """Start episode ``seed`` in slot ``i`` (no SUMO step: the others are not disturbed)."""
        return self.slots[i].reset(int(seed), scenario)

    def step(self, controls: np.ndarray | Sequence, mode: Control | str = Control.JERK) -> list[Frame]:
        """One SUMO step for every slot, each with its ``controls[i]``; returns every slot's frame."""
        if len(controls) != self.k:
            raise ValueError(f"controls: {len(controls)} rows for {self.k} slots")
        for w, c in zip(self.slots, controls, strict=True):
            w.move_ego(c, mode)
        self.drive_traffic()
        self.sim.step()
        return self.finish_step()

    def finish_step(self) -> list[Frame]:
        """After SUMO's step: one read of every slot's vehicles (``traffic.read_scene``), then each slot's
        frame and outcome."""
        for w in self.slots:
            w.read_ego()
        slots = self.slots
        scene = read_scene([w.traffic for w in slots], [w.ego for w in slots])
        observed = scene.parts()
        dists = min_distances([w.ego for w in slots], [o[1:4] for o in observed], self.model, scene=scene)
        scene.frames = [w.finish_step(o, d) for w, o, d in zip(slots, observed, dists, strict=True)]
        self.scene = scene
        return list(scene.frames)  # the caller's list: the scene keeps its own

    def drive_traffic(self) -> None:
        """Every slot's drivers layer in one batched pass (``traffic.step_slots``), then the egos' syncs:
        what follows the egos' moves (``World.move_ego``) and precedes SUMO's step."""
        slots = self.slots
        step_slots([w.traffic for w in slots], [w.frame for w in slots], [w.ego for w in slots],
                   [w.step_count for w in slots], self.model.dt_s, scene=self.scene)
        for w in slots:
            w.sync_ego()

    def close(self) -> None:
        self.sim.close()
