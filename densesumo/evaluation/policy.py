"""One policy interface for evaluation, rendering and the demo (issue 5 §4).

A policy has a ``name``, the env ``control`` mode it needs (``jerk``, ``direct`` or ``sumo``), a
``reset(seed)`` and an ``act(obs, env)`` that returns the env action; ``env`` is the unwrapped
:class:`~densesumo.env.DenseMergeEnv`, whose ``state`` (the current :class:`~densesumo.world.Frame`) and
``road`` a model-based policy may read. A policy that is ``shared`` serves every slot of the batched runner alone,
through ``act_batch(obs, envs)`` (one action per slot) and, if it keeps each slot's past, ``reset_slot(slot, seed)``;
any other gets one instance per slot. :func:`make_policy` builds one from a spec string:

- ``ppo:PATH`` — a trained stable-baselines3 PPO model (.zip), deterministic (the Beta mean);
- ``ppo-mode:PATH`` — the same policy acting on the Beta mode (α − 1)/(α + β − 2), as the authors' evaluation
  did (their ``deterministic=True``), where the benchmark takes the mean;
- ``ppo-ensemble:PATH+PATH[+…]`` — several trained Beta policies acting as one: the mean of their deterministic
  actions (each the Beta mean, averaged in float64), e.g. a recipe's three seeds;
- ``sb3:PATH`` — any stable-baselines3 PPO model.zip made elsewhere (SB3's ``PPO.load`` and
  ``predict(deterministic=True)``); loading it unpickles the objects in the zip's ``data`` entry, which can run
  code, so it is refused unless the command was given ``--trust-model-files`` (docs/training.md, "What a model
  file may contain");
- ``mpc:S,CF,CM`` — MPC(s, c_f, c_m), e.g. ``mpc:3,0.5,2``;
- ``mpc-paper:S,CF,CM`` — the same MPC as the authors' baseline planned it (their point-mass ego, the
  deadend left out of the collision check);
- ``rule`` — IDM + MOBIL-like gap acceptance and a gradual lane change (``densesumo.baselines.rule``);
- ``rule:sumo`` — SUMO drives the ego (IDM + LC2013; its lane change is instantaneous, so the drivers'
  cooperation never sees it: kept for comparison with the first version);
- ``probe`` — the rule ego with random probing into the target lane (seeded; for recording datasets);
- ``random`` — uniform random actions (seeded);
- ``brake`` — full braking from the first step, no steering: the dense-start ceiling's ego (``densesumo.ceiling``),
  which never merges; its figures are the traffic's own (a collision it has is one no braking avoids, a
  yielder's hard brake one that only the ego's standing in the start pose causes);
- ``scripted`` — the scripted gap seeker;
- ``sgan-mpc`` — the Monte-Carlo MPC over the learned, cooperation-aware predictor (the shipped
  ``models/predictor/predictor.pt``; ``sgan-mpc:PATH`` for another), and its bounds ``sgan-mpc:cv``
  (constant-velocity predictions) and ``sgan-mpc:perfect`` (the drivers' true models, privileged);
- ``shield:SPEC`` — any of these (jerk or direct control) behind the safety shield (``densesumo.safety``);
  ``shield@D:SPEC`` assumes leaders may brake at D m/s² instead of docs/benchmark.md, "Safety shield and fault
  attribution"'s 2.5 (``shield@9:…``: the IDM's
  emergency deceleration, what a dense-start leader does); ``shield-ahead:SPEC`` watches only the cars ahead
  of the ego's centre, at their worst-case speeds along the road (``ShieldConfig.ahead_only``): it keeps the
  ego off every lane's leaders and out of the dead end, and never freezes it for a car behind.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from densesumo.errors import UserError
from densesumo.paths import locate, shipped

DEFAULT_PREDICTOR = shipped("models/predictor/predictor.pt")
TRUST_MODEL_FILES = "DENSESUMO_TRUST_MODEL_FILES"
"""Set to 1 by ``--trust-model-files`` (and inherited by the command's workers): ``sb3:PATH`` may unpickle."""


class Policy(Protocol):
    name: str
    control: str
    occupancy: str
    """The grid the policy reads (``ObservationConfig.occupancy``); optional, :func:`occupancy` reads it."""

    def reset(self, seed: int) -> None: ...

    def act(self, obs: dict[str, np.ndarray], env: Any) -> np.ndarray: ...


class PPOPolicy:
    """A trained Beta policy, deterministic (the Beta mean), from its weights alone (``densesumo.actor``: the
    model file's ``policy.pth`` read with ``weights_only=True``, so nothing in the file can run). One object
    serves every slot of a batched runner: :meth:`act_batch` computes all slots' actions in one forward pass,
    each equal to the action of that observation alone, and a policy with memory (several frames, an LSTM) keeps
    each slot's past in its :class:`~densesumo.actor.ActorSession`, cleared by :meth:`reset_slot`."""

    control = "jerk"
    shared = True
    """One instance acts for every slot (its per-episode state, if any, is kept per slot)."""

    def __init__(self, path: str | Path, action: str = "mean") -> None:
        from densesumo.actor import ActorSession, ModelFileError, load_actor

        spec = Path(path)
        path = _model_path(spec)
        try:
            self.actor = load_actor(path, action)
        except ModelFileError as exc:
            raise UserError(f"PPO model {exc}; is it a densesumo PPO model.zip?") from None
        self.name = f"ppo:{spec}" if action == "mean" else f"ppo-{action}:{spec}"
        self.session = None if self.actor.stateless else ActorSession(self.actor)
        self.occupancy = self.actor.occupancy

    def reset(self, seed: int) -> None:
        """A new episode of the single-env runner (slot 0)."""
        self.reset_slot(0, seed)

    def reset_slot(self, slot: int, seed: int) -> None:
        """Slot ``slot`` of a batched runner begins an episode: its past is gone."""
        if self.session is not None:
            self.session.start(slot)

    def act(self, obs, env) -> np.ndarray:
        return self.act_batch({k: np.asarray(v)[None] for k, v in obs.items()}, [env])[0]

    def act_batch(self, obs: dict[str, np.ndarray], envs) -> np.ndarray:
        """The actions of slots 0 … B−1 (B: the observations' leading axis)."""
        return self.actor.act(obs) if self.session is None else self.session.act(obs)


class PPOEnsemblePolicy:
    """Several trained Beta policies acting as one: each step the mean of their deterministic actions (every
    member's action computed as :class:`PPOPolicy` computes it, the mean in float64, rounded to float32), so a
    batch still acts as its rows would alone. A member with memory keeps its own past per slot."""

    control = "jerk"
    shared = True

    def __init__(self, paths: list[str]) -> None:
        if len(paths) < 2 or any(not p for p in paths):
            raise UserError(f"ppo-ensemble:{'+'.join(paths)}: expected two or more model paths joined by '+', "
                            "e.g. ppo-ensemble:models/paper-e1/model.zip+runs/v3-e1-s1/model.zip")
        if len(set(paths)) < len(paths):
            raise UserError(f"ppo-ensemble:{'+'.join(paths)}: a model is named twice")
        self.members = [PPOPolicy(p) for p in paths]
        self.name = "ppo-ensemble:" + "+".join(paths)
        grids = {m.occupancy for m in self.members}
        if len(grids) > 1:
            raise UserError(f"{self.name}: its members read different grids (occupancy "
                            f"{', '.join(m.occupancy for m in self.members)}); an ensemble's members share one env")
        (self.occupancy,) = grids

    reset = PPOPolicy.reset  # slot 0; act: one observation as a batch of one
    act = PPOPolicy.act

    def reset_slot(self, slot: int, seed: int) -> None:
        for m in self.members:
            m.reset_slot(slot, seed)

    def act_batch(self, obs: dict[str, np.ndarray], envs) -> np.ndarray:
        actions = np.stack([m.act_batch(obs, envs) for m in self.members]).astype(np.float64)
        return actions.mean(axis=0).astype(np.float32)


def _model_path(path: str | Path) -> Path:
    path = locate(path)  # a shipped model named as in the repository, from any working directory
    if not path.is_file():
        raise UserError(f"PPO model {path} not found: give the path of a model.zip, e.g. models/paper-e1/model.zip")
    return path


class SB3Policy:
    """A stable-baselines3 PPO model from elsewhere, through SB3 itself (``PPO.load``, deterministic
    ``predict``): its file is trusted, as SB3 unpickles what its ``data`` entry holds."""

    control = "jerk"

    def __init__(self, path: str | Path) -> None:
        if os.environ.get(TRUST_MODEL_FILES) != "1":
            raise UserError(f"policy sb3:{path} unpickles the objects in a stable-baselines3 model file, which can "
                            f"run code: pass --trust-model-files if you trust the file, or use ppo:{path} for a "
                            f"densesumo PPO model (weights only)")
        from stable_baselines3 import PPO

        try:
            self.model = PPO.load(_model_path(path), device="cpu")
        except UserError:
            raise
        except Exception as exc:  # whatever the file held
            raise UserError(f"sb3:{path}: stable-baselines3 could not load it ({type(exc).__name__}: {exc})") from None
        from densesumo.actor import occupancy_of

        self.name = f"sb3:{path}"
        self.occupancy = occupancy_of(self.model.policy.state_dict())

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs, env) -> np.ndarray:
        return self.model.predict(obs, deterministic=True)[0]


