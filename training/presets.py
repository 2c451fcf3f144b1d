"""Training presets (docs/benchmark.md, "PPO": the authors' PPO hyperparameters)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from densesumo.episode import STRICT_HEADING_RAD, STRICT_OFFSET_M
from densesumo.experiments import TABLE_GAP_M, TABLE_N, stop_and_go


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on; saved as ``config.json`` in the run folder."""

    preset: str = "paper-e1"
    env: dict[str, Any] = field(default_factory=lambda: dict(lanes=3, n_vehicles=60, drivers="mixed",
                                                             stop_and_go=0.0, gap_min=0.5))
    """Keyword arguments of ``densesumo/DenseMerge-v0``."""
    curriculum: bool | str = False
    """Resample the scenario at each reset: ``True``/``"authors"`` (N ~ U{10..N}, sparser gaps: the authors'
    heatmap models) or ``"fig4"`` (the Fig. 4 ranges of N and gap_min, E1 and E2 mixed: issue 14's one
    policy for the whole heatmap) or ``"experiments"`` (the cell as configured, E1 or E2 at even odds)."""
    total_steps: int = 10_000_000
    seed: int = 0
    n_envs: int = 8
    backend: str = "batched"
    """``batched``: ``processes`` SUMO processes × ``n_envs / processes`` scenarios each (``densesumo.sb3``);
    ``ray``: the same workers as Ray actors (``densesumo.sb3.RayVecEnv``)."""
    processes: int = 0
    """Worker processes (Ray actors with ``ray``); 0 = one per core (``densesumo.sb3.split_envs``)."""
    local_worker: bool = True
    """``batched``: worker 0's scenarios stepped in the trainer's own process while the other workers step theirs
    (``densesumo.sb3.BatchedVecEnv``); False = every worker a process of its own, as before 2026-12-25. The same
    episodes either way; only the speed differs (docs/performance.md, "Training throughput")."""
    address: str = ""
    """The Ray cluster of the ``ray`` backend (``auto``, ``HOST:PORT``); empty: Ray started on this machine."""
    n_steps: int = 128
    n_minibatches: int = 4
    n_epochs: int = 4
    learning_rate: float = 2.5e-4
    lr_linear_decay: bool = True
    clip_range: float = 0.1
    clip_range_vf: float | None = 0.1
    gamma: float = 0.995
    gae_lambda: float = 0.95
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    adam_eps: float = 1e-5
    normalize_reward: bool = True
    """Return-RMS reward normalisation (VecNormalize, clip ±10), as the authors."""
    normalize_obs: bool = False
    """Off: the grid and the ego vector are already scaled to about [−1, 1] (the authors had none)."""
    checkpoint_every: int = 200_000
    eval_every: int = 500_000
    """Validation every this many steps (on the batched core: ``eval_episodes`` seeds in seconds)."""
    eval_episodes: int = 100
    """Validation seeds (1.8·10⁹ + k), never the evaluation seeds: 100 give ±9-point intervals, 20 gave ±20."""
    eval_drivers: str = "mixed"
    device: str = "cpu"
    update_threads: int = 1
    """torch threads of the PPO update (the rollout's forward passes always use one: the env workers hold the
    cores then; during the update they wait)."""
    frame_history: int = 1
    """Observations the policy sees at once, the newest last (SB3's ``VecFrameStack``: 4·h grid channels, 9·h
    ego values); 1 = the paper's. A policy of fewer frames warm-starts a wider one acting as it did
    (``densesumo.policies.widen_history``)."""
    net_width: int = 1
    """Every layer of the network this many times as wide (1 = the paper's: 32 grid channels, 64 hidden units;
    ``densesumo.policies.policy_widths``). A narrower policy warm-starts a wider one acting exactly as it did
    (``densesumo.policies.widen_layers``)."""
    recurrent: bool = False
    """An LSTM after each extractor, its output added to the features (``densesumo.policies.RecurrentBetaPolicy``,
    sb3-contrib's ``RecurrentPPO``); False = the paper's feedforward network. A feedforward policy warm-starts a
    recurrent one acting exactly as it did (``densesumo.policies.recurrent_from``)."""
    init_from: str = ""
    """Optional model .zip to start from (e.g. E2 fine-tuned from the E1 policy)."""

    def replace(self, **kw: Any) -> TrainConfig:
        return replace(self, **kw)


