"""``densesumo/DenseMerge-v0``: merge out of an ending lane into dense SUMO traffic."""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from densesumo.config import EgoConfig, ObservationConfig, RewardConfig, ScenarioConfig, SumoConfig
from densesumo.experiments import HEATMAP_GAPS, HEATMAP_N, STOP_AND_GO
from densesumo.observation import EGO_HIGH, EGO_LOW, ObservationBuilder
from densesumo.reward import potential, step_reward
from densesumo.seeds import TRAIN_SEED_LIMIT
from densesumo.state import Control
from densesumo.world import World

_SCENARIO_FIELDS = {f.name for f in dataclasses.fields(ScenarioConfig)}
_ALIASES = {"gap_min": "gap_min_m"}


def scenario_from_kwargs(base: ScenarioConfig | None = None, **kwargs: Any) -> ScenarioConfig:
    """A :class:`ScenarioConfig` from keyword arguments (``gap_min`` is accepted for ``gap_min_m``)."""
    fields = {}
    for key, value in kwargs.items():
        name = _ALIASES.get(key, key)
        if name not in _SCENARIO_FIELDS:
            raise TypeError(f"unknown scenario argument {key!r}; known: {', '.join(sorted(_SCENARIO_FIELDS))}")
        fields[name] = tuple(value) if isinstance(value, list) else value
    return dataclasses.replace(base or ScenarioConfig(), **fields)


CURRICULA = (False, True, "authors", "fig4", "experiments")
FIG4_N = (min(HEATMAP_N), max(HEATMAP_N))
FIG4_GAP_M = (min(HEATMAP_GAPS), max(HEATMAP_GAPS))
"""The Fig. 4 heatmap's ranges of N and gap_min, sampled by ``curriculum="fig4"``."""
REPLAY_TIMES = 2
"""How often ``replay_failures`` replays a failed training episode at most (while it keeps failing)."""
REPLAY_SIZE = 64
"""Failed episodes an env keeps for replay; the oldest is dropped beyond this."""


class FailureReplay:
    """The training episodes an env failed, to play again (``replay_failures``): a replay of prioritised levels
    (Jiang et al., ICML 2021) in its simplest form, each failure's score 1, a success's 0. A seedless reset
    replays the oldest failure with probability p (its seed and its scenario: the same episode while the
    policy acts the same); a failure is replayed at most :data:`REPLAY_TIMES` times, and no more once won. Kept in
    memory only: a resumed training run starts with none waiting."""

    def __init__(self, times: int = REPLAY_TIMES, size: int = REPLAY_SIZE) -> None:
        self.times = times
        # (seed, scenario, replays left) of each failure waiting, and of the episode under way
        self._queue: deque[tuple[int, ScenarioConfig | None, int]] = deque(maxlen=size)
        self._current: tuple[int, ScenarioConfig | None, int] | None = None

    def __len__(self) -> int:
        return len(self._queue)

    def draw(self, rng: np.random.Generator, p: float) -> tuple[int, ScenarioConfig | None, int] | None:
        """At a seedless reset: the failure to play again — its seed, its scenario and the replays it has left
        after this one — or None for a fresh episode. Draws from ``rng`` only while a failure waits."""
        if self._queue and rng.random() < p:
            seed, scenario, left = self._queue.popleft()
            return seed, scenario, left - 1
        return None

    def start(self, seed: int, scenario: ScenarioConfig | None, left: int | None = None) -> None:
        """At every reset: the episode under way (``left``: a drawn failure's replays left; a fresh episode has
        :attr:`times`)."""
        self._current = (seed, scenario, self.times if left is None else left)

    def end(self, success: bool) -> None:
        """At the episode's end: a failure waits to be played again while it has replays left."""
        current, self._current = self._current, None
        if current is not None and not success and current[2] > 0:
            self._queue.append(current)


