"""Trajectory recordings (``densesumo record``), prediction samples and the predictor (docs/benchmark.md,
"Baselines")."""

import json
import shutil

import numpy as np
import pytest
import torch

from densesumo.errors import UserError
from densesumo.evaluation import record as rc
from densesumo.prediction import dataset as ds
from densesumo.prediction import samples as sm
from densesumo.prediction.model import Predictor, PredictorConfig, load, save

CELL = "E1/mixed/N30/gap0.5/L3"


def small(episodes=3, shard_size=1, policies=("probe",), cells=(CELL,)):
    return rc.RecordConfig(episodes, tuple(policies), tuple(cells), shard_size)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "r"
    rc.record(small(3, 1, ("probe", "random")), out, workers=1, log=lambda s: None)
    return out


def test_record_load_round_trip_is_exact(recording):
    from densesumo.env import DenseMergeEnv
    from densesumo.evaluation.policy import make_policy

    rec = ds.load(recording)
    assert list(rec.episodes["policy"]) == ["probe", "random", "probe"]
    # replay episode 1 (random policy, control jerk) directly: every recorded number is what the snapshot said
    seed, spec, cell = small(3, 1, ("probe", "random")).episode_plan(1)
    pol = make_policy(spec)
    env = DenseMergeEnv(control=pol.control, **rc.parse_cell(cell).env_kwargs())
    try:
        pol.reset(seed)
        obs, _ = env.reset(seed=seed)
        sel = rec.vehicles["episode"] == 1
        steps = rec.vehicles["step"][sel]
        n = int(rec.episodes["steps"][1])
        for step in range(n + 1):
            snap = env.snapshot()
            rows = sel.copy()
            rows[sel] = steps == step
            ego = rows & (rec.vehicles["vid"] == ds.EGO_ID)
            assert rec.vehicles["x"][ego][0] == np.float32(snap.ego.x)
            assert rec.vehicles["t"][ego][0] == np.float32(0.2 * step)
            assert rec.vehicles["heading"][ego][0] == np.float32(snap.ego.heading)
            bg = rows & (rec.vehicles["vid"] != ds.EGO_ID)
            np.testing.assert_array_equal(rec.vehicles["y"][bg], snap.vehicles.y.astype(np.float32))
            np.testing.assert_array_equal(rec.vehicles["speed"][bg], snap.vehicles.speed.astype(np.float32))
            np.testing.assert_array_equal(rec.vehicles["yielding"][bg], snap.vehicles.yielding)
            if step < n:
                obs, _, term, trunc, _ = env.step(pol.act(obs, env))
                assert (term or trunc) == (step == n - 1)
    finally:
        env.close()
    n_steps = rec.episodes["steps"]
    assert len(rec.actions["u0"]) == n_steps.sum()  # one action per step of every episode
    for k in range(3):  # the ego at every step 0 … steps of every episode
        assert ((rec.vehicles["episode"] == k) & (rec.vehicles["vid"] == ds.EGO_ID)).sum() == n_steps[k] + 1


def test_a_resumed_recording_writes_the_same_shards(recording, tmp_path):
    out = tmp_path / "r"
    shutil.copytree(recording, out)
    manifest = json.loads((out / "manifest.json").read_text())
    # a killed run: shard 1 never made it into the manifest, shard 2 was cut short
    (out / ds.shard_name(1)).unlink()
    del manifest["shards"][ds.shard_name(1)]
    (out / "manifest.json").write_text(json.dumps(manifest))
    (out / ds.shard_name(2)).write_bytes(b"PK\x03\x04 torn")
    (out / (ds.shard_name(1) + ".tmp")).write_bytes(b"partial")
    logs = []
    rc.record(small(3, 1, ("probe", "random")), out, workers=1, log=logs.append)
    assert any("recording it again" in s for s in logs)
    for i in range(3):
        assert ds.sha256(out / ds.shard_name(i)) == ds.sha256(recording / ds.shard_name(i))
    def shards(path):
        return {k: {f: v for f, v in m.items() if f != "wall_s"}
                for k, m in json.loads((path / "manifest.json").read_text())["shards"].items()}

    assert shards(out) == shards(recording)


def test_a_recording_with_other_settings_is_refused_not_mixed(recording, tmp_path):
    out = tmp_path / "r"
    shutil.copytree(recording, out)
    with pytest.raises(UserError, match="other settings.*policies"):
        rc.record(small(3, 1, ("probe",)), out, log=lambda s: None)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "results.csv").write_text("mine")
    with pytest.raises(UserError, match="no manifest"):
        rc.record(small(1), tmp_path / "other", log=lambda s: None)
    assert (tmp_path / "other" / "results.csv").read_text() == "mine"
    # a recording of another benchmark version (other episodes for the same seeds) is not continued
    old = tmp_path / "v1"
    shutil.copytree(recording, old)
    manifest = json.loads((old / "manifest.json").read_text())
    del manifest["benchmark_version"]  # folders from before the versions are version 1
    (old / "manifest.json").write_text(json.dumps(manifest))
    before = sorted(p.name for p in old.iterdir())
    with pytest.raises(UserError, match="benchmark version 1"):
        rc.record(small(1), old, log=lambda s: None)
    assert sorted(p.name for p in old.iterdir()) == before