# Training success also asks for an aligned ego (authors: |t| ≤ 0.15 m, |φ| ≤ 10° in training): with the
# lane-tag rule alone a policy learned to park diagonally across the lane line, its centre just inside
# the target lane. We use |t| ≤ 0.5 m, |φ| ≤ 10°. Evaluation runs until the strict rule ends an episode
# and decides every rule from that run (``densesumo.episode``).
ALIGNED = dict(success_offset_m=STRICT_OFFSET_M, success_heading_rad=STRICT_HEADING_RAD)


def _paper(experiment: str) -> dict[str, Any]:
    """The env of a paper experiment's cell (mixed drivers, 3 lanes, N = 60, gap_min 0.5 m), aligned success."""
    return dict(lanes=3, n_vehicles=TABLE_N, drivers="mixed", stop_and_go=stop_and_go(experiment),
                gap_min=TABLE_GAP_M, **ALIGNED)


PRESETS: dict[str, TrainConfig] = {
    "paper-e1": TrainConfig(preset="paper-e1", env=_paper("E1")),
    "paper-e2": TrainConfig(preset="paper-e2", env=_paper("E2")),
    "curriculum": TrainConfig(preset="curriculum", curriculum="fig4", env=_paper("E1")),
    "smoke": TrainConfig(preset="smoke", env=dict(lanes=3, n_vehicles=15, drivers="cooperative",
                                                  stop_and_go=0.0, gap_min=0.5),
                         total_steps=1024, n_envs=2, n_steps=256, checkpoint_every=512, eval_every=512,
                         eval_episodes=2),
}


# Recipes beyond the paper (issue 24's ablation, docs/ablation.md): each the paper preset of its experiment (the
# name's prefix: ``e1-`` paper-e1, ``e2-`` paper-e2) with one change, named for it (``e1-wide-half-lr``: a recipe with
# one more change, tried after its row; ``e1-combined``: three rows' changes at once; ``e2-combined-courtesy``: E1's
# best trade on E2). ``RECIPES`` says what each changes, in words; the test holds each preset to its changes.
def base_preset(recipe: str) -> str:
    """The paper preset a recipe changes: ``paper-e2`` for an ``e2-`` recipe, else ``paper-e1``."""
    return "paper-e2" if recipe.startswith("e2-") else "paper-e1"


def _recipe(name: str, *, env: dict[str, Any] | None = None, **fields: Any) -> TrainConfig:
    base = base_preset(name)
    return PRESETS[base].replace(preset=name, env={**PRESETS[base].env, **(env or {})}, **fields)


