"""Trajectory datasets from densesumo traffic and the learned predictor behind ``sgan-mpc`` (SPEC §11).

- :mod:`densesumo.prediction.dataset` — ``densesumo record``: seeded episodes written as NPZ shards with a
  manifest, read back with :func:`~densesumo.prediction.dataset.load`;
- :mod:`densesumo.prediction.samples` — prediction samples (history, future, the ego's plan) from episodes;
- :mod:`densesumo.prediction.model` — the GRU encoder–decoder with grid pooling, conditioned on the ego's plan;
- :mod:`densesumo.prediction.train` — ``densesumo train-predictor`` and the ADE/FDE report.
"""