class MPCPolicy:
    control = "direct"

    def __init__(self, spec: str, road=None) -> None:
        from densesumo.baselines.mpc import parse_variant

        self.s, self.cf, self.cm = parse_variant(spec)
        self.paper = spec.startswith("mpc-paper:")
        self.name = f"{'mpc-paper' if self.paper else 'mpc'}:{self.s},{self.cf:g},{self.cm}"
        self._ctrl = None

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs, env) -> np.ndarray:
        if self._ctrl is None or self._ctrl.road is not env.road:
            from densesumo.baselines.mpc import MPCController, PaperMPCController

            cls = PaperMPCController if self.paper else MPCController
            self._ctrl = cls(env.road, self.s, self.cf, self.cm, env.scenario.vehicle_length_m,
                             env.scenario.vehicle_width_m, env.ego_cfg, env.scenario.dt_s)
        return np.array(self._ctrl.act(env.state), dtype=np.float32)


class RulePolicy:
    """IDM + MOBIL-like gap acceptance, with a gradual lane change the drivers can see."""

    control = "direct"
    name = "rule"

    def __init__(self) -> None:
        from densesumo.baselines.rule import IDM, RuleEgo

        self._ego = RuleEgo(IDM())

    def reset(self, seed: int) -> None:
        self._ego.reset()

    def act(self, obs, env) -> np.ndarray:
        return self._ego.act(env.snapshot())