RECIPES: dict[str, str] = {
    "e1-authors-success": "training success needs |t| <= 0.15 m (the authors' threshold; the paper preset: 0.5 m)",
    "e1-collision-200": "a collision ends with -200 (the paper: -100, as for a dead end or a timeout)",
    "e1-shield-trained": "the safety shield in the loop, -1 per step it overrides the policy",
    "e1-courtesy": "-2 per m/s^2 a yielding driver brakes beyond its comfortable deceleration, each step",
    "e1-courtesy-5": "-5 per m/s^2 a yielding driver brakes beyond its comfortable deceleration, each step",
    "e1-low-entropy": "entropy coefficient 0.001 (the paper: 0.01)",
    "e1-constant-lr": "a constant learning rate of 2.5e-4 (the paper: decayed linearly to 0)",
    "e1-16-envs": "16 parallel scenarios (the paper preset: 8), the same 1,024-step rollouts per update",
    "e1-frame-history-3": "the last 3 observations at once (the paper: 1), so that how drivers respond shows",
    "e1-wide": "every layer twice as wide (64 grid channels, 128 hidden units; the paper: 32, 64), started from the "
               "narrower policy acting exactly as it did",
    "e1-replay-failures": "half the resets replay a failed episode while one waits (each at most twice; the paper: "
                          "every episode fresh)",
    "e1-wide-half-lr": "e1-wide at half the learning rate (1.25e-4, still decayed to 0): its updates moved 1.6 times "
                       "as far as the paper network's",
    "e1-shield-cost": "the safety shield judges each step, -1 per step it would override the policy, but the "
                      "policy's action is played (e1-shield-trained: the shield's), so it cannot lean on it",
    "e1-recurrent": "an LSTM memory after each extractor, added to its features (the paper: none), started at "
                    "zero so that the policy acts as before, to tell drivers apart by how they responded",
    "e1-no-value-clip": "the critic's updates unclipped (the paper preset: its values kept within 0.1 of the "
                        "rollout's, as the authors' code; Andrychowicz et al. 2021 found such clipping no help)",
    "e1-combined": "three rows that each won about as many seeds as they lost, together: training success at the "
                   "authors' 0.15 m, entropy coefficient 0.001, the critic's updates unclipped",
    "e1-combined-courtesy": "e1-combined with e1-courtesy's -2 per m/s^2 a yielding driver brakes beyond its "
                            "comfortable deceleration: e1-combined's yielders braked hard in fewer episodes",
    "e1-fractional-grid": "the grid's occupancy the share of each one-metre cell a body covers (the paper: 1 where a "
                          "cell's centre lies within a body), so that a gap shorter than a cell shows: the policy's "
                          "at-fault collisions are mostly a creep into a car queued less than a metre ahead",
    "e1-fractional-grid-collision-200": "e1-fractional-grid with e1-collision-200's -200 for a collision: the grid "
                                        "shows the gap to the car queued ahead, the penalty makes a creep into it "
                                        "cost more than waiting",
    "e1-stall-on-stop": "the -2 stall penalty only on the step a moving ego comes to a stop (the paper's words: v "
                        "hit 0 while braking; the paper preset, as the authors' code: every step braking would take "
                        "v below 0, a standstill held on the brake included), so that waiting costs nothing",
    "e1-stall-on-stop-fractional-grid": "e1-stall-on-stop with e1-fractional-grid's grid: waiting behind a standing "
                                        "car costs nothing, and the grid shows the gap of less than a metre to it",
    "e1-stall-on-stop-collision-200": "e1-stall-on-stop with e1-collision-200's -200 for a collision: with the "
                                      "stall rule a wait behind a car that never leaves costs less than a creep "
                                      "into it, and the doubled penalty makes the creep cost twice a dead end",
    "e2-stall-on-stop": "e1-stall-on-stop's stall penalty on the paper-e2 preset (half the drivers stop-and-go)",
    "e2-stall-on-stop-courtesy": "e2-stall-on-stop with e1-courtesy's -2 per m/s^2 a yielding driver brakes beyond "
                                 "its comfortable deceleration: e2-stall-on-stop was at fault less often, but its "
                                 "yielders braked hard in more episodes",
    "e1-stall-on-stop-e2-episodes": "e1-stall-on-stop with half the training episodes E2's (half their drivers "
                                    "stop-and-go; the paper preset: E1's only): e2-stall-on-stop taught the E2 "
                                    "policy to wait behind a car that never leaves, where standstills are common",
    "e2-fractional-grid": "e1-fractional-grid's grid on the paper-e2 preset: the shipped E2 policy's at-fault "
                          "collisions after the start are as often the same creep",
    "e2-combined-courtesy": "e1-combined-courtesy's four changes on the paper-e2 preset (half the drivers "
                            "stop-and-go): E1's best trade of success against hard brakes, tried on E2",
}
_COMBINED_ENV, _COMBINED = dict(success_offset_m=0.15), dict(ent_coef=0.001, clip_range_vf=None)
"""``e1-combined``'s changes: ``e1-authors-success``'s env, ``e1-low-entropy``'s and ``e1-no-value-clip``'s fields."""
_FRACTION = dict(occupancy="fraction")
"""``e1-fractional-grid``'s change, which ``e2-fractional-grid`` makes to ``paper-e2``."""
_COURTESY = dict(courtesy_cost=2.0)
"""``e1-courtesy``'s change, which the courteous combinations (E1's and E2's) add to ``e1-combined``'s."""
PRESETS.update({
    "e1-authors-success": _recipe("e1-authors-success", env=dict(success_offset_m=0.15)),
    "e1-collision-200": _recipe("e1-collision-200", env=dict(collision_penalty=200.0)),
    "e1-shield-trained": _recipe("e1-shield-trained", env=dict(shield=True, shield_penalty=1.0)),
    "e1-courtesy": _recipe("e1-courtesy", env=_COURTESY),
    "e1-courtesy-5": _recipe("e1-courtesy-5", env=dict(courtesy_cost=5.0)),
    "e1-low-entropy": _recipe("e1-low-entropy", ent_coef=0.001),
    "e1-constant-lr": _recipe("e1-constant-lr", lr_linear_decay=False),
    "e1-16-envs": _recipe("e1-16-envs", n_envs=16, n_steps=64),
    "e1-frame-history-3": _recipe("e1-frame-history-3", frame_history=3),
    "e1-replay-failures": _recipe("e1-replay-failures", env=dict(replay_failures=0.5)),
    "e1-wide": _recipe("e1-wide", net_width=2),
    "e1-wide-half-lr": _recipe("e1-wide-half-lr", net_width=2, learning_rate=1.25e-4),
    "e1-no-value-clip": _recipe("e1-no-value-clip", clip_range_vf=None),
    "e1-recurrent": _recipe("e1-recurrent", recurrent=True),
    "e1-combined": _recipe("e1-combined", env=_COMBINED_ENV, **_COMBINED),
    "e1-combined-courtesy": _recipe("e1-combined-courtesy", env={**_COMBINED_ENV, **_COURTESY}, **_COMBINED),
    "e2-combined-courtesy": _recipe("e2-combined-courtesy", env={**_COMBINED_ENV, **_COURTESY}, **_COMBINED),
    "e1-fractional-grid": _recipe("e1-fractional-grid", env=_FRACTION),
    "e2-fractional-grid": _recipe("e2-fractional-grid", env=_FRACTION),
    "e1-fractional-grid-collision-200": _recipe("e1-fractional-grid-collision-200",
                                                env={**_FRACTION, "collision_penalty": 200.0}),
    "e1-stall-on-stop": _recipe("e1-stall-on-stop", env=dict(stall_on_stop_only=True)),
    "e1-stall-on-stop-fractional-grid": _recipe("e1-stall-on-stop-fractional-grid",
                                                env=dict(stall_on_stop_only=True, **_FRACTION)),
    "e2-stall-on-stop": _recipe("e2-stall-on-stop", env=dict(stall_on_stop_only=True)),
    "e1-stall-on-stop-collision-200": _recipe("e1-stall-on-stop-collision-200",
                                              env=dict(stall_on_stop_only=True, collision_penalty=200.0)),
    "e1-stall-on-stop-e2-episodes": _recipe("e1-stall-on-stop-e2-episodes", env=dict(stall_on_stop_only=True),
                                            curriculum="experiments"),
    "e2-stall-on-stop-courtesy": _recipe("e2-stall-on-stop-courtesy", env=dict(stall_on_stop_only=True, **_COURTESY)),
    "e1-shield-cost": _recipe("e1-shield-cost", env=dict(shield=True, shield_penalty=1.0, shield_overrides=False)),
})

