"""Episode seed ranges. Training, tuning and evaluation never share an episode.

- training: the env draws episode seeds in [0, TRAIN_SEED_LIMIT) from its own generator;
- tuning (the MPC sweep): TUNING_SEED_BASE + k;
- trajectory recordings (``densesumo record``, the predictor's data): RECORD_SEED_BASE + k;
- the difficulty fingerprint: 1_700_000_000 + k (``densesumo.fingerprint``);
- validation (the training eval callback, model selection): VALIDATION_SEED_BASE + k;
- evaluation (tables, heatmaps): EVAL_SEED_BASE + k, the same k for every policy and every cell, so
  methods are compared on identical episodes; never used to choose a model.
"""

from __future__ import annotations

TRAIN_SEED_LIMIT = 1_000_000_000
TUNING_SEED_BASE = 1_500_000_000
RECORD_SEED_BASE = 1_600_000_000
VALIDATION_SEED_BASE = 1_800_000_000
EVAL_SEED_BASE = 2_000_000_000


def eval_seeds(n: int, offset: int = 0) -> list[int]:
    return [EVAL_SEED_BASE + offset + k for k in range(n)]


def tuning_seeds(n: int) -> list[int]:
    return [TUNING_SEED_BASE + k for k in range(n)]


def validation_seeds(n: int) -> list[int]:
    return [VALIDATION_SEED_BASE + k for k in range(n)]