class ProbePolicy(RulePolicy):
    """The rule ego probing at random depths into the target lane (``densesumo.baselines.rule.ProbingEgo``)."""

    name = "probe"

    def __init__(self) -> None:
        from densesumo.baselines.rule import IDM, ProbingEgo

        self._ego = ProbingEgo(IDM())

    def reset(self, seed: int) -> None:
        self._ego.reset(seed)


class SumoRulePolicy:
    """IDM + LC2013 for the ego, i.e. SUMO drives it (the env ignores the action)."""

    control = "sumo"
    name = "rule:sumo"

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs, env) -> np.ndarray:
        return np.zeros(2, dtype=np.float32)


class RandomPolicy:
    control = "jerk"
    name = "random"

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, obs, env) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, 2).astype(np.float32)


class BrakePolicy:
    """Full jerk-limited braking, no steering, every step (the dense-start ceiling's action)."""

    control = "jerk"
    name = "brake"

    def __init__(self) -> None:
        from densesumo.ceiling import brake_action

        self._action = brake_action

    def reset(self, seed: int) -> None:
        pass

    def act(self, obs, env) -> np.ndarray:
        return self._action(env)


class ScriptedPolicy:
    control = "direct"
    name = "scripted"

    def __init__(self) -> None:
        self._g = None

    def reset(self, seed: int) -> None:
        if self._g is not None:
            self._g.reset()

    def act(self, obs, env) -> np.ndarray:
        if self._g is None:
            from densesumo.baselines.scripted import GapSeeker

            self._g = GapSeeker(env.road)
        return np.array(self._g.act(env.state), dtype=np.float32)


class SganMPCPolicy:
    """SGAN+MPC (``densesumo.baselines.sgan_mpc``) with the learned predictor, or a bound."""

    control = "jerk"

    def __init__(self, spec: str) -> None:
        arg = spec.split(":", 1)[1] if ":" in spec else ""
        self._arg = arg
        self.name = spec
        self._learned = None
        if arg not in ("cv", "perfect"):
            from densesumo.prediction.model import load

            self._learned = load(Path(arg) if arg else DEFAULT_PREDICTOR)
        self._ctrl = None

    def _controller(self, env):
        from densesumo.baselines import sgan_mpc as sg

        if self._arg == "cv":
            pred = sg.ConstantVelocity()
        elif self._arg == "perfect":
            pred = sg.Perfect(env)
        else:
            pred = sg.Learned(self._learned)
        return sg.SganMPC(env.road, pred, env.ego_cfg, env.scenario.vehicle_length_m, env.scenario.vehicle_width_m,
                          env.scenario.dt_s)

    def reset(self, seed: int) -> None:
        self._seed = seed
        if self._ctrl is not None:
            self._ctrl.reset(seed)

    def act(self, obs, env) -> np.ndarray:
        if self._ctrl is None or self._ctrl.road is not env.road or \
                (self._arg == "perfect" and self._ctrl.prediction.env is not env):
            self._ctrl = self._controller(env)
            self._ctrl.reset(getattr(self, "_seed", 0))
        return env.controls_to_action(self._ctrl.act(env.state))