# A continuation (issue 24): the curriculum preset with a fifth of the learning rate, still decayed to 0, to go on
# from a trained policy. A second 10M schedule at the paper's 2.5e-4 shook the shipped E1 and E2 policies for
# millions of steps and ended where they began (docs/results.md, "20M steps").
PRESETS["curriculum-fine"] = PRESETS["curriculum"].replace(preset="curriculum-fine", learning_rate=5e-5)
# The stall rule of ``e1-stall-on-stop`` on the curriculum preset: E2's stall-on-stop policies learned to wait behind a
# car that never leaves instead of creeping into it (docs/ablation.md, "The creep"), and the heatmap's dense cells
# are where a creep happens. At the paper's learning rate, as the 2M-step rows of the ablation.
PRESETS["curriculum-stall-on-stop"] = PRESETS["curriculum"].replace(
    preset="curriculum-stall-on-stop", env={**PRESETS["curriculum"].env, "stall_on_stop_only": True})

NOTES: dict[str, str] = {
    "paper-e1": "the paper preset (E1's table cell: N = 60, gap_min 0.5 m, mixed drivers)",
    "paper-e2": "the paper preset of E2 (the same cell, half the drivers stop-and-go)",
    "curriculum": "one policy for the Fig. 4 grid (N ~ U{15..90}, gap_min ~ U[0.5, 8] m, E1 and E2 mixed)",
    "curriculum-fine": "the curriculum preset (one policy for the Fig. 4 grid) at a fifth of the learning rate",
    "curriculum-stall-on-stop": "the curriculum preset (one policy for the Fig. 4 grid) with e1-stall-on-stop's "
                                "stall penalty: -2 only on the step a moving ego comes to a stop",
    "smoke": "1,024 steps on 15 cooperative drivers: seconds, to see that training runs (the tests')",
}
"""What the presets other than the recipes are, in words (the recipes: ``RECIPES``)."""


def description(preset: str) -> str:
    """What a preset is, in words ("" for a name that is no preset: an old run's)."""
    return RECIPES.get(preset) or NOTES.get(preset, "")
