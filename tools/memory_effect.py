#!/usr/bin/env python3
"""How much a recurrent policy's memory moves its actions (docs/ablation.md, "Recurrence").

    python tools/memory_effect.py runs/abl-e1-recurrent/model.zip --episodes 50

Plays the policy's own deterministic episodes on validation seeds of the E1 mixed cell (N = 60, gap_min 0.5 m, the
ablation's) and, at every step, sets its action beside the action it would take on the same observation without
its past (its LSTM memory cleared before the step: what the observation alone tells it). Prints, per action
dimension (normalised jerk and steering rate, both on [−1, 1]), the mean and the 95th percentile of the difference,
and the share of steps where either dimension differs by more than ``--threshold``. A policy whose memory adds
nothing (the recurrent recipe's start) shows 0 everywhere.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from training.train import ActorDriver


class _BesideMemoryless(ActorDriver):
    """The actor in one slot, with each step's action beside the action of a session cleared before every step
    (the same observation without its past); the differences kept."""

    def __init__(self, actor) -> None:
        from densesumo.actor import ActorSession

        super().__init__(actor, 1)
        self.forgetful, self.diffs = ActorSession(actor), []

    def actions(self, obs, envs):
        action = super().actions(obs, envs)
        self.forgetful.start(0)
        self.diffs.append(np.abs(action - self.forgetful.act(obs))[0])
        return action


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("model", type=Path, help="a recurrent policy's model.zip")
    ap.add_argument("--episodes", type=int, default=50, help="validation seeds to play (default 50)")
    ap.add_argument("--threshold", type=float, default=0.1, help="a difference counted as large (default 0.1)")
    a = ap.parse_args(argv)
    if a.episodes < 1:
        ap.error(f"--episodes {a.episodes}: at least 1")
    from densesumo.actor import ModelFileError, load_actor
    from densesumo.rollout import SlotRollout
    from densesumo.seeds import validation_seeds
    from training.presets import PRESETS

    try:
        actor = load_actor(a.model)
    except ModelFileError as exc:
        ap.error(str(exc))
    if not actor.recurrent:
        ap.error(f"{a.model}: a feedforward policy (no LSTM), whose actions have no memory to measure")
    driver = _BesideMemoryless(actor)
    with SlotRollout(1, **{**PRESETS["paper-e1"].env, "end_rule": "strict", "control": "jerk"}) as roll:
        wins = sum(bool(info["strict_success"]) for _, info in roll.run(validation_seeds(a.episodes), driver))
    d = np.asarray(driver.diffs)
    print(f"{a.model}: {a.episodes} episodes ({wins} strict successes), {len(d)} steps")
    for j, name in enumerate(("jerk", "steering rate")):
        print(f"  {name:>13}: mean |difference| {d[:, j].mean():.3f}, "
              f"95th percentile {np.percentile(d[:, j], 95):.3f}")
    large = 100 * (d.max(axis=1) > a.threshold).mean()
    print(f"  steps where a dimension differs by more than {a.threshold}: {large:.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
