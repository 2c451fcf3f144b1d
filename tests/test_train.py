"""Training pipeline end to end on the smoke preset (seconds)."""

import csv
import json
import math

import numpy as np
import pytest

from training.presets import PRESETS
from training.train import main, train


@pytest.mark.slow
def test_smoke_training_runs_saves_resumes_and_acts(tmp_path):
    run = tmp_path / "run"
    assert main(["--preset", "smoke", "--run-dir", str(run), "--total-steps", "2048"]) == 0
    for name in ("config.json", "progress.csv", "monitor.csv", "eval.csv", "model.zip", "vecnormalize.pkl"):
        assert (run / name).is_file(), name
    assert list(run.glob("events.out.tfevents.*"))
    meta = json.loads((run / "config.json").read_text())
    assert meta["config"]["preset"] == "smoke" and meta["git_commit"] and "torch" in meta["packages"]
    rows = list(csv.DictReader((run / "progress.csv").open()))
    losses = [float(r["train/loss"]) for r in rows if r.get("train/loss")]
    assert losses and all(math.isfinite(v) for v in losses)
    # never overwrite an existing run
    with pytest.raises(FileExistsError):
        train(PRESETS["smoke"], run)
    # resume from the last checkpoint and go on
    assert main(["--resume", str(run), "--total-steps", "3072"]) == 0
    assert (run / "resume1.monitor.csv").is_file()
    steps = [int(r["time/total_timesteps"]) for r in csv.DictReader((run / "progress.csv").open())]
    assert max(steps) >= 3072
    # the saved model loads and acts
    from stable_baselines3 import PPO

    from densesumo.env import DenseMergeEnv

    model = PPO.load(run / "model.zip", device="cpu")
    env = DenseMergeEnv(n_vehicles=15)
    try:
        obs, _ = env.reset(seed=0)
        action, _ = model.predict(obs, deterministic=True)
        assert action.shape == (2,) and np.all(np.abs(action) <= 1)
        env.step(action)
    finally:
        env.close()