class ShieldPolicy:
    """Any policy behind the safety shield: its proposal, or the nearest admissible action instead."""

    def __init__(self, inner: Policy, leader_decel_mps2: float | None = None, ahead_only: bool = False) -> None:
        if inner.control == "sumo":
            raise UserError(f"shield:{inner.name}: the shield needs an ego it controls (jerk or direct), "
                            f"not one SUMO drives")
        self.inner = inner
        self.control = inner.control
        self.occupancy = occupancy(inner)
        self.leader_decel_mps2 = leader_decel_mps2
        self.ahead_only = ahead_only
        at = "" if leader_decel_mps2 is None else f"@{leader_decel_mps2:g}"
        self.name = f"shield{'-ahead' if ahead_only else ''}{at}:{inner.name}"
        self._filter = None

    def reset(self, seed: int) -> None:
        self.inner.reset(seed)
        if self._filter is not None:
            self._filter.reset()

    def act(self, obs, env) -> np.ndarray:
        from densesumo.safety import ShieldFilter

        if self._filter is None or self._filter.shield.road is not env.road:
            from densesumo.safety import ShieldConfig

            cfg = ShieldConfig()
            if self.leader_decel_mps2 is not None:
                cfg = replace(cfg, leader_decel_mps2=self.leader_decel_mps2)
            if self.ahead_only:
                cfg = replace(cfg, ahead_only=True, every_speed=False)
            self._filter = ShieldFilter.for_env(env, cfg)
        proposal = env.action_to_controls(np.asarray(self.inner.act(obs, env), dtype=np.float32))
        control, _ = self._filter(env.state, np.array(proposal), self.control)
        return env.controls_to_action(control)

    def episode_stats(self) -> dict[str, float]:
        return {"shield_intervention_rate": 0.0 if self._filter is None else self._filter.intervention_rate}


def occupancy(policy: Any) -> str:
    """The occupancy grid ``policy`` reads: its ``occupancy`` (a learned policy's, from its weights), else the
    paper's ``"binary"``."""
    return getattr(policy, "occupancy", "binary")


def env_options(policy: Any) -> dict[str, str]:
    """The ``DenseMergeEnv`` keyword arguments every env that ``policy`` plays in needs: its ``control`` mode and the
    :func:`occupancy` grid it reads."""
    return {"control": policy.control, "occupancy": occupancy(policy)}


def run_episode(policy: Policy, env: Any, seed: int) -> dict[str, Any]:
    """Play episode ``seed`` of ``env`` (made with ``policy.control``) with ``policy``; the last step's info."""
    policy.reset(seed)
    obs, info = env.reset(seed=seed)
    while True:
        obs, _, term, trunc, info = env.step(policy.act(obs, env))
        if term or trunc:
            return info


def make_policy(spec: str) -> Policy:
    """A policy from its spec string (see the module docstring)."""
    if spec.startswith("shield:"):
        return ShieldPolicy(make_policy(spec[len("shield:"):]))
    if spec.startswith("shield-ahead:"):
        return ShieldPolicy(make_policy(spec[len("shield-ahead:"):]), ahead_only=True)
    if spec.startswith("shield@"):
        head, sep, inner = spec[len("shield@"):].partition(":")
        try:
            decel = float(head)
        except ValueError:
            decel = float("nan")
        if not sep or not 0.0 < decel <= 20.0:
            raise UserError(f"policy {spec!r}: expected shield@D:SPEC with a leader deceleration D in (0, 20] m/s²")
        return ShieldPolicy(make_policy(inner), leader_decel_mps2=decel)
    if spec.startswith("ppo:"):
        return PPOPolicy(spec[4:])
    if spec.startswith("ppo-mode:"):
        return PPOPolicy(spec[len("ppo-mode:"):], action="mode")
    if spec.startswith("ppo-ensemble:"):
        return PPOEnsemblePolicy(spec[len("ppo-ensemble:"):].split("+"))
    if spec.startswith("sb3:"):
        return SB3Policy(spec[4:])
    if spec.startswith(("mpc:", "mpc-paper:")):
        return MPCPolicy(spec)
    if spec == "sgan-mpc" or spec.startswith("sgan-mpc:"):
        return SganMPCPolicy(spec)
    simple = {"rule": RulePolicy, "probe": ProbePolicy, "rule:sumo": SumoRulePolicy, "random": RandomPolicy,
              "scripted": ScriptedPolicy, "brake": BrakePolicy}
    if spec in simple:
        return simple[spec]()
    raise UserError(f"unknown policy {spec!r}: use ppo:PATH, ppo-mode:PATH, ppo-ensemble:PATH+PATH, sb3:PATH, "
                    "mpc:S,CF,CM, mpc-paper:S,CF,CM, "
                    "sgan-mpc[:cv|:perfect|:PATH], rule, rule:sumo, probe, random, scripted, brake, shield:SPEC, "
                    "shield@D:SPEC or shield-ahead:SPEC")