class DenseMergeEnv(gym.Env):
    """Merge from an ending lane into dense traffic (Saxena et al., ICRA 2020) with SUMO traffic.

    ## Description
    A straight road of ``lanes`` lanes along +x. The ego (red) starts in lane 0, which ends 1–36 m ahead of
    its front bumper (the *deadend*), among the front-most 11 cars of its lane in a dense platoon (about
    six target-lane cars start ahead of it). It must merge into lane 1 (the target lane) by negotiating a
    gap: the driver whose nearest leader the intruding ego is yields with probability p_c once it sees the
    ego reaching into its lane, always if the ego overlaps its footprint (docs/benchmark.md, "Background drivers",
    the authors' rules).
    SUMO drives the others (IDM; their random lane changes are the authors' gap-accepted ones); their
    lateral offsets and headings follow the authors' lateral PD on top of SUMO. The ego is a kinematic
    bicycle model synced into SUMO every 0.2 s. ``densesumo fingerprint`` measures that this traffic is as
    hard as the authors' (docs/benchmark.md, "Difficulty fingerprint").

    ## Action space
    - ``control="jerk"`` (default, the paper's): ``Box(-1, 1, (2,))``, mapped linearly onto jerk
      j ∈ [−4, 2] m/s³ (u=−1 → −4, u=1 → 2) and steering rate δ̇ ∈ [−0.4, 0.4] rad/s. Then
      a ← clip(a + j·dt, −4, 3.5), δ ← clip(δ + δ̇·dt, −0.6, 0.6).
    - ``control="direct"`` (the MPC baseline's): ``Box([−4, −0.6], [3.5, 0.6])``, acceleration (m/s²)
      and steering angle (rad) applied directly.
    - ``control="sumo"``: SUMO drives the ego itself (IDM + LC2013, the rule-based baseline); the
      action (``Box(-1, 1, (2,))``) is ignored.

    ## Observation space
    ``Dict(grid=Box(-2, 2, (4, 3, 101), float32), ego=Box(EGO_LOW, EGO_HIGH, (9,), float32))``

    | grid channel | meaning | unit / scale |
    |---|---|---|
    | 0 | occupancy (1 = a vehicle's body, the ego's own body, or not road: the deadend wall) | 0/1 |
    | 1 | relative speed of the vehicle in the cell, Δv / 5 m/s, clipped | [−1, 1] |
    | 2 | lateral displacement, signed Δy / lane width (left positive), not clipped | within [−1.7, 1.7] |
    | 3 | relative heading, wrapped to [−π, π], / π | [−1, 1] |

    Columns: left, current, right lane relative to the lane holding the ego's centre. Cells: 1 m each,
    index 50 is the ego's centre, index 0 is 50 m behind, 100 is 50 m ahead. Only channel 1 is clipped;
    the lateral displacement of a vehicle in an adjacent column is about ±1 (one lane width, plus the
    cars' lateral offsets), so every value lies within the grid space ``Box(-2, 2)``.

    | ego index | value | scale |
    |---|---|---|
    | 0 | distance from the front bumper to the end of lane 0 | / 50 m, clipped to [0, 1] |
    | 1 | centre in the target lane | 0/1 |
    | 2 | lateral offset from the target-lane centre, t | / lane width, clipped to [−3, 3] |
    | 3 | heading relative to the lane, φ | / π |
    | 4 | speed v | / 10 m/s, clipped to [0, 3] |
    | 5 | acceleration a | / 4 m/s² |
    | 6 | steering angle δ | / 0.6 rad |
    | 7 | last jerk | / 4 m/s³, clipped to [−1, 1] |
    | 8 | last steering rate | / 0.4 rad/s, clipped to [−1, 1] |

    ## Rewards
    Authors' potential form (default): r = Φ_t − Φ_{t−1} − 0.001·|j| − 0.01·|δ̇| − 2·I{v hit 0 while
    braking}, Φ = −2.5·|v − 5| − 10·|t| − |φ|·I{lane} + (I{lane} ? 1 + d : −(1 − d)) with t in m, φ in rad;
    ``reward_form="per_step"`` uses r = Φ_t − costs. A terminal step gives +100 (success) or −100
    (failure). Every term is in ``info["reward_terms"]``.

    ## Starting state
    N vehicles (the ego included) in round-robin slots with bumper gaps U[gap_min, 1.6·(4 + gap_min) − 4];
    speeds U[1, 2] m/s; the ego in one of the front-most 11 slots of lane 0; every vehicle's lateral offset
    U[−0.75, 0.75] m and heading U[−0.1, 0.1] rad (drawn again if the ego would start in a collision).
    Lane-0 cars ahead of the ego stay and queue at the lane end. Stop-and-go drivers start in their go
    phase (``stop_and_go_phase="random"``: anywhere in their cycle). The through lanes are refilled at their
    upstream end, so the target lane beside the ego never runs empty. The same seed gives the same scene
    for every driver mode: only p_c differs. The first observation is this scene at t = 0, before anyone
    has moved; everybody moves from the first step on (with the dense gaps, a car placed inside its IDM
    safe gap brakes at once — up to 9 m/s², and from ≤ 2 m/s to 0 in that first step).

    ## Episode end
    - terminated, failure: ``collision`` (3-circle distance ≤ 0 to any vehicle), ``deadend`` (front bumper
      past the end of lane 0 while the centre is in lane 0), ``offroad`` (centre more than 1.5 m beyond
      the outer lane centres);
    - terminated, success: ``end_rule="paper"`` (default, training): the centre in the target lane for 25
      consecutive steps (5 s), aligned too where ``success_offset_m`` / ``success_heading_rad`` are set;
      ``end_rule="strict"`` (evaluation): 25 consecutive steps aligned (|offset| ≤ 0.5 m, |heading| ≤ 10°)
      with the whole body in the target lane;
    - truncated: ``timeout`` — not in the target lane within 40 s (200 steps), or no success by 80 s.
    The last step's ``info`` has ``outcome``; every success rule, decided from this one run
    (``densesumo.episode``): ``strict_success`` (the headline), ``paper_success`` (25 steps with the centre in
    the target lane, no failure before), ``authors_success`` (the authors' scoring: merged and 10 more steps
    survived) and ``relaxed_success`` (the centre entered the target lane before any failure; rates drop
    episodes of ≤ 5 steps); ``is_success`` (the end rule's success), ``time_to_merge``, ``time_to_success``,
    ``time_to_paper_success``, ``time_to_strict_success`` (s), ``min_distance`` (m, the whole episode),
    ``min_distance_paper`` (up to the paper rule's success), ``min_distance_merge`` (up to the merge),
    ``max_abs_jerk``, ``max_abs_accel``, ``steps``, ``episode_seed``; and the courtesy figures
    ``max_yield_decel`` (m/s², the hardest braking of a driver yielding to the ego), ``hard_brake`` (it
    exceeded 4.5 m/s²) and ``n_yielders`` (drivers that yielded to the ego); for a collision
    ``collision_class`` and ``ego_at_fault`` (``densesumo.fault``), None otherwise.

    ## Snapshot
    ``env.unwrapped.snapshot()`` returns a read-only :class:`~densesumo.snapshot.Snapshot` of every vehicle:
    ``time_s``, ``step``, ``outcome``; ``ego`` (x, y, heading, speed, lane, lateral_offset from the target-lane
    centre, length, width); ``vehicles`` as arrays (id, x, y, heading, speed, lane, length, width,
    yielding, p_coop); ``road`` (lane_centers, lane_width, lane_end_x, target_lane, start_x, end_x). Tools,
    metrics, renders and exporters read this, never the world's internals.

    ## Arguments
    ``lanes`` (2/3), ``n_vehicles`` (1–100), ``drivers`` (cooperative/mixed/aggressive), ``stop_and_go``
    (fraction of stop-and-go drivers: 0.5 for E2), ``gap_min`` (m), ``control``, ``reward_form``,
    ``render_mode`` (None / "rgb_array"), ``curriculum`` (``True`` or ``"authors"``: resample N ~ U{10..N} and
    sparser gaps gap_min ~ U[2, 6.4] m each reset, the authors' training curriculum; ``"fig4"``: N ~ U{15..90},
    gap_min ~ U[0.5, 8] m and E1 or E2 (stop-and-go 0 or 0.5, even odds) each reset, the ranges of the Fig. 4
    heatmap, for one policy over all its cells; ``"experiments"``: the configured cell's N and gap_min, E1 or E2
    at even odds each reset, so that a policy meets both experiments' traffic), ``occupancy`` (``"fraction"``: the
    grid's occupancy the covered share of each cell, :class:`~densesumo.config.ObservationConfig`; the paper's
    ``"binary"`` by default),
    ``stall_on_stop_only`` (True: the stall penalty only on the step a moving ego stops, not on each step it holds
    a standstill on the brake; :class:`~densesumo.config.RewardConfig`; the authors' False by default),
    ``replay_failures`` (training: the probability that a seedless
    reset plays again a failed episode of this env, :class:`FailureReplay`; 0, the default, never), and every
    other :class:`~densesumo.config.ScenarioConfig` field by name. ``scenario=``, ``ego=``, ``reward=``,
    ``observation=``, ``sumo=`` take whole configs.

    ## Seeding
    ``reset(seed=s)`` plays episode ``s`` (SUMO's ``--seed`` and every Python draw derive from it), so the
    same seed and actions give the same episode bit for bit; ``reset()`` draws the next episode seed from
    the env's own generator.

    ## Version history
    - v0: initial release; calibrated to the authors' traffic (placement, leader selection, lane changer,
      lateral PD, go-phase start) and the three success rules.
    - v0, benchmark version 2 (``densesumo.BENCHMARK_VERSION``, 2026-12-15): the first observation is the
      scene at t = 0 (a reset needs no SUMO step); the traffic's first move is the ego's first step. Same
      distributions, other realizations of each seed; result folders of version 1 are not resumed. (The id
      stays v0: the vector env and the tools name it, and the version is recorded with every result.)
    - v0, benchmark version 3 (2026-12-16): SUMO's ballistic position update (the authors' point-mass
      kinematics: the dense start now kills as many episodes as theirs); ``end_rule="strict"`` runs an
      episode until the strict rule ends it, deciding the paper, authors' and relaxed rules from the same
      run (the evaluation's cells set it). Result folders of version 2 are not resumed.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(self, lanes: int = 3, n_vehicles: int = 60, drivers: str = "mixed",
                 stop_and_go: float = 0.0, gap_min: float = 0.5, control: str = "jerk",
                 render_mode: str | None = None, reward_form: str = "potential", *,
                 scenario: ScenarioConfig | None = None, ego: EgoConfig | None = None,
                 reward: RewardConfig | None = None, observation: ObservationConfig | None = None,
                 sumo: SumoConfig | None = None, curriculum: bool = False, shield: bool = False,
                 shield_penalty: float | None = None, courtesy_cost: float | None = None,
                 collision_penalty: float | None = None, replay_failures: float = 0.0,
                 shield_overrides: bool = True, occupancy: str | None = None,
                 stall_on_stop_only: bool | None = None, world: World | None = None,
                 **scenario_kwargs: Any) -> None:
        control = Control.parse(control)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: must be None or 'rgb_array'")
        if scenario is None:
            scenario = scenario_from_kwargs(lanes=lanes, n_vehicles=n_vehicles, drivers=drivers,
                                            stop_and_go=stop_and_go, gap_min_m=gap_min, **scenario_kwargs)
        elif scenario_kwargs:
            scenario = scenario_from_kwargs(scenario, **scenario_kwargs)
        self.scenario = scenario
        self.ego_cfg = ego or EgoConfig()
        self.reward_cfg = reward or RewardConfig(form=reward_form)
        extra = {k: v for k, v in (("shield_penalty", shield_penalty), ("courtesy_cost", courtesy_cost),
                                   ("collision_penalty", collision_penalty),
                                   ("stall_on_stop_only", stall_on_stop_only)) if v is not None}
        if extra:
            self.reward_cfg = dataclasses.replace(self.reward_cfg, **extra)
        if shield and control == Control.SUMO:
            raise ValueError("shield=True needs an ego the env controls (control='jerk' or 'direct')")
        if not shield_overrides and not shield:
            raise ValueError("shield_overrides=False (the shield judges, the policy acts) needs shield=True")
        self.shield = bool(shield)
        self.shield_overrides = bool(shield_overrides)
        """With ``shield``: the shield's action replaces the policy's where it intervenes (True), or only judges it
        — the policy's action is played and the step costs ``shield_penalty`` all the same (False)."""
        self._shield_filter = None
        self.obs_cfg = observation or ObservationConfig()
        if occupancy is not None:
            self.obs_cfg = dataclasses.replace(self.obs_cfg, occupancy=occupancy)
        self.sumo_cfg = sumo or SumoConfig()
        self.control = control
        if curriculum not in CURRICULA:
            raise ValueError(f"curriculum={curriculum!r}: one of False, True (= 'authors'), 'authors', 'fig4', "
                             "'experiments'")
        self.curriculum = "authors" if curriculum is True else (curriculum or False)
        if not (isinstance(replay_failures, (int, float)) and 0.0 <= replay_failures < 1.0):
            raise ValueError(f"replay_failures={replay_failures!r}: a probability in [0, 1)")
        self.replay_failures = float(replay_failures)
        self._replay: FailureReplay | None = FailureReplay() if replay_failures else None
        self.render_mode = render_mode
        self._world: World | None = world
        """Made lazily in the process that steps it; given: a scenario slot of a ``DenseMergeVecEnv``."""
        self._intervened = False
        from densesumo.net import load_geometry

        self.road = load_geometry(scenario.lanes, self.sumo_cfg.net_dir)
        self._obs = ObservationBuilder(self.road, scenario, self.ego_cfg, self.obs_cfg)
        self.observation_space = spaces.Dict({
            "grid": spaces.Box(-2.0, 2.0, self._obs.grid_shape, dtype=np.float32),
            "ego": spaces.Box(EGO_LOW, EGO_HIGH, dtype=np.float32),
        })
        if control == Control.DIRECT:
            e = self.ego_cfg
            self.action_space = spaces.Box(np.array([e.accel_mps2[0], e.steer_rad[0]], dtype=np.float32),
                                           np.array([e.accel_mps2[1], e.steer_rad[1]], dtype=np.float32))
        else:
            self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        j, r = self.ego_cfg.jerk_mps3, self.ego_cfg.steer_rate_radps
        self._act_mid = np.array([(j[0] + j[1]) / 2, (r[0] + r[1]) / 2])
        self._act_half = np.array([(j[1] - j[0]) / 2, (r[1] - r[0]) / 2])
        self._act_mid_half = (tuple(self._act_mid.tolist()), tuple(self._act_half.tolist()))
        self._frame = None
        self._phi = 0.0
        self.episode_seed: int | None = None

    # --- the world is made lazily, inside the process that steps it (libsumo: one per process)
    @property
    def world(self) -> World:
        if self._world is None:
            self._world = World(self.scenario, self.ego_cfg, self.sumo_cfg,
                                ego_mode="sumo" if self.control == Control.SUMO else "external")
        return self._world

    @property
    def state(self):
        """The current :class:`~densesumo.world.Frame` (for model-based policies and rendering)."""
        return self._frame

    def snapshot(self):
        """Every vehicle now (:class:`~densesumo.snapshot.Snapshot`): the read-only public picture of the
        world that tools, metrics and exporters use. See ``densesumo.snapshot`` for the fields."""
        if self._frame is None:
            raise RuntimeError("call reset() before snapshot()")
        return self.world.snapshot()

    def driver_models(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        """The true IDM parameters, current desired speed, p_c and λ_p of the vehicles with registry
        indices ``idx`` (``state.idx``). Privileged, like the snapshot's ``p_coop``: for bounds
        (``sgan-mpc:perfect``), tools and tests — not an input a benchmarked policy may use."""
        return self.world.driver_models(np.asarray(idx, dtype=np.int64))

    def action_to_controls(self, action: np.ndarray) -> tuple[float, float]:
        """Physical controls of an action: (jerk, steering rate) or (accel, steering angle).

        The action must be a finite float array of the action space's shape (2,): an int, bool or complex
        array, a (2, 1) array or a NaN is refused with a ``ValueError`` rather than silently reinterpreted.
        """
        a = np.asarray(action)
        if a.dtype.kind != "f" or a.shape != self.action_space.shape:
            raise ValueError(f"action {action!r}: expected a float array of shape {self.action_space.shape}, "
                             f"got dtype {a.dtype} and shape {a.shape}")
        first, second = a.tolist()  # (exact doubles: the same arithmetic as _mapped's, in Python floats)
        if not (math.isfinite(first) and math.isfinite(second)):
            raise ValueError(f"action {action!r} is not finite")
        if self.control == Control.DIRECT:
            return first, second
        (m0, m1), (h0, h1) = self._act_mid_half
        return m0 + h0 * min(max(first, -1.0), 1.0), m1 + h1 * min(max(second, -1.0), 1.0)

    def _mapped(self, a: np.ndarray) -> np.ndarray:
        """The physical controls of finite float64 actions (the last axis: an action's two values)."""
        return a if self.control == Control.DIRECT else self._act_mid + self._act_half * np.clip(a, -1.0, 1.0)

    def controls_of(self, actions: np.ndarray) -> np.ndarray:
        """:meth:`action_to_controls` of a batch of actions (shape (K, 2)), in one go: the same numbers
        (elementwise float64 arithmetic), the same refusals."""
        a = np.asarray(actions)
        if a.dtype.kind != "f" or a.ndim != 2 or a.shape[1:] != self.action_space.shape:
            raise ValueError(f"actions: expected a float array of shape (K, {self.action_space.shape[0]}), "
                             f"got dtype {a.dtype} and shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"actions are not finite: {a[~np.isfinite(a).all(axis=1)]!r}")
        return self._mapped(a.astype(np.float64))

    def _shielded(self, controls: tuple[float, float]) -> tuple[tuple[float, float], bool]:
        """The env's own shield (``shield=True``, for training with the shield in the loop)."""
        from densesumo.safety import ShieldFilter

        if self._shield_filter is None:
            self._shield_filter = ShieldFilter.for_env(self)
        out, changed = self._shield_filter(self._frame, np.array(controls), self.control)
        return (float(out[0]), float(out[1])), changed

    def controls_to_action(self, controls) -> np.ndarray:
        """The action that :meth:`action_to_controls` maps onto these physical controls (its inverse)."""
        c = np.asarray(controls, dtype=np.float64)
        if self.control == Control.DIRECT:
            return c.astype(np.float32)
        return np.clip((c - self._act_mid) / self._act_half, -1.0, 1.0).astype(np.float32)

    def _curriculum_scenario(self) -> ScenarioConfig:
        """This reset's scenario under the curriculum (``authors``: N ~ U{10..N}, gap_min ~ U[2, 6.4] m;
        ``fig4``: N ~ U{15..90}, gap_min ~ U[0.5, 8] m, stop-and-go 0 or 0.5; ``experiments``: stop-and-go 0 or
        0.5 only)."""
        rng = self.np_random
        if self.curriculum == "authors":
            n_max = self.scenario.n_vehicles
            n = int(rng.integers(min(10, n_max), n_max + 1))
            return self.scenario.replace(n_vehicles=n, gap_min_m=float(rng.uniform(2.0, 6.4)))
        scenario = self.scenario  # "experiments": the configured cell
        if self.curriculum == "fig4":
            n = int(rng.integers(FIG4_N[0], FIG4_N[1] + 1))
            scenario = scenario.replace(n_vehicles=n, gap_min_m=float(rng.uniform(*FIG4_GAP_M)))
        experiment = "E2" if rng.integers(0, 2) else "E1"  # (drawn last: fig4's draws in their order)
        return scenario.replace(stop_and_go=STOP_AND_GO[experiment])

    def _potential(self, frame) -> float:
        ego, road = frame.ego, self.road
        in_lane = frame.ego_lane == road.target_lane
        x_front = ego.x + 0.5 * self.scenario.vehicle_length_m * math.cos(ego.psi)
        d = min(max((road.deadend_x - x_front) / self.obs_cfg.deadend_scale_m, 0.0), 1.0)
        t = ego.y - road.target_y
        phi = float((ego.psi + math.pi) % (2 * math.pi) - math.pi)
        return potential(ego.v, t, phi, in_lane, d, self.reward_cfg)

    def step(self, action):
        self._check_own_world()
        self.begin_step(action)
        self.world.sim_step()
        return self.finish_step()

    def _check_own_world(self) -> None:
        if self._world is not None and self._world.shared:
            raise RuntimeError("this env is a slot of a DenseMergeVecEnv: the vector env steps it")

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode (``seed``: the episode's seed; none: drawn from the env's own generator). The
        first observation is the scene as placed, at t = 0 (no SUMO step: ``World.reset``), so a slot of a
        ``DenseMergeVecEnv`` is reset between two of its steps."""
        super().reset(seed=seed)
        replayed, left = None, None  # left: a replayed failure's replays after this one
        if self._replay is not None and seed is None and not options:
            replayed = self._replay.draw(self.np_random, self.replay_failures)
        if replayed is not None:
            seed, episode_scenario, left = replayed
        else:
            if seed is None:
                seed = int(self.np_random.integers(0, TRAIN_SEED_LIMIT))
            episode_scenario = None
            if options and "scenario" in options:
                episode_scenario = scenario_from_kwargs(self.scenario, **options["scenario"])
            elif self.curriculum:
                episode_scenario = self._curriculum_scenario()
        self.episode_seed = int(seed)
        if self._replay is not None:
            self._replay.start(self.episode_seed, episode_scenario, left)
        # every reset names its scenario, so a one-off options['scenario'] does not stick
        frame = self.world.reset(self.episode_seed, episode_scenario or self.scenario)
        if self._shield_filter is not None:
            self._shield_filter.reset()
        self._frame = frame
        self._phi = self._potential(frame)
        info = {"episode_seed": self.episode_seed, "outcome": None,
                "n_vehicles": self.world.cfg.n_vehicles, "gap_min_m": self.world.cfg.gap_min_m}
        if self._replay is not None:
            info["replayed"] = replayed is not None
        return self._obs(frame), info

    # --- the phases around SUMO's step (``DenseMergeVecEnv`` steps one SUMO for all its slots) -----
    def begin_step(self, action, traffic: bool = True, controls: np.ndarray | None = None) -> None:
        """:meth:`step` up to SUMO's step. ``traffic=False``: the ego's move only; the drivers layer is then
        driven by the vector env's BatchWorld for all its slots at once. ``controls``: the action's controls,
        already mapped (:meth:`controls_of`, for all slots at once)."""
        if self._frame is None:
            raise RuntimeError("call reset() before step()")
        self._intervened = False
        begin = self.world.begin_step if traffic else self.world.move_ego
        if self.control == Control.SUMO:
            begin(mode=Control.SUMO)
        else:
            if controls is None:
                controls = self.action_to_controls(action)
            if self.shield:
                shielded, self._intervened = self._shielded(controls)
                if self.shield_overrides:
                    controls = shielded
            begin(controls, self.control)

    def finish_step(self, frame=None, grid: np.ndarray | None = None, ego_vector: np.ndarray | None = None):
        """:meth:`step` after SUMO's step. The vector env passes each slot's ``frame`` (``World.finish_step``),
        ``grid`` and ``ego_vector`` (``ObservationBuilder.grids`` / ``ego_vectors`` of all its slots at once)."""
        if frame is None:
            frame = self.world.finish_step()
        intervened = self._intervened
        was_moving = self._frame.ego.v > 0.0
        self._frame = frame
        phi = self._potential(frame)
        ego = frame.ego
        reward, terms = step_reward(phi, self._phi, ego.jerk, ego.steer_rate, ego.stalled, frame.outcome,
                                    self.reward_cfg, shield_intervened=intervened,
                                    excess_yield_decel=self.world.courtesy.step_excess_mps2, was_moving=was_moving)
        self._phi = phi
        tracker = self.world.tracker
        info: dict[str, Any] = {"reward_terms": terms, "outcome": frame.outcome}
        if self.shield:
            info["shield_intervened"] = intervened
        if frame.outcome is not None:
            info.update(tracker.summary())
            info.update(self.world.courtesy.summary())
            info["episode_seed"] = self.episode_seed
            if self._replay is not None:
                self._replay.end(bool(info.get("is_success")))
        if grid is None:
            obs = self._obs(frame)
        else:
            obs = {"grid": grid, "ego": self._obs.ego_vector(frame) if ego_vector is None else ego_vector}
        return obs, float(reward), tracker.terminated, tracker.truncated, info

    def render(self):
        if self.render_mode != "rgb_array" or self._frame is None:
            return None
        from densesumo.render import render_frame

        return render_frame(self.snapshot())

    def close(self) -> None:
        if self._world is not None:
            self._world.close()
            self._world = None
