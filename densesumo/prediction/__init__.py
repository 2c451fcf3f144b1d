"""Trajectory datasets from densesumo traffic and the learned predictor behind ``sgan-mpc`` (docs/benchmark.md,
"Baselines").

- :mod:`densesumo.prediction.dataset` — the trajectory format (NPZ shards with a manifest, written by
  ``densesumo record``, ``densesumo.evaluation.record``), read back with :func:`~densesumo.prediction.dataset.load`;
- :mod:`densesumo.prediction.samples` — prediction samples (history, future, the ego's plan) from episodes;
- :mod:`densesumo.prediction.model` — the GRU encoder–decoder with grid pooling, conditioned on the ego's plan;
- :mod:`densesumo.prediction.train` — ``densesumo train-predictor`` and the ADE/FDE report.
"""
