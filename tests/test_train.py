"""Training pipeline end to end on the smoke preset (seconds)."""

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

from densesumo.env import DenseMergeEnv
from densesumo.errors import UserError
from densesumo.net import REPO_ROOT
from training.presets import PRESETS, RECIPES, base_preset
from training.train import main, train

ROOT_MODELS = REPO_ROOT / "models"


@pytest.mark.slow
def test_smoke_training_runs_saves_resumes_and_acts(tmp_path):
    run = tmp_path / "run"
    assert main(["--preset", "smoke", "--run-dir", str(run), "--total-steps", "2048"]) == 0
    for name in ("config.json", "progress.csv", "monitor.csv", "eval.csv", "model.zip", "vecnormalize.json"):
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
    # resume from the last checkpoint and go on: every log continues, nothing logged before is lost
    before = [int(r["time/total_timesteps"]) for r in csv.DictReader((run / "progress.csv").open())]
    assert main(["--resume", str(run), "--total-steps", "3072"]) == 0
    assert (run / "resume1.monitor.csv").is_file()
    steps = [int(r["time/total_timesteps"]) for r in csv.DictReader((run / "progress.csv").open())]
    assert max(steps) >= 3072 and steps[:len(before)] == before
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    evals = [int(r["timesteps"]) for r in csv.DictReader((run / "eval.csv").open())]
    assert evals == sorted(set(evals))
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


