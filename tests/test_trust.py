"""No file a user hands densesumo runs code (docs/training.md, "What a model file may contain"): a crafted model
zip, policy weights or normaliser leaves no marker; only ``--trust-model-files`` lets SB3 unpickle a model."""

import base64
import json
import zipfile

import pytest

from densesumo.cli import main as cli
from densesumo.errors import UserError
from densesumo.net import REPO_ROOT

SHIPPED = REPO_ROOT / "models" / "paper-e1" / "model.zip"
SMALL = ["--experiment", "custom", "--experiments", "E1", "--n-vehicles", "10", "--episodes", "1", "--workers", "1",
         "--slots", "1", "--no-renders", "--quiet"]


class Payload:
    """Creates a marker file when unpickled."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        import os

        return os.system, (f"touch {self.marker}",)


def crafted_model(tmp_path, marker):
    """The shipped model with a payload in its ``data`` entry (as ``clip_range`` and ``policy_class``)."""
    import cloudpickle

    blob = {":type:": "<class 'x'>", ":serialized:": base64.b64encode(cloudpickle.dumps(Payload(marker))).decode()}
    with zipfile.ZipFile(SHIPPED) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    data = json.loads(entries["data"])
    data["clip_range"] = data["policy_class"] = blob
    entries["data"] = json.dumps(data).encode()
    evil = tmp_path / "evil.zip"
    with zipfile.ZipFile(evil, "w") as z:
        for name, b in entries.items():
            z.writestr(name, b)
    return evil


def test_evaluate_and_record_of_a_crafted_model_never_run_its_payload(tmp_path, monkeypatch):
    monkeypatch.delenv("DENSESUMO_TRUST_MODEL_FILES", raising=False)
    marker = tmp_path / "ran"
    evil = crafted_model(tmp_path, marker)
    assert cli(["evaluate", "--policies", f"ppo:{evil}", *SMALL, "--out", str(tmp_path / "ev")]) == 0
    rows = (tmp_path / "ev" / "episodes.csv").read_text().splitlines()
    assert len(rows) == 2  # the episode ran, on the weights alone
    assert cli(["record", "--policies", f"ppo:{evil}", "--episodes", "1", "--shard-size", "1", "--workers", "1",
                "--out", str(tmp_path / "rec")]) == 0
    assert not marker.exists()


def test_sb3_specs_unpickle_only_with_the_opt_in_flag(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DENSESUMO_TRUST_MODEL_FILES", raising=False)
    marker = tmp_path / "ran"
    evil = crafted_model(tmp_path, marker)
    assert cli(["evaluate", "--policies", f"sb3:{evil}", *SMALL, "--out", str(tmp_path / "ev")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--trust-model-files" in err[0]
    assert not marker.exists() and not (tmp_path / "ev").exists()
    # the flag is the user's word that the file is trusted: SB3 then unpickles it, payload and all
    monkeypatch.setenv("DENSESUMO_TRUST_MODEL_FILES", "1")
    from densesumo.evaluation.policy import make_policy

    with pytest.raises(UserError):  # the payload stands where SB3 wants a policy class
        make_policy(f"sb3:{evil}")
    assert marker.exists()


def test_a_trusted_sb3_model_acts_as_the_weights_only_actor(monkeypatch):
    import numpy as np

    from densesumo.env import DenseMergeEnv
    from densesumo.evaluation.policy import make_policy

    monkeypatch.setenv("DENSESUMO_TRUST_MODEL_FILES", "1")
    sb3, ppo = make_policy(f"sb3:{SHIPPED}"), make_policy(f"ppo:{SHIPPED}")
    env = DenseMergeEnv(n_vehicles=10)
    try:
        obs, _ = env.reset(seed=3)
        assert np.allclose(sb3.act(obs, env), ppo.act(obs, env), atol=1e-5)
    finally:
        env.close()


def test_policy_weights_holding_a_pickled_object_are_refused(tmp_path):
    import torch as th

    from densesumo.evaluation.policy import make_policy

    marker = tmp_path / "ran"
    with zipfile.ZipFile(SHIPPED) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    bad = tmp_path / "pth"
    th.save({"w": th.zeros(1), "evil": Payload(marker)}, bad)
    entries["policy.pth"] = bad.read_bytes()
    evil = tmp_path / "evil.zip"
    with zipfile.ZipFile(evil, "w") as z:
        for name, b in entries.items():
            z.writestr(name, b)
    with pytest.raises(UserError, match="weights only"):
        make_policy(f"ppo:{evil}")
    with pytest.raises(UserError, match="weights only"):  # the bare torch file (a state-dict .pt) likewise
        make_policy(f"ppo:{bad}")
    assert not marker.exists()