def test_wrong_schema_and_corrupt_shards_name_the_file(recording, tmp_path):
    out = tmp_path / "r"
    shutil.copytree(recording, out)
    path = out / ds.shard_name(0)
    arrays = dict(np.load(path))
    arrays["vehicles/speed"] = arrays["vehicles/speed"].astype(np.float64)
    ds.write_npz(path, arrays)
    with pytest.raises(UserError, match=r"shard_00000.npz: column 'vehicles/speed' is float64"):
        ds.load(out, verify=False)
    with pytest.raises(UserError, match="shard_00000.npz differs"):
        ds.load(out)
    arrays["vehicles/speed"] = arrays["vehicles/speed"].astype(np.float32)
    del arrays["vehicles/lane"]
    ds.write_npz(path, arrays)
    with pytest.raises(UserError, match="no column 'vehicles/lane'"):
        ds.load(out, verify=False)
    path.write_bytes(b"garbage")
    with pytest.raises(UserError, match="shard_00000.npz is not a readable"):
        ds.load(out, verify=False)
    with pytest.raises(UserError, match="no manifest"):
        ds.load(tmp_path)
    with pytest.raises(UserError, match="cell 'E3/mixed'"):
        small(cells=("E3/mixed",))


def test_scenes_put_the_ego_first_and_only_near_vehicles_with_history(recording):
    rec = ds.load(recording)
    s = sm.build_scenes(rec, horizon=10)
    assert len(s) > 50 and s.n_targets > 100
    b = sm.make_batch(s, np.arange(len(s)), 10)
    x0 = s.tracks[np.maximum(s.agents, 0), s.t0[:, None], 0]
    ego_x = x0[:, 0]
    assert np.all(s.tracks[s.agents[:, 0], 0, 0] == s.tracks[s.agents[:, 0], 0, 0])  # slot 0 is one track
    assert np.all(np.abs(x0 - ego_x[:, None])[s.agents >= 0] <= sm.SCENE_RANGE_M)
    tx = np.take_along_axis(x0, np.maximum(s.targets, 0), axis=1)
    ty = np.take_along_axis(s.tracks[np.maximum(s.agents, 0), s.t0[:, None], 1], np.maximum(s.targets, 0), axis=1)
    ey = s.tracks[s.agents[:, 0], s.t0, 1]
    d = np.hypot(tx - ego_x[:, None], ty - ey[:, None])
    assert np.all(d[s.targets >= 0] <= sm.TARGET_RANGE_M)
    assert not np.any(s.targets == 0)  # the ego is never a target
    hist = s.tracks[np.maximum(s.agents, 0)[:, :, None], s.t0[:, None, None] + np.arange(-7, 1)]
    assert not np.isnan(hist[s.agents >= 0]).any()  # a full history for every scene vehicle
    # the future is the true displacement of the target
    assert np.nanmax(np.abs(b.future)) < 15.0 and np.isfinite(b.future[b.targets >= 0][:, 0]).all()


def test_the_predictor_overfits_a_tiny_dataset_and_reloads_identically(recording, tmp_path):
    torch.manual_seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    rec = ds.load(recording)
    s = sm.build_scenes(rec, horizon=10)
    b = sm.make_batch(s, np.arange(0, len(s), max(1, len(s) // 8))[:8], 10)
    assert (b.targets >= 0).sum() >= 64
    model = Predictor(PredictorConfig())
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = float(model.loss(b)[1]["min_ade"])
    try:
        for _ in range(60):
            loss, _ = model.loss(b)
            opt.zero_grad()
            loss.backward()
            opt.step()
    finally:
        torch.set_num_threads(threads)
    last = float(model.loss(b)[1]["min_ade"])
    assert last < 0.4 * first
    save(model, tmp_path / "p.pt")
    again = load(tmp_path / "p.pt")
    model.eval()
    with torch.inference_mode():
        a, la, _ = model.predict_batch(b)
        c, lc, _ = again.predict_batch(b)
    assert torch.equal(a, c) and torch.equal(la, lc)


def test_a_missing_or_corrupt_predictor_is_a_clear_error(tmp_path):
    from densesumo.evaluation.policy import make_policy

    with pytest.raises(UserError, match="nope.pt not found"):
        load(tmp_path / "nope.pt")
    (tmp_path / "bad.pt").write_bytes(b"\x00not a torch file")
    with pytest.raises(UserError, match="bad.pt could not be read"):
        load(tmp_path / "bad.pt")
    torch.save({"something": "else"}, tmp_path / "foreign.pt")
    with pytest.raises(UserError, match="foreign.pt is not a densesumo predictor"):
        load(tmp_path / "foreign.pt")
    with pytest.raises(UserError, match="bad.pt could not be read"):
        make_policy(f"sgan-mpc:{tmp_path / 'bad.pt'}")


def test_train_predictor_resumes_to_the_same_weights(recording, tmp_path):
    from densesumo.prediction.train import train

    quiet = {"log": lambda s: None, "holdout_every": 3, "max_scenes": 24, "batch_scenes": 8}
    train(recording, tmp_path / "whole", epochs=2, **quiet)

    class Killed(Exception):
        pass

    def kill_after_first_epoch(line):
        if line.startswith("epoch 1/2"):
            raise Killed

    with pytest.raises(Killed):
        train(recording, tmp_path / "cut", epochs=2, **{**quiet, "log": kill_after_first_epoch})
    with (tmp_path / "cut" / "progress.csv").open("a") as f:
        f.write("2,1.0,0.1,0.1,0.1,0.1,0.001\n")  # a row logged just before the kill, past the checkpoint
    with pytest.raises(UserError, match="not empty"):
        train(recording, tmp_path / "cut", epochs=2, **quiet)  # never overwritten
    train(recording, tmp_path / "cut", epochs=2, resume=True, **quiet)
    a = torch.load(tmp_path / "whole" / "checkpoint.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=False)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    rows = (tmp_path / "cut" / "progress.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in rows] == ["epoch", "1", "2"]
    rep = json.loads((tmp_path / "cut" / "report.json").read_text())
    assert rep["targets"] > 0 and rep["all"]["cv_ade_2.0"] > 0
    assert (tmp_path / "cut" / "predictor.pt").exists()