def _ckpts(run):
    return sorted((run / "checkpoints").glob("model_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1]))


@pytest.mark.slow
def test_resume_drops_the_killed_segment_and_skips_a_torn_checkpoint(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["--preset", "smoke", "--run-dir", str(run), "--total-steps", "2048"]) == 0
    # a checkpoint every 512 steps, the newest three kept
    assert [int(p.stem.split("_")[1]) for p in _ckpts(run)] == [1024, 1536, 2048]
    last = int(_ckpts(run)[-1].stem.split("_")[1])
    # a run killed after its last checkpoint: rows logged past it, and a checkpoint torn while it was written
    header = (run / "eval.csv").read_text().splitlines()[0].split(",")
    with (run / "eval.csv").open("a") as f:
        f.write(",".join([str(last + 512)] + ["0.5"] * (len(header) - 1)) + "\n")
    (run / "checkpoints" / f"model_{last + 1024}_steps.zip").write_bytes(b"PK\x03\x04torn")
    (run / "checkpoints" / f"vecnormalize_{last + 1024}_steps.json").write_bytes(b"torn")
    assert main(["--resume", str(run), "--total-steps", str(last + 512)]) == 0
    out = capsys.readouterr().out
    assert f"model_{last + 1024}_steps.zip is unreadable" in out and f"from model_{last}_steps.zip" in out
    evals = [int(r["timesteps"]) for r in csv.DictReader((run / "eval.csv").open())]
    assert evals == sorted(set(evals)) and evals[-1] == last + 512
    from training.plot import monitor_episodes

    steps, _ = monitor_episodes(run)  # Fig. 2's x-axis: each step once, the killed segment's tail dropped
    assert np.all(np.diff(steps) > 0) and steps[-1] <= last + 512
    assert json.loads((run / "resume1.json").read_text())["from_steps"] == last
    # a checkpoint without its normaliser is refused unless told
    (run / "checkpoints" / f"model_{last + 1024}_steps.zip").unlink()
    newest = _ckpts(run)[-1]
    (run / "checkpoints" / newest.name.replace("model_", "vecnormalize_").replace(".zip", ".json")).unlink()
    with pytest.raises(UserError, match="--fresh-normalizer"):
        main(["--resume", str(run), "--total-steps", str(last + 1024)])
    assert main(["--resume", str(run), "--total-steps", str(last + 1024), "--fresh-normalizer"]) == 0


def test_user_errors_of_train_leave_nothing_behind(tmp_path):
    with pytest.raises(UserError, match="no config.json"):
        main(["--resume", str(tmp_path)])
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    run = tmp_path / "run"
    with pytest.raises(UserError, match="init-from"):
        main(["--preset", "smoke", "--run-dir", str(run), "--init-from", str(bad)])
    assert not run.exists()
    with pytest.raises(UserError, match="total-steps"):
        main(["--preset", "smoke", "--run-dir", str(run), "--total-steps", "0"])
    with pytest.raises(UserError, match="processes=3: must divide n_envs=2"):
        main(["--preset", "smoke", "--run-dir", str(run), "--processes", "3"])
    with pytest.raises(UserError, match="34 scenarios per process, at most 16"):
        main(["--preset", "smoke", "--run-dir", str(run), "--n-envs", "34", "--processes", "1"])
    with pytest.raises(UserError, match="n-minibatches 3: must divide the rollout of n-envs × n-steps = 512"):
        main(["--preset", "smoke", "--run-dir", str(run), "--n-minibatches", "3"])
    with pytest.raises(UserError, match="n-steps 0"):
        main(["--preset", "smoke", "--run-dir", str(run), "--n-steps", "0"])
    with pytest.raises(UserError, match="collision-penalty -1.0: must be from 0"):
        main(["--preset", "smoke", "--run-dir", str(run), "--collision-penalty", "-1"])
    assert not run.exists()


@pytest.mark.slow
def test_a_batched_policy_evaluates_and_a_subproc_run_resumes_batched(tmp_path):
    """A policy trained on the batched backend is evaluated by ``densesumo evaluate`` like any other; a run of
    the removed one-process-per-env backend is refused with what to do."""
    from densesumo.evaluation.cli import main as evaluate

    bat = tmp_path / "batched"
    assert main(["--preset", "smoke", "--run-dir", str(bat), "--total-steps", "512", "--processes", "1"]) == 0
    old = tmp_path / "old"
    old.mkdir()
    meta = json.loads((bat / "config.json").read_text())
    meta["config"]["backend"] = "subproc"
    (old / "config.json").write_text(json.dumps(meta))
    with pytest.raises(UserError, match="--backend batched"):
        main(["--resume", str(old)])
    cfg = json.loads((bat / "config.json").read_text())["config"]
    assert (cfg["backend"], cfg["processes"]) == ("batched", 1)
    out = tmp_path / "eval"
    assert evaluate(["--policies", f"ppo:{bat / 'model.zip'}", "--experiment", "custom", "--experiments", "E1",
                     "--drivers", "cooperative", "--n-vehicles", "15", "--gaps", "0.5", "--episodes", "2",
                     "--workers", "1", "--no-renders", "--quiet", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert len(rows) == 2 and all(r["outcome"] for r in rows)


@pytest.mark.slow
def test_the_local_worker_trains_and_validates_as_the_worker_processes_do(tmp_path):
    """``densesumo train``'s default (worker 0 in the trainer's process, validation then in a child process) and
    ``--no-local-worker`` (every worker a process, validation in the trainer's): the same episodes, weights and
    validation rows, bit for bit — validation never moves the rollouts' random streams, wherever it runs."""
    import torch as th
    from stable_baselines3 import PPO

    runs = {}
    for flag in ("--local-worker", "--no-local-worker"):
        run = tmp_path / flag.lstrip("-")
        # three rollouts of 512 steps with a validation after each: the last update's learning rate is not yet 0
        assert main(["--preset", "smoke", "--run-dir", str(run), "--total-steps", "1536", "--processes", "2",
                     "--eval-every", "512", flag]) == 0
        config = json.loads((run / "config.json").read_text())["config"]
        assert config["local_worker"] == (flag == "--local-worker")
        evals = [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader((run / "eval.csv").open())]
        with (run / "monitor.csv").open() as f:
            next(f)  # SB3's JSON header
            finished = [(r["r"], r["l"]) for r in csv.DictReader(f)]
        runs[flag] = PPO.load(run / "model.zip", device="cpu").policy.state_dict(), evals, finished
    (local, local_evals, local_eps), (pipes, pipes_evals, pipes_eps) = runs.values()
    assert len(local_evals) == 3 and local_evals == pipes_evals
    assert len(local_eps) >= 6 and local_eps == pipes_eps  # episodes after each validation included
    assert local.keys() == pipes.keys() and all(th.equal(local[k], pipes[k]) for k in local)


def test_the_fine_curriculum_preset_is_the_curriculum_preset_at_a_fifth_of_the_learning_rate():
    base, fine = PRESETS["curriculum"], PRESETS["curriculum-fine"]
    diff = {f.name for f in dataclasses.fields(fine) if getattr(fine, f.name) != getattr(base, f.name)}
    assert diff == {"preset", "learning_rate"} and fine.learning_rate == base.learning_rate / 5
    assert fine.lr_linear_decay and fine.curriculum == "fig4"


def test_the_stall_curriculum_preset_is_the_curriculum_preset_with_the_stall_rule_only():
    base, stall = PRESETS["curriculum"], PRESETS["curriculum-stall-on-stop"]
    diff = {f.name for f in dataclasses.fields(stall) if getattr(stall, f.name) != getattr(base, f.name)}
    assert diff == {"preset", "env"} and stall.env == {**base.env, "stall_on_stop_only": True}
    assert stall.env["stall_on_stop_only"] == PRESETS["e1-stall-on-stop"].env["stall_on_stop_only"]


def test_each_recipe_preset_is_the_paper_preset_with_its_one_named_change():
    assert RECIPES and set(RECIPES) < set(PRESETS)
    changed = {}
    for name in RECIPES:
        cfg, paper = PRESETS[name], PRESETS[base_preset(name)]
        assert cfg.preset == name
        fields = {f.name for f in dataclasses.fields(cfg)
                  if f.name != "preset" and getattr(cfg, f.name) != getattr(paper, f.name)}
        env = {k for k in cfg.env.keys() | paper.env.keys() if cfg.env.get(k) != paper.env.get(k)}
        changed[name] = (fields - {"env"}, env)
        DenseMergeEnv(**cfg.env).close()  # the env takes the recipe (and never starts SUMO for it)
        assert cfg.n_envs * cfg.n_steps == paper.n_envs * paper.n_steps  # the same data per update
    assert changed == {
        "e1-authors-success": (set(), {"success_offset_m"}),
        "e1-collision-200": (set(), {"collision_penalty"}),
        "e1-shield-trained": (set(), {"shield", "shield_penalty"}),
        "e1-courtesy": (set(), {"courtesy_cost"}),
        "e1-courtesy-5": (set(), {"courtesy_cost"}),
        "e1-low-entropy": ({"ent_coef"}, set()),
        "e1-constant-lr": ({"lr_linear_decay"}, set()),
        "e1-16-envs": ({"n_envs", "n_steps"}, set()),
        "e1-frame-history-3": ({"frame_history"}, set()),
        "e1-replay-failures": (set(), {"replay_failures"}),
        "e1-wide": ({"net_width"}, set()),
        "e1-wide-half-lr": ({"net_width", "learning_rate"}, set()),
        "e1-no-value-clip": ({"clip_range_vf"}, set()),
        "e1-shield-cost": (set(), {"shield", "shield_penalty", "shield_overrides"}),
        "e1-recurrent": ({"recurrent"}, set()),
        "e1-combined": ({"ent_coef", "clip_range_vf"}, {"success_offset_m"}),
        "e1-combined-courtesy": ({"ent_coef", "clip_range_vf"}, {"success_offset_m", "courtesy_cost"}),
        "e2-combined-courtesy": ({"ent_coef", "clip_range_vf"}, {"success_offset_m", "courtesy_cost"}),
        "e1-fractional-grid": (set(), {"occupancy"}),
        "e2-fractional-grid": (set(), {"occupancy"}),
        "e1-fractional-grid-collision-200": (set(), {"occupancy", "collision_penalty"}),
        "e1-stall-on-stop": (set(), {"stall_on_stop_only"}),
        "e2-stall-on-stop": (set(), {"stall_on_stop_only"}),
        "e2-stall-on-stop-courtesy": (set(), {"stall_on_stop_only", "courtesy_cost"}),
        "e1-stall-on-stop-fractional-grid": (set(), {"stall_on_stop_only", "occupancy"}),
        "e1-stall-on-stop-e2-episodes": ({"curriculum"}, {"stall_on_stop_only"}),
        "e1-stall-on-stop-collision-200": (set(), {"stall_on_stop_only", "collision_penalty"}),
    }
    # a follow-up: its base recipe with one more change
    assert PRESETS["e1-wide"].replace(preset="e1-wide-half-lr", learning_rate=1.25e-4) == PRESETS["e1-wide-half-lr"]
    # the combination: exactly its three rows' changes
    parts = ("e1-authors-success", "e1-low-entropy", "e1-no-value-clip")
    assert set().union(*(changed[n][0] for n in parts)) == changed["e1-combined"][0]
    assert PRESETS["e1-combined"].env == PRESETS["e1-authors-success"].env
    courteous = {**PRESETS["e1-combined"].env, "courtesy_cost": PRESETS["e1-courtesy"].env["courtesy_cost"]}
    want = PRESETS["e1-combined"].replace(preset="e1-combined-courtesy", env=courteous)
    assert want == PRESETS["e1-combined-courtesy"]
    # E1's recipe on E2: the same four changes on the paper-e2 preset (its stop-and-go drivers kept)
    assert base_preset("e2-combined-courtesy") == "paper-e2"
    e2 = {**PRESETS["paper-e2"].env, **{k: want.env[k] for k in ("success_offset_m", "courtesy_cost")}}
    assert PRESETS["e2-combined-courtesy"] == PRESETS["paper-e2"].replace(
        preset="e2-combined-courtesy", env=e2, ent_coef=want.ent_coef, clip_range_vf=want.clip_range_vf)
    courtesy = PRESETS["e1-courtesy"].env["courtesy_cost"]
    assert PRESETS["e2-stall-on-stop-courtesy"] == PRESETS["e2-stall-on-stop"].replace(  # one more change
        preset="e2-stall-on-stop-courtesy", env={**PRESETS["e2-stall-on-stop"].env, "courtesy_cost": courtesy})
    fraction = PRESETS["e1-fractional-grid"].env["occupancy"]
    assert PRESETS["e1-stall-on-stop-fractional-grid"] == PRESETS["e1-stall-on-stop"].replace(
        preset="e1-stall-on-stop-fractional-grid", env={**PRESETS["e1-stall-on-stop"].env, "occupancy": fraction})
    assert PRESETS["e1-stall-on-stop-e2-episodes"] == PRESETS["e1-stall-on-stop"].replace(  # E2's episodes too
        preset="e1-stall-on-stop-e2-episodes", curriculum="experiments")
    stall_200 = {**PRESETS["e1-stall-on-stop"].env, **PRESETS["e1-collision-200"].env}  # two rows' changes
    assert PRESETS["e1-stall-on-stop-collision-200"] == PRESETS["paper-e1"].replace(
        preset="e1-stall-on-stop-collision-200", env=stall_200)
    both = {**PRESETS["e1-fractional-grid"].env, **PRESETS["e1-collision-200"].env}  # two rows' changes at once
    assert PRESETS["e1-fractional-grid-collision-200"] == PRESETS["paper-e1"].replace(
        preset="e1-fractional-grid-collision-200", env=both)
    assert PRESETS["e2-fractional-grid"] == PRESETS["paper-e2"].replace(
        preset="e2-fractional-grid", env={**PRESETS["paper-e2"].env, "occupancy": fraction})


def test_a_policy_of_three_frames_starts_from_one_of_one_acting_as_it_did(tmp_path):
    import torch as th
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

    from densesumo.actor import BetaActor, FrameHistory, load_state
    from densesumo.policies import BetaPolicy
    from training.train import _initialise

    start = ROOT_MODELS / "paper-e1" / "model.zip"
    cfg = PRESETS["e1-frame-history-3"].replace(init_from=str(start))
    venv = VecFrameStack(DummyVecEnv([lambda: DenseMergeEnv(n_vehicles=15)]), 3,
                         channels_order={"grid": "first", "ego": "last"})
    try:
        model = PPO(BetaPolicy, venv, n_steps=64, batch_size=64, device="cpu")
        _initialise(model, start, cfg)
        narrow = BetaActor(load_state(start))
        wide = BetaActor({k: v.detach() for k, v in model.policy.state_dict().items()})
        frames = FrameHistory(3)
        env = venv.envs[0]
        obs, _ = env.reset(seed=11)
        for _ in range(30):
            a = narrow.act(obs)
            assert np.allclose(wide.act(frames.push({k: v[None] for k, v in obs.items()}))[0], a, atol=1e-6)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
        moments = model.policy.optimizer.state_dict()["state"]
        names = [n for n, _ in model.policy.named_parameters()]
        conv = moments[names.index("features_extractor.grid_net.0.weight")]  # (the pi extractor's)
        assert conv["exp_avg"].shape[1] == 12 and not conv["exp_avg"][:, :8].any() and conv["exp_avg"][:, 8:].any()
        v = conv["exp_avg_sq"]  # Adam's second moment of the new frames' weights: the old ones' mean, not 0
        assert th.allclose(v[:, :8], v[:, 8:].mean()) and not th.allclose(v[:, 8:], v[:, 8:].mean())
    finally:
        venv.close()
    narrow_cfg = PRESETS["paper-e1"].replace(init_from=str(tmp_path / "wide.zip"))
    model.save(tmp_path / "wide.zip")
    with pytest.raises(UserError, match="a policy of 3 frames; this run's policy sees 1"):
        _initialise(None, tmp_path / "wide.zip", narrow_cfg)


@pytest.mark.slow
def test_a_fractional_grid_policy_starts_from_the_papers_with_its_weights_and_carries_its_grid(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from densesumo.actor import BetaActor, load_state, occupancy_of
    from densesumo.policies import BetaPolicy, policy_widths
    from training.train import _initialise

    start = ROOT_MODELS / "paper-e1" / "model.zip"
    cfg = PRESETS["e1-fractional-grid"].replace(init_from=str(start))
    venv = DummyVecEnv([lambda: DenseMergeEnv(n_vehicles=15, occupancy="fraction")])
    try:
        model = PPO(BetaPolicy, venv, n_steps=64, batch_size=64, device="cpu",
                    policy_kwargs=policy_widths(1, cfg.env["occupancy"]))
        _initialise(model, start, cfg)
        state = {k: v.detach() for k, v in model.policy.state_dict().items()}
        old = load_state(start)
        assert occupancy_of(old) == "binary" and occupancy_of(state) == "fraction"
        assert all(np.array_equal(old[k].numpy(), state[k].numpy()) for k in old)  # the same weights, the mark added
        assert BetaActor(state).occupancy == "fraction" and BetaActor(old).occupancy == "binary"
        model.save(tmp_path / "fraction.zip")
    finally:
        venv.close()
    assert occupancy_of(load_state(tmp_path / "fraction.zip")) == "fraction"  # the mark is in every saved model
    with pytest.raises(UserError, match="fractional occupancy grid; this run's reads the paper's"):
        _initialise(None, tmp_path / "fraction.zip", PRESETS["paper-e1"].replace(init_from="x"))


@pytest.mark.slow
def test_a_fractional_grid_run_resumes_and_evaluates_on_its_own_grid(tmp_path):
    from densesumo.evaluation.cli import main as evaluate
    from densesumo.evaluation.policy import PPOPolicy, make_policy, occupancy, run_episode

    run = tmp_path / "fraction"
    cfg = PRESETS["smoke"].replace(env={**PRESETS["smoke"].env, "occupancy": "fraction"}, total_steps=512,
                                   checkpoint_every=256)
    train(cfg, run)
    assert main(["--resume", str(run), "--total-steps", "1024"]) == 0
    policy = PPOPolicy(run / "model.zip")
    assert policy.occupancy == "fraction" and occupancy(make_policy(f"shield:ppo:{run / 'model.zip'}")) == "fraction"
    out = tmp_path / "eval"
    assert evaluate(["--policies", f"ppo:{run / 'model.zip'}", "--experiment", "custom", "--experiments", "E1",
                     "--drivers", "cooperative", "--n-vehicles", "15", "--gaps", "0.5", "--episodes", "3",
                     "--workers", "1", "--no-renders", "--quiet", "--out", str(out)]) == 0
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    env = DenseMergeEnv(n_vehicles=15, drivers="cooperative", occupancy="fraction", end_rule="strict")
    try:  # each evaluated episode is the one the policy plays on its own grid
        for r in rows:
            info = run_episode(policy, env, int(r["seed"]))
            assert (r["outcome"], int(r["steps"])) == (str(info["outcome"]), info["steps"])
    finally:
        env.close()


def test_a_twice_as_wide_policy_starts_from_the_narrow_one_acting_and_valuing_as_it_did(tmp_path):
    import torch as th
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from densesumo.actor import BetaActor, load_state
    from densesumo.policies import BetaPolicy, policy_widths
    from training.train import _initialise

    start = ROOT_MODELS / "paper-e1" / "model.zip"
    venv = DummyVecEnv([lambda: DenseMergeEnv(n_vehicles=15)])
    try:
        def model(cfg):
            m = PPO(BetaPolicy, venv, n_steps=64, batch_size=64, device="cpu",
                    policy_kwargs=policy_widths(cfg.net_width))
            _initialise(m, start, cfg.replace(init_from=str(start)))
            return m

        narrow, wide = model(PRESETS["paper-e1"]), model(PRESETS["e1-wide"])
        state = {k: v.detach() for k, v in wide.policy.state_dict().items()}
        assert state["pi_features_extractor.grid_net.0.weight"].shape[0] == 64
        assert state["mlp_extractor.value_net.0.weight"].shape == (128, 128 + 9)
        actors = BetaActor(load_state(start)), BetaActor(state)
        env = venv.envs[0]
        obs, _ = env.reset(seed=11)
        for _ in range(30):
            a = actors[0].act(obs)
            assert np.allclose(actors[1].act(obs), a, atol=1e-6)
            batch = {k: th.as_tensor(v[None]) for k, v in obs.items()}
            with th.no_grad():
                assert th.allclose(wide.policy.predict_values(batch), narrow.policy.predict_values(batch), atol=1e-5)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
        moments = wide.policy.optimizer.state_dict()["state"]
        names = [n for n, _ in wide.policy.named_parameters()]
        conv = moments[names.index("features_extractor.grid_net.0.weight")]
        assert conv["exp_avg"].shape[0] == 64 and conv["exp_avg"][:32].any() and not conv["exp_avg"][32:].any()
        v = conv["exp_avg_sq"]  # the new units' second moment: the old ones' mean (their first steps as large)
        assert th.allclose(v[32:], v[:32].mean())
        head = moments[names.index("action_net.weight")]["exp_avg_sq"]  # old units reading new ones: the same
        assert th.allclose(head[:, 64:], head[:, :64].mean())
        wide.save(tmp_path / "wide.zip")
    finally:
        venv.close()
    with pytest.raises(UserError, match="wider than this run's"):
        _initialise(narrow, tmp_path / "wide.zip", PRESETS["paper-e1"])


def test_a_recurrent_policy_starts_from_a_feedforward_one_acting_valuing_and_moving_as_it_did(tmp_path):
    import io
    import zipfile

    import torch as th
    from sb3_contrib import RecurrentPPO
    from sb3_contrib.common.recurrent.type_aliases import RNNStates
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from densesumo.actor import ActorSession, BetaActor, load_state
    from densesumo.policies import BetaPolicy, RecurrentBetaPolicy
    from training.train import _initialise

    start = ROOT_MODELS / "paper-e1" / "model.zip"
    cfg = PRESETS["e1-recurrent"].replace(init_from=str(start))
    venv = DummyVecEnv([lambda: DenseMergeEnv(n_vehicles=15)])
    try:
        model = RecurrentPPO(RecurrentBetaPolicy, venv, n_steps=64, batch_size=64, device="cpu")
        _initialise(model, start, cfg)
        ff = PPO(BetaPolicy, venv, n_steps=64, batch_size=64, device="cpu")
        _initialise(ff, start, PRESETS["paper-e1"])
        session = ActorSession(BetaActor({k: v.detach() for k, v in model.policy.state_dict().items()}))
        narrow = BetaActor(load_state(start))
        env = venv.envs[0]
        obs, _ = env.reset(seed=11)
        shape = (1, 1, 73)
        states = RNNStates((th.zeros(shape), th.zeros(shape)), (th.zeros(shape), th.zeros(shape)))
        for t in range(30):
            a = narrow.act(obs)
            assert np.array_equal(session.act({k: v[None] for k, v in obs.items()})[0], a)
            batch = {k: th.as_tensor(v[None]) for k, v in obs.items()}
            with th.no_grad():
                value = model.policy.predict_values(batch, states.vf, th.tensor([float(t == 0)]))
                assert th.allclose(value, ff.policy.predict_values(batch), atol=1e-6)
            obs, _, term, trunc, _ = env.step(a)
            if term or trunc:
                break
        # Adam's moments: every old weight's under its name, the LSTMs' fresh (none yet)
        with zipfile.ZipFile(start) as z:
            saved = th.load(io.BytesIO(z.read("policy.optimizer.pth")), weights_only=True)["state"]
        old_names = [n for n, _ in ff.policy.named_parameters()]
        names = [n for n, _ in model.policy.named_parameters()]
        moments = model.policy.optimizer.state_dict()["state"]
        assert {names[i] for i in moments} == set(old_names)
        for i, n in enumerate(old_names):
            assert th.equal(moments[names.index(n)]["exp_avg_sq"], saved[i]["exp_avg_sq"]), n
        model.save(tmp_path / "recurrent.zip")
    finally:
        venv.close()
    with pytest.raises(UserError, match="a recurrent policy .*this run's is feedforward"):
        _initialise(ff, tmp_path / "recurrent.zip", PRESETS["paper-e1"])


@pytest.mark.slow
def test_a_recurrent_run_trains_resumes_and_evaluates_with_its_memory(tmp_path):
    from densesumo.evaluation.cli import main as evaluate
    from densesumo.evaluation.policy import PPOPolicy, make_policy

    run = tmp_path / "recurrent"
    init = str(ROOT_MODELS / "paper-e1" / "model.zip")
    train(PRESETS["smoke"].replace(recurrent=True, init_from=init, total_steps=512), run)
    assert json.loads((run / "config.json").read_text())["config"]["recurrent"] is True
    assert main(["--resume", str(run), "--total-steps", "1024"]) == 0
    policy = PPOPolicy(run / "model.zip")
    assert policy.actor.recurrent and policy.session is not None  # each slot's memory kept by its session
    out = tmp_path / "eval"
    assert evaluate(["--policies", f"ppo:{run / 'model.zip'}", "--experiment", "custom", "--experiments", "E1",
                     "--drivers", "cooperative", "--n-vehicles", "15", "--gaps", "0.5", "--episodes", "3",
                     "--workers", "1", "--no-renders", "--quiet", "--out", str(out)]) == 0
    assert len(list(csv.DictReader((out / "episodes.csv").open()))) == 3
    assert make_policy(f"ppo-ensemble:{init}+{run / 'model.zip'}").members[1].actor.recurrent


@pytest.mark.slow
def test_a_frame_history_run_of_a_wider_network_trains_resumes_and_evaluates_with_its_history(tmp_path):
    from densesumo.evaluation.cli import main as evaluate
    from densesumo.evaluation.policy import PPOPolicy

    run = tmp_path / "history"
    init = str(ROOT_MODELS / "paper-e1" / "model.zip")
    cfg = PRESETS["smoke"].replace(frame_history=2, net_width=2, init_from=init, total_steps=512)
    train(cfg, run)  # both widenings at once: the 1-frame paper network into a 2-frame one twice as wide
    config = json.loads((run / "config.json").read_text())["config"]
    assert (config["frame_history"], config["net_width"]) == (2, 2)
    assert main(["--resume", str(run), "--total-steps", "1024"]) == 0
    policy = PPOPolicy(run / "model.zip")
    assert policy.actor.history == 2 and policy.session is not None  # each slot's frames kept by its session
    assert policy.actor.conv.out_channels == 64
    out = tmp_path / "eval"
    assert evaluate(["--policies", f"ppo:{run / 'model.zip'}", "--experiment", "custom", "--experiments", "E1",
                     "--drivers", "cooperative", "--n-vehicles", "15", "--gaps", "0.5", "--episodes", "3",
                     "--workers", "1", "--no-renders", "--quiet", "--out", str(out)]) == 0
    assert len(list(csv.DictReader((out / "episodes.csv").open()))) == 3


@pytest.mark.slow
def test_training_with_the_shield_and_the_courtesy_term(tmp_path):
    run = tmp_path / "shielded"
    assert main(["--preset", "smoke", "--run-dir", str(run), "--total-steps", "512", "--shield",
                 "--courtesy-cost", "0.5", "--collision-penalty", "150"]) == 0
    env = json.loads((run / "config.json").read_text())["config"]["env"]
    assert env["shield"] is True and env["courtesy_cost"] == 0.5 and env["collision_penalty"] == 150.0
    assert (run / "model.zip").is_file()


def test_fig2_shows_the_mean_and_range_over_seeds(tmp_path, capsys):
    from training.plot import main as plot
    from training.plot import seed_band

    x, mean, lo, hi = seed_band([(np.array([0, 100]), np.array([0.0, 1.0])),
                                 (np.array([0, 50, 200]), np.array([0.5, 0.5, 0.5]))], points=3)
    assert list(x) == [0, 50, 100] and np.allclose(mean, [0.25, 0.5, 0.75])  # only the steps both reached
    assert np.allclose(lo, [0.0, 0.5, 0.5]) and np.allclose(hi, [0.5, 0.5, 1.0])
    for k, vals in enumerate(([0.2, 0.4, 0.6], [0.4, 0.6, 0.8])):
        run = tmp_path / f"s{k}"
        run.mkdir()
        rows = ["timesteps,success_rate,strict_success_rate"]
        rows += [f"{200000 * (i + 1)},{v + 0.1},{v}" for i, v in enumerate(vals)]
        (run / "eval.csv").write_text("\n".join(rows) + "\n")
    out = tmp_path / "fig.png"
    assert plot(["--metric", "strict", "--run", f"E1={tmp_path / 's0'}", "--run", f"E1={tmp_path / 's1'}",
                 "--level", "E1=0.905:paper", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
    assert "2 runs over 200000–600000 steps, last strict mean 0.700 (range 0.600–0.800)" in capsys.readouterr().out
    drawn = out.read_bytes()
    with pytest.raises(SystemExit):
        plot(["--metric", "strict", "--run", f"E1={tmp_path / 's0'}", "--out", str(out)])  # exists: needs --force
    assert out.read_bytes() == drawn
    assert plot(["--metric", "strict", "--run", f"E1={tmp_path / 's0'}", "--out", str(out), "--force"]) == 0
    assert out.read_bytes() != drawn
    with pytest.raises(SystemExit):
        plot(["--run", f"E1={tmp_path / 's0'}", "--level", "E9=0.5", "--out", str(out), "--force"])  # no such curve
    with pytest.raises(SystemExit):
        plot(["--metric", "strict", "--run", f"E1={tmp_path}", "--out", str(out), "--force"])  # not a run folder


@pytest.mark.slow
@pytest.mark.parametrize("group", [True, False], ids=["process-group", "main-process-only"])
def test_sigterm_stops_training_with_a_checkpoint_that_resumes(tmp_path, group):
    """A session that ends (SIGTERM to the run's process group) loses at most the rollout under way; a SIGTERM to
    the training process alone (its workers still running, a step maybe half received) ends it too."""
    import os
    import signal
    import subprocess
    import sys
    import time

    run = tmp_path / "run"
    code = ("import sys; from densesumo.cli import main; sys.exit(main(['train', '--preset', 'smoke', '--run-dir', "
            f"{str(run)!r}, '--total-steps', '1000000', '--checkpoint-every', '100000']))")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        deadline = time.time() + 240
        while time.time() < deadline and len((run / "progress.csv").read_text().splitlines()
                                             if (run / "progress.csv").exists() else []) < 3:
            time.sleep(0.5)
        if group:
            os.killpg(proc.pid, signal.SIGTERM)
        else:
            os.kill(proc.pid, signal.SIGTERM)
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert "interrupted: checkpoint at" in out, out[-2000:]
    assert proc.returncode == 143 and "stopped by SIGTERM" in out and "Traceback" not in out, out[-2000:]
    (ck,) = _ckpts(run)  # no periodic checkpoint before 100k steps: this one is the SIGTERM's
    steps = int(ck.stem.split("_")[1])
    assert steps > 0 and (run / "checkpoints" / f"vecnormalize_{steps}_steps.json").is_file()
    assert main(["--resume", str(run), "--total-steps", str(steps + 512)]) == 0


def test_init_from_finds_the_normaliser_saved_with_the_model(tmp_path):
    from training.train import normaliser_beside

    (tmp_path / "model.zip").write_bytes(b"")
    assert normaliser_beside(tmp_path / "model.zip") is None
    (tmp_path / "vecnormalize.pkl").write_bytes(b"")  # SB3's pickle, of a run before the JSON format
    assert normaliser_beside(tmp_path / "model.zip") == tmp_path / "vecnormalize.pkl"
    (tmp_path / "vecnormalize.json").write_bytes(b"")  # the JSON first
    assert normaliser_beside(tmp_path / "model.zip") == tmp_path / "vecnormalize.json"
    (tmp_path / "vecnormalize_1024_steps.json").write_bytes(b"")
    assert normaliser_beside(tmp_path / "model_1024_steps.zip") == tmp_path / "vecnormalize_1024_steps.json"
    assert normaliser_beside(tmp_path / "model_2048_steps.zip") is None


class _Payload:
    """Runs a shell command when unpickled (what a crafted model or normaliser file could do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        import os

        return os.system, (f"touch {self.marker}",)


def test_a_crafted_normaliser_is_refused_before_anything_in_it_runs(tmp_path):
    import pickle

    from densesumo.errors import UserError
    from training.safe_load import load_normaliser

    marker = tmp_path / "ran"
    evil = tmp_path / "vecnormalize.pkl"
    evil.write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(UserError, match="not a reward normaliser"):
        load_normaliser(evil, None)
    assert not marker.exists()


@pytest.mark.slow
def test_resume_never_unpickles_the_model_files_data(tmp_path, capsys):
    """A checkpoint whose ``data`` carries a pickled payload: in a value densesumo replaces (clip_range) it is never
    deserialized and the run resumes; in any other serialized value the resume is refused; no payload runs."""
    import base64
    import json
    import zipfile

    import cloudpickle

    run = tmp_path / "run"
    assert main(["--preset", "smoke", "--run-dir", str(run), "--total-steps", "1024"]) == 0
    ck = _ckpts(run)[-1]
    marker = tmp_path / "ran"
    blob = {":type:": "<class 'x'>", ":serialized:": base64.b64encode(cloudpickle.dumps(_Payload(marker))).decode()}

    def rewrite(key):
        with zipfile.ZipFile(ck) as z:
            entries = {n: z.read(n) for n in z.namelist()}
        data = json.loads(entries["data"])
        data[key] = blob
        entries["data"] = json.dumps(data).encode()
        with zipfile.ZipFile(ck, "w") as z:
            for n, b in entries.items():
                z.writestr(n, b)

    rewrite("clip_range")
    assert main(["--resume", str(run), "--total-steps", "1536"]) == 0
    assert not marker.exists()
    ck = _ckpts(run)[-1]
    rewrite("evil")
    capsys.readouterr()
    from densesumo.cli import main as cli

    assert cli(["train", "--resume", str(run), "--total-steps", "4096"]) == 2
    assert "pickled 'evil'" in capsys.readouterr().err and not marker.exists()


def test_resume_skips_a_checkpoint_with_corrupt_data_or_a_crafted_normaliser(tmp_path, capsys):
    """The newest checkpoint's normaliser carries a payload, the next one's data entry is corrupt: both are
    skipped (the payload never runs) and the resume point is the intact one before them."""
    import pickle
    import shutil
    import zipfile

    from training.train import resume_point

    ck = tmp_path / "checkpoints"
    ck.mkdir()
    norm = ROOT_MODELS / "paper-e1" / "vecnormalize.json"
    for steps, data in ((1024, b"{}"), (2048, b"{corrupt"), (3072, b"{}")):
        with zipfile.ZipFile(ck / f"model_{steps}_steps.zip", "w") as z:
            z.writestr("data", data)
            z.writestr("policy.pth", b"weights")
        shutil.copy(norm, ck / f"vecnormalize_{steps}_steps.json")
    (ck / "vecnormalize_3072_steps.json").unlink()  # the newest: SB3's pickle format, crafted
    marker = tmp_path / "ran"
    (ck / "vecnormalize_3072_steps.pkl").write_bytes(pickle.dumps(_Payload(marker)))
    model, got_norm, steps = resume_point(tmp_path)
    assert steps == 1024 and model.name == "model_1024_steps.zip" and got_norm is not None
    out = capsys.readouterr().out
    assert "vecnormalize_3072_steps.pkl is unreadable" in out and "corrupt data entry" in out
    assert not marker.exists()


def _norm_venv():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from densesumo.env import DenseMergeEnv

    return DummyVecEnv([DenseMergeEnv])  # its spaces only: never reset


def test_the_json_normaliser_is_the_pickled_one_exactly(tmp_path):
    """A normaliser written as JSON reads back with every statistic bit-equal and normalises rewards identically;
    a pickle converted by the tool gives the same."""
    from stable_baselines3.common.vec_env import VecNormalize

    from training.safe_load import load_normaliser, save_normaliser

    norm = VecNormalize(_norm_venv(), norm_obs=False, norm_reward=True, gamma=0.995, clip_reward=10.0)
    rng = np.random.default_rng(0)
    for _ in range(50):
        norm.ret_rms.update(rng.normal(3.0, 20.0, size=(1,)) * np.pi)
    save_normaliser(norm, tmp_path / "vecnormalize.json")
    back = load_normaliser(tmp_path / "vecnormalize.json", _norm_venv())
    assert (back.ret_rms.mean, back.ret_rms.var, back.ret_rms.count) == (
        norm.ret_rms.mean, norm.ret_rms.var, norm.ret_rms.count)
    assert (back.gamma, back.clip_reward, back.norm_obs, back.norm_reward, back.training) == (0.995, 10.0, False,
                                                                                               True, True)
    r = rng.normal(0, 30, size=64)
    assert np.array_equal(back.normalize_reward(r), norm.normalize_reward(r))
    norm.save(str(tmp_path / "sb3.pkl"))  # SB3's own pickle, converted by the tool
    import subprocess
    import sys

    tool = REPO_ROOT / "tools" / "convert_normaliser.py"
    out = subprocess.run([sys.executable, str(tool), str(tmp_path / "sb3.pkl")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert json.loads((tmp_path / "sb3.json").read_text()) == json.loads((tmp_path / "vecnormalize.json").read_text())


@pytest.mark.parametrize("text, why", [
    ("{", "Expecting"), ('{"format": "other"}', "not densesumo-normaliser/1"),
    ('{"format": "densesumo-normaliser/1"}', "norm_obs"),
])
def test_a_bad_json_normaliser_is_one_clear_error(tmp_path, text, why):
    from densesumo.errors import UserError
    from training.safe_load import load_normaliser

    (tmp_path / "n.json").write_text(text)
    with pytest.raises(UserError, match=why):
        load_normaliser(tmp_path / "n.json", None)


def test_shipped_models_carry_no_pickle():
    """Every shipped model's normaliser is JSON; no .pkl ships."""
    assert not list(ROOT_MODELS.rglob("*.pkl"))
    for model in ROOT_MODELS.rglob("model.zip"):
        assert (model.parent / "vecnormalize.json").is_file(), model


def test_widening_a_log_header_is_atomic(tmp_path, monkeypatch):
    """A log whose header gains a column is rewritten whole: a failure mid-write (here: the disk refuses the
    flush) leaves every earlier row in place."""
    import os

    from training.train import _append_row

    log = tmp_path / "eval.csv"
    for k in range(5):
        _append_row(log, {"timesteps": k, "success_rate": 0.5})
    before = log.read_text()

    def refuse(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", refuse)
    with pytest.raises(OSError, match="disk full"):
        _append_row(log, {"timesteps": 5, "success_rate": 0.5, "strict_success_rate": 0.4})
    assert log.read_text() == before
    monkeypatch.undo()
    _append_row(log, {"timesteps": 5, "success_rate": 0.5, "strict_success_rate": 0.4})
    rows = list(csv.DictReader(log.open()))
    assert [r["timesteps"] for r in rows] == ["0", "1", "2", "3", "4", "5"] and rows[-1]["strict_success_rate"] == "0.4"


def test_every_preset_says_what_it_is_and_the_trainer_lists_them(capsys):
    from training.presets import description
    from training.train import main

    assert all(description(name) for name in PRESETS)
    assert description("no-such-preset") == ""
    assert main(["--list-presets"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == sorted(PRESETS)
    assert any(line.startswith("e1-wide-half-lr") and "half the learning rate" in line for line in lines)
