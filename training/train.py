"""``densesumo train``: PPO with the Beta policy on DenseMerge-v0 (docs/benchmark.md, "PPO").

    densesumo train --preset paper-e1                    # new run in runs/paper-e1-<time>/
    densesumo train --resume runs/paper-e1-20261214-1800 # continue from its latest checkpoint
    densesumo train --preset smoke --run-dir /tmp/smoke  # seconds

A run folder holds config.json (every setting, the seed, the git commit, package versions), TensorBoard
events, progress.csv, monitor.csv (resume<k>.monitor.csv for each resumed segment), eval.csv, checkpoints/ and at the
end model.zip + vecnormalize.json. An existing run folder is never overwritten.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import io
import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from densesumo import BENCHMARK_VERSION
from densesumo.atomic import write_text
from densesumo.errors import Stopped, UserError
from densesumo.evaluation.lock import FolderLock
from densesumo.paths import locate, output_root
from densesumo.provenance import git_commit, package_versions
from training.presets import PRESETS, TrainConfig, description
from training.safe_load import (
    NORMALISER_SUFFIXES,
    check_normaliser,
    load_normaliser,
    ppo_custom_objects,
    save_normaliser,
)

BACKENDS = ("batched", "ray")


def build_vec_env(cfg: TrainConfig):
    if cfg.backend == "batched":
        from densesumo.sb3 import BatchedVecEnv

        return BatchedVecEnv(cfg.n_envs, dict(cfg.env, curriculum=cfg.curriculum), processes=cfg.processes,
                             local_worker=cfg.local_worker)
    if cfg.backend == "ray":
        from densesumo.sb3 import RayVecEnv

        return RayVecEnv(cfg.n_envs, dict(cfg.env, curriculum=cfg.curriculum), actors=cfg.processes,
                         address=cfg.address or None)
    raise UserError(f"backend {cfg.backend!r}: must be one of {', '.join(BACKENDS)}")


def evaluate_policy_success(model, env_kwargs: dict[str, Any], seeds: list[int], slots: int = 16) -> dict[str, float]:
    """Deterministic episodes of ``model``'s policy (the Beta mean) on fixed seeds: on the batched core
    (``densesumo.evaluation.runner.BatchRunner``'s way, K slots of one SUMO), each episode run as evaluation runs
    it, until the strict rule ends it, every rule decided from the one run. In this process, or in a child process
    where this one's libsumo is taken (the batched backend's local worker); the numbers are the same.
    ``success_rate`` is the paper rule's, ``strict_success_rate`` the strict rule's."""
    from densesumo.sim import libsumo_in_use

    state = {k: v.detach().cpu() for k, v in model.policy.state_dict().items()}
    if not libsumo_in_use():
        with _random_streams_kept():  # (building the actor's layers draws torch's global stream: the rollouts'
            return _validate(state, env_kwargs, seeds, slots)  # actions must not depend on where validation ran)
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1, mp_context=mp.get_context("forkserver")) as pool:
        return pool.submit(_validate_in_child, state, env_kwargs, list(seeds), slots).result()


@contextlib.contextmanager
def _random_streams_kept():
    """Restore torch's, numpy's and Python's global random streams after the block, as if it never ran."""
    import random

    import torch as th

    # (numpy's legacy global stream: SB3 draws its minibatches from it)
    saved = th.random.get_rng_state(), np.random.get_state(), random.getstate()  # noqa: NPY002
    try:
        yield
    finally:
        th.random.set_rng_state(saved[0])
        np.random.set_state(saved[1])  # noqa: NPY002
        random.setstate(saved[2])


def _validate_in_child(*args) -> dict[str, float]:
    """:func:`_validate` in a child process, on one thread (the trainer's process holds the other core)."""
    import torch as th

    th.set_num_threads(1)
    return _validate(*args)


def _validate(state: dict[str, Any], env_kwargs: dict[str, Any], seeds: list[int], slots: int) -> dict[str, float]:
    """:func:`evaluate_policy_success` of the policy with these weights, in this process."""
    from densesumo.actor import BetaActor
    from densesumo.rollout import SlotRollout

    actor = BetaActor(state)
    k = max(1, min(slots, len(seeds)))
    infos = []
    with SlotRollout(k, **{**env_kwargs, "end_rule": "strict", "control": "jerk"}) as roll:
        for _, info in roll.run(seeds, ActorDriver(actor, k)):
            infos.append(info)
    n = len(infos)
    res = {"success_rate": sum(bool(i["paper_success"]) for i in infos) / n, "n": n}
    merge = [i["time_to_merge"] for i in infos if i["paper_success"]]
    res["time_to_merge"] = float(np.mean(merge)) if merge else float("nan")
    for o in ("collision", "deadend", "offroad", "timeout"):
        res[o] = sum(i["outcome"] == o for i in infos) / n
    res["strict_success_rate"] = sum(bool(i["strict_success"]) for i in infos) / n
    res["authors_success_rate"] = sum(bool(i["authors_success"]) for i in infos) / n
    return res


class ActorDriver:
    """The deterministic actor in every slot (one batched forward pass per step), each slot's past (its last
    frames, its LSTM memory) kept for a policy with memory."""

    def __init__(self, actor, slots: int) -> None:
        from densesumo.actor import ActorSession

        self.session = ActorSession(actor, slots)

    def start(self, slot, seed, obs, env) -> None:
        self.session.start(slot)

    def actions(self, obs, envs):
        return self.session.act(obs)

    def observe(self, slot, obs, reward, done, info, env) -> bool:
        return False

    def finish(self, slot, seed, info, env) -> dict:
        return info


def _append_row(path: Path, row: dict[str, Any]) -> None:
    """Append ``row`` to a CSV log, widening an older file's header (empty cells) if it lacks a column."""
    rows: list[dict[str, str]] = []
    header = list(row)
    if path.exists():
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            old = list(reader.fieldnames or [])
            if old != header:
                rows = list(reader)
                header = old + [k for k in row if k not in old]
    if rows or not path.exists():  # a new or widened header: the whole file, replaced atomically
        buf = io.StringIO(newline="")
        w = csv.DictWriter(buf, header, restval="")
        w.writeheader()
        w.writerows(rows)
        write_text(path, buf.getvalue())
    with path.open("a", newline="") as f:
        csv.DictWriter(f, header, restval="").writerow(row)


def normaliser_beside(model: Path) -> Path | None:
    """The reward normaliser saved with ``model``: ``vecnormalize.json`` beside a final ``model.zip``, or
    ``vecnormalize_<N>_steps.json`` beside a checkpoint ``model_<N>_steps.zip`` (or ``.pkl``, SB3's pickle of
    runs before the JSON format, read allow-listed); None if there is none."""
    stem = model.stem.replace("model_", "vecnormalize_") if model.name.startswith("model_") else "vecnormalize"
    for suffix in NORMALISER_SUFFIXES:
        path = model.parent / f"{stem}{suffix}"
        if path.is_file():
            return path
    return None


def save_checkpoint(model, run_dir: Path, final: bool = False) -> Path:
    """Save ``model`` and its reward normaliser: ``checkpoints/model_<N>_steps.zip`` +
    ``vecnormalize_<N>_steps.json``, or (``final``) ``model.zip`` + ``vecnormalize.json``; returns the model's
    path."""
    folder, name = (run_dir, "") if final else (run_dir / "checkpoints", f"_{model.num_timesteps}_steps")
    folder.mkdir(exist_ok=True)
    model.save(folder / f"model{name}.zip")
    norm = model.get_vec_normalize_env()
    if norm is not None:
        save_normaliser(norm, folder / f"vecnormalize{name}.json")
    return folder / f"model{name}.zip"


KEEP_CHECKPOINTS = 3
"""Checkpoints a run keeps on disk, newest first; only the newest is committed for an unfinished run."""


def _checkpoints(run_dir: Path) -> list[tuple[Path, Path, int]]:
    """(model, normaliser, steps) of every checkpoint, newest first."""
    found = []
    for model in (run_dir / "checkpoints").glob("model_*_steps.zip"):
        try:
            steps = int(model.stem.split("_")[1])
        except (IndexError, ValueError):
            continue
        norm = normaliser_beside(model) or run_dir / "checkpoints" / f"vecnormalize_{steps}_steps.json"
        found.append((model, norm, steps))
    return sorted(found, key=lambda c: -c[2])


def _model_problem(model: Path) -> str | None:
    """Why ``model`` is not a readable SB3 model.zip (torn, or something else), or None."""
    import zipfile

    try:
        with zipfile.ZipFile(model) as z:
            if z.testzip() is not None or "policy.pth" not in z.namelist() or "data" not in z.namelist():
                return f"{model.name} is damaged"
            json.loads(z.read("data"))  # only parsed: its pickled values are never loaded (training/safe_load.py)
    except (OSError, zipfile.BadZipFile) as exc:
        return f"{model.name} is unreadable ({exc})"
    except ValueError as exc:
        return f"{model.name} has a corrupt data entry ({exc})"
    return None


def _normaliser_problem(norm: Path) -> str | None:
    try:
        check_normaliser(norm)  # JSON, or an allow-listed pickle: a crafted file is refused, not run
    except UserError as exc:
        return f"{norm.name} is unreadable ({exc})"
    return None


def resume_point(run_dir: Path, fresh_normalizer: bool = False) -> tuple[Path, Path | None, int]:
    """The newest intact checkpoint of ``run_dir`` (saying which ones it skipped, and why)."""
    ckpts = _checkpoints(run_dir)
    if not ckpts:
        raise UserError(f"{run_dir}: no checkpoint to resume from (checkpoints/model_*_steps.zip)")
    for model, norm, steps in ckpts:
        why = _model_problem(model) or (_normaliser_problem(norm) if norm.exists() else None)
        if why is not None:
            print(f"note: {why}; trying the previous checkpoint", flush=True)
            continue
        if not norm.exists():
            if not fresh_normalizer:
                raise UserError(f"{run_dir}: checkpoint {model.name} has no reward normaliser ({norm.name}); "
                                f"resume with --fresh-normalizer to start a new one")
            print(f"note: {norm.name} is missing: a fresh reward normaliser (--fresh-normalizer)", flush=True)
            return model, None, steps
        return model, norm, steps
    raise UserError(f"{run_dir}: every checkpoint is damaged; nothing to resume from")


def _trim_csv(path: Path, step_column: str, max_step: int) -> None:
    """Drop the rows of ``path`` logged past ``max_step`` (a killed segment, redone after a resume)."""
    if not path.exists():
        return
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows or step_column not in rows[0]:
        return
    k = rows[0].index(step_column)
    keep = [r for r in rows[1:] if len(r) == len(rows[0]) and r[k] and float(r[k]) <= max_step]
    buf = io.StringIO(newline="")
    csv.writer(buf).writerows([rows[0], *keep])
    write_text(path, buf.getvalue())  # a kill mid-trim leaves the old log whole


def _appending_csv(path: Path):
    """SB3's CSV log, but continuing an existing file (SB3's own opens it with "w" and truncates it)."""
    from stable_baselines3.common.logger import CSVOutputFormat

    class AppendingCSV(CSVOutputFormat):
        def __init__(self, filename: str) -> None:  # noqa: D107 - SB3 interface
            header: list[str] = []
            if Path(filename).exists():
                with open(filename, newline="") as f:
                    header = next(csv.reader(f), [])
            # SB3 rewrites the file from its start when new keys appear: "r+"/"w+", never "a"
            self.file = open(filename, "r+" if header else "w+")  # noqa: SIM115 - closed by the logger
            self.file.seek(0, 2)
            self.keys = header
            self.separator = ","
            self.quotechar = '"'

    return AppendingCSV(str(path))


def make_callback(cfg: TrainConfig, run_dir: Path):
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback

    from densesumo.seeds import validation_seeds

    class RunCallback(BaseCallback):
        """Checkpoints (model + normaliser) every K steps; success rate on fixed seeds every M steps."""

        def __init__(self) -> None:
            super().__init__()
            self.next_ckpt = self.next_eval = 0
            self.t0 = time.time()

        def _on_rollout_start(self) -> None:
            if cfg.update_threads > 1:
                th.set_num_threads(1)  # collecting: the env workers use the cores

        def _on_rollout_end(self) -> None:
            if cfg.update_threads > 1:
                th.set_num_threads(cfg.update_threads)  # the PPO update: the env workers wait

        def _on_training_start(self) -> None:
            n = self.model.num_timesteps
            self.next_ckpt = (n // cfg.checkpoint_every + 1) * cfg.checkpoint_every
            self.next_eval = (n // cfg.eval_every + 1) * cfg.eval_every

        def _on_step(self) -> bool:
            n = self.model.num_timesteps
            if n >= self.next_eval:
                self.next_eval += cfg.eval_every
                # evaluation's rules (paper, strict, authors' from one run), not the training hold rule
                env_kwargs = {k: v for k, v in cfg.env.items() if not k.startswith("success_")}
                env_kwargs["drivers"] = cfg.eval_drivers
                # validation seeds: disjoint from the evaluation seeds of the tables (model selection)
                res = evaluate_policy_success(self.model, env_kwargs, validation_seeds(cfg.eval_episodes))
                for k, v in res.items():
                    self.logger.record(f"eval/{k}", v)
                _append_row(run_dir / "eval.csv", {"timesteps": n, "wall_s": round(time.time() - self.t0, 1), **res})
                print(f"[eval] {n} steps: success {res['success_rate']:.0%} (strict {res['strict_success_rate']:.0%}) "
                      f"(collision {res['collision']:.0%}, deadend {res['deadend']:.0%}, "
                      f"offroad {res['offroad']:.0%}, timeout {res['timeout']:.0%})", flush=True)
            if n >= self.next_ckpt:
                self.next_ckpt += cfg.checkpoint_every
                ck = save_checkpoint(self.model, run_dir).parent
                # the newest few are enough to resume (a torn newest one falls back to the one before)
                for model, _, steps in _checkpoints(run_dir)[KEEP_CHECKPOINTS:]:
                    model.unlink(missing_ok=True)
                    for suffix in NORMALISER_SUFFIXES:
                        (ck / f"vecnormalize_{steps}_steps{suffix}").unlink(missing_ok=True)
            return True

    return RunCallback()


def _checkpoint_on_sigterm():
    """Make SIGTERM (``kill``, a session ending) stop training like Ctrl-C: with a checkpoint, resumable.
    Returns the previous handler (None off the main thread, where signals cannot be handled)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def stop(signum, frame):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not tear the checkpoint being written
        raise Stopped(signum)

    return signal.signal(signal.SIGTERM, stop)


def train(cfg: TrainConfig, run_dir: Path, resume: bool = False, progress: bool | None = None,
          fresh_normalizer: bool = False) -> Path:
    """Train (or resume) into ``run_dir``, holding its lock; returns the final model path."""
    if cfg.init_from and not resume:
        why = _model_problem(Path(cfg.init_from)) if Path(cfg.init_from).is_file() else "no such file"
        if why is not None:  # checked before the run folder exists, so a bad file leaves nothing behind
            raise UserError(f"--init-from {cfg.init_from}: not a readable model.zip ({why})")
    if run_dir.exists() and not run_dir.is_dir():
        raise UserError(f"--run-dir {run_dir}: is a file, not a folder; choose a folder")
    if not resume and run_dir.exists() and any(p.name != ".lock" for p in run_dir.iterdir()):
        raise FileExistsError(f"run folder {run_dir} exists and is not empty: choose another --run-dir "
                              f"or --resume it")
    run_dir.mkdir(parents=True, exist_ok=True)
    with FolderLock(run_dir, "densesumo train", "--run-dir"):  # a second train of this folder is refused
        return _train(cfg, run_dir, resume, progress, fresh_normalizer)


def _train(cfg: TrainConfig, run_dir: Path, resume: bool, progress: bool | None, fresh_normalizer: bool) -> Path:
    import torch as th
    from sb3_contrib import RecurrentPPO
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecFrameStack, VecMonitor, VecNormalize

    from densesumo.policies import BetaPolicy, RecurrentBetaPolicy, count_parameters, policy_widths
    from densesumo.sb3 import BackendLost

    th.set_num_threads(1)
    if resume:
        found = resume_point(run_dir, fresh_normalizer)
        # the killed segment's rows past the checkpoint are redone: drop them from the logs
        _trim_csv(run_dir / "progress.csv", "time/total_timesteps", found[2])
        _trim_csv(run_dir / "eval.csv", "timesteps", found[2])
    else:
        meta = {"config": dataclasses.asdict(cfg), "benchmark_version": BENCHMARK_VERSION, "git_commit": git_commit(),
                "packages": package_versions(),
                "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "command": sys.argv}
        write_text(run_dir / "config.json", json.dumps(meta, indent=2))

    segment = len(list(run_dir.glob("*monitor.csv")))
    venv = build_vec_env(cfg)
    venv.seed(cfg.seed + 7919 * segment)  # a resumed segment gets fresh training episodes, the same on a rerun
    venv = VecMonitor(venv, str(run_dir / ("monitor.csv" if segment == 0 else f"resume{segment}.monitor.csv")),
                      info_keywords=("is_success", "time_to_merge"))
    if cfg.frame_history > 1:  # the grid's channels and the ego vector stacked, oldest first (densesumo.actor)
        venv = VecFrameStack(venv, cfg.frame_history, channels_order={"grid": "first", "ego": "last"})
    lr = cfg.learning_rate
    schedule = (lambda p: lr * p) if cfg.lr_linear_decay else lr
    batch = cfg.n_envs * cfg.n_steps // cfg.n_minibatches
    algo, policy_class = (RecurrentPPO, RecurrentBetaPolicy) if cfg.recurrent else (PPO, BetaPolicy)
    if resume:
        model_path, norm_path, steps = found
        venv = load_normaliser(norm_path, venv) if norm_path is not None else VecNormalize(
            venv, norm_obs=cfg.normalize_obs, norm_reward=cfg.normalize_reward, gamma=cfg.gamma, clip_reward=10.0)
        known = {"learning_rate": schedule, "lr_schedule": schedule, "policy_class": policy_class,
                 "observation_space": venv.observation_space, "action_space": venv.action_space,
                 "clip_range": cfg.clip_range, "clip_range_vf": cfg.clip_range_vf}
        model = algo.load(model_path, env=venv, device=cfg.device, custom_objects=ppo_custom_objects(model_path, known))
        print(f"resuming {run_dir} from {model_path.name} ({steps} steps)")
        write_text(run_dir / f"resume{segment}.json", json.dumps(
            {"from_steps": steps, "checkpoint": model_path.name, "benchmark_version": BENCHMARK_VERSION,
             "backend": cfg.backend, "local_worker": cfg.local_worker, "started": time.strftime("%Y-%m-%dT%H:%M:%S")}))
    else:
        start_norm = normaliser_beside(Path(cfg.init_from)) if cfg.init_from else None
        if start_norm is not None:
            # the reward scale the initial policy's critic was trained on: a fresh normaliser would rescale the
            # returns under a critic whose updates are clipped to 0.1 (clip_range_vf), and the early updates
            # would pull the policy with mis-scaled advantages
            venv = load_normaliser(start_norm, venv)
            venv.training, venv.norm_reward, venv.norm_obs = True, cfg.normalize_reward, cfg.normalize_obs
            print(f"reward normaliser from {start_norm}")
        else:
            venv = VecNormalize(venv, norm_obs=cfg.normalize_obs, norm_reward=cfg.normalize_reward,
                                gamma=cfg.gamma, clip_reward=10.0)
        model = algo(
            policy_class, venv, learning_rate=schedule, n_steps=cfg.n_steps, batch_size=batch,
            n_epochs=cfg.n_epochs, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range,
            clip_range_vf=cfg.clip_range_vf, ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef,
            max_grad_norm=cfg.max_grad_norm, seed=cfg.seed, device=cfg.device,
            policy_kwargs=dict(optimizer_kwargs=dict(eps=cfg.adam_eps),
                               **policy_widths(cfg.net_width, cfg.env.get("occupancy", "binary"))), verbose=0,
        )
        if cfg.init_from:
            _initialise(model, Path(cfg.init_from), cfg)
            print(f"initialised from {cfg.init_from}")
        print(f"policy parameters: {count_parameters(model.policy)}")
    on_tty = sys.stdout.isatty() if progress is None else progress
    fmt = ["tensorboard"] + (["log"] if on_tty else ["stdout"])
    logger = configure(str(run_dir), fmt)
    logger.output_formats.append(_appending_csv(run_dir / "progress.csv"))  # resume appends, never truncates
    model.set_logger(logger)
    remaining = cfg.total_steps - model.num_timesteps
    t0, n0 = time.time(), model.num_timesteps
    interrupted: BaseException | None = None
    previous = _checkpoint_on_sigterm()
    try:
        if remaining > 0:
            model.learn(remaining, callback=make_callback(cfg, run_dir), reset_num_timesteps=False,
                        progress_bar=on_tty)
    except (KeyboardInterrupt, BackendLost) as exc:  # Ctrl-C, SIGTERM, a Ray cluster gone: keep what was learnt
        interrupted = exc                               # as a checkpoint, resumable
        save_checkpoint(model, run_dir)
        print(f"interrupted: checkpoint at {model.num_timesteps} steps; continue with --resume {run_dir}")
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        rate = (model.num_timesteps - n0) / max(time.time() - t0, 1e-9)
        print(f"{model.num_timesteps} steps, {rate:.0f} env steps/s this segment")
        venv.close()
    if interrupted is not None:
        raise interrupted  # after the checkpoint: exit 130 (Ctrl-C), 143 (SIGTERM) or 2 (the Ray cluster gone)
    return save_checkpoint(model, run_dir, final=True)


def _initialise(model, path: Path, cfg: TrainConfig) -> None:
    """Start ``model`` from the weights (and the optimizer's moments) of the model at ``path``; a policy of fewer
    frames is widened to ``cfg.frame_history`` (``densesumo.policies.widen_history``), a narrower network to this
    run's widths (``densesumo.policies.widen_layers``), a feedforward one given this run's LSTM at zero
    (``densesumo.policies.recurrent_from``): either way it acts as before."""
    import io
    import zipfile

    import torch as th

    from densesumo.actor import OCCUPANCY_MARK, load_state, occupancy_of
    from densesumo.policies import frames_of, is_recurrent, recurrent_from, widen_history, widen_layers

    state = load_state(path)
    frames = frames_of(state)
    if frames > cfg.frame_history:
        raise UserError(f"--init-from {path}: a policy of {frames} frames; this run's policy sees "
                        f"{cfg.frame_history}")
    if is_recurrent(state) and not cfg.recurrent:
        raise UserError(f"--init-from {path}: a recurrent policy (an LSTM); this run's is feedforward (a recurrent "
                        f"preset such as e1-recurrent continues it)")
    grow = cfg.recurrent and not is_recurrent(state)  # a feedforward policy into this run's recurrent one

    def added(name: str) -> bool:
        return grow and name.startswith(("lstm_actor.", "lstm_critic."))

    if occupancy_of(state) == "fraction" and cfg.env.get("occupancy", "binary") != "fraction":
        raise UserError(f"--init-from {path}: a policy of the fractional occupancy grid; this run's reads the "
                        f"paper's (a preset such as e1-fractional-grid continues it)")
    target = {k: v.detach() for k, v in model.policy.state_dict().items()}
    grow_mark = occupancy_of(state) != occupancy_of(target)
    if grow_mark:  # a policy of the paper's grid into this run's fractional one: the same weights, the mark added
        state = {**state, **{k: v for k, v in target.items() if k.endswith(OCCUPANCY_MARK)}}
    if state.keys() != {k for k in target if not added(k)}:
        raise UserError(f"--init-from {path}: its layers are not this run's policy's")
    if not grow and not grow_mark and frames == cfg.frame_history and all(
            state[k].shape == t.shape for k, t in target.items()):
        model.set_parameters(str(path), exact_match=True, device=cfg.device)
        return

    def widened(tensors: dict[str, th.Tensor], like: dict[str, th.Tensor]) -> dict[str, th.Tensor]:
        try:
            out = widen_layers(widen_history(tensors, cfg.frame_history, frames),
                               {k: v for k, v in like.items() if not added(k)}, cfg.frame_history)
        except ValueError as exc:
            raise UserError(f"--init-from {path}: a network wider than this run's (net_width "
                            f"{cfg.net_width}): {exc}") from None
        return recurrent_from(out, like) if grow else out

    model.policy.load_state_dict(widened(state, target))
    with zipfile.ZipFile(path) as z:  # Adam's moments, widened as the weights (weights only: nothing runs)
        if "policy.optimizer.pth" not in z.namelist():
            return
        opt = th.load(io.BytesIO(z.read("policy.optimizer.pth")), map_location="cpu", weights_only=True)
    order = [n for n, _ in model.policy.named_parameters()]  # the old model's are these in order, less an added LSTM
    names = {i: n for i, n in enumerate(n for n in order if not added(n)) if i in opt["state"]}
    zeros = {n: th.zeros_like(target[n]) for n in names.values()}
    old = widened({n: th.ones_like(opt["state"][i]["exp_avg"]) for i, n in names.items()}, zeros)  # 1: a weight's own
    for key in ("exp_avg", "exp_avg_sq"):
        moments = widened({n: opt["state"][i][key] for i, n in names.items()}, zeros)
        for i, n in names.items():
            m, mask = moments[n], old[n].bool()
            if key == "exp_avg_sq" and not mask.all():
                # the added weights' second moment: their tensor's old mean, not 0. The step count is the old
                # weights' (no bias correction left), so from 0 the added weights' first steps would be 3-6 times
                # the learning rate (m / sqrt(v) from 0.1 g / sqrt(0.001 g^2) up), and the wider policy would jump
                m = th.where(mask, m, m[mask].mean())
            opt["state"][i][key] = m
    if grow:  # the old parameters' moments under their new positions; an added LSTM's start fresh (Adam's own)
        opt["state"] = {order.index(n): opt["state"][i] for i, n in names.items()}
        (group,) = opt["param_groups"]
        group["params"] = list(range(len(order)))
    model.policy.optimizer.load_state_dict(opt)


def _check_split(cfg: TrainConfig) -> None:
    """Refuse a backend or a split that cannot be made (before the run folder exists)."""
    if (cfg.n_envs * cfg.n_steps) % cfg.n_minibatches:
        raise UserError(f"--n-minibatches {cfg.n_minibatches}: must divide the rollout of n-envs × n-steps = "
                        f"{cfg.n_envs * cfg.n_steps} samples")
    if cfg.backend not in BACKENDS:
        raise UserError(f"backend {cfg.backend!r}: must be one of {', '.join(BACKENDS)} (the one-process-per-env "
                        f"'subproc' backend is gone: resume such a run with --backend batched)")
    if cfg.backend in ("batched", "ray"):
        from densesumo.sb3 import split_envs

        try:
            split_envs(cfg.n_envs, cfg.processes)
        except ValueError as exc:
            what = "--actors" if cfg.backend == "ray" else "--processes"
            raise UserError(f"{what}/--n-envs: {exc}") from None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="densesumo train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", choices=sorted(PRESETS), default="paper-e1", help="see --list-presets")
    p.add_argument("--list-presets", action="store_true", help="print each preset and what it is, and exit")
    p.add_argument("--run-dir", type=Path, help="run folder (default runs/<preset>-<time>)")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue this run from its last checkpoint")
    p.add_argument("--total-steps", type=int)
    p.add_argument("--n-envs", type=int, help="scenarios stepped in parallel (default 8)")
    p.add_argument("--n-steps", type=int, help="steps per scenario in each rollout (default 128)")
    p.add_argument("--n-minibatches", type=int,
                   help="minibatches per PPO epoch (default 4; must divide n-envs × n-steps)")
    p.add_argument("--backend", choices=BACKENDS,
                   help="batched (default): a few SUMO processes, each stepping several scenarios in one "
                        "simulation; ray: the same workers as Ray actors, on this machine or a cluster "
                        "(docs/training.md)")
    p.add_argument("--processes", type=int,
                   help="worker processes of the batched backend (default: one per core; must divide --n-envs)")
    p.add_argument("--local-worker", action=argparse.BooleanOptionalAction,
                   help="batched backend: step one worker's scenarios in the trainer's own process while the worker "
                        "processes step theirs (default: on; --no-local-worker: every worker a process of its own)")
    p.add_argument("--actors", type=int,
                   help="Ray actors of the ray backend, each one SUMO of --n-envs/--actors scenarios (default: one "
                        "per core of this machine; must divide --n-envs)")
    p.add_argument("--address", help="the Ray cluster of the ray backend: auto or HOST:PORT (default: start Ray here)")
    p.add_argument("--seed", type=int)
    p.add_argument("--curriculum", nargs="?", const="authors", choices=["authors", "fig4", "experiments"],
                   help="resample the scenario each reset: 'authors' (the default of the bare flag: N ~ U{10..60}, "
                        "gap_min ~ U[2, 6.4] m), 'fig4' (the heatmap's ranges, E1 and E2 mixed) or 'experiments' "
                        "(the preset's cell, E1 or E2)")
    p.add_argument("--checkpoint-every", type=int)
    p.add_argument("--eval-every", type=int)
    p.add_argument("--eval-episodes", type=int)
    p.add_argument("--init-from", type=str, help="model .zip to initialise the policy from")
    p.add_argument("--shield", action="store_true",
                   help="train with the safety shield in the loop (a small penalty per intervention; off in the "
                        "paper presets)")
    p.add_argument("--courtesy-cost", type=float,
                   help="penalise a yielding driver's braking beyond its comfortable deceleration (per m/s²; "
                        "0 = off, the paper presets)")
    p.add_argument("--collision-penalty", type=float,
                   help="a collision's terminal reward is minus this (default 100: the paper's, as for any failure)")
    p.add_argument("--update-threads", type=int,
                   help="torch threads of the PPO update (default 1; the rollout always uses one)")
    p.add_argument("--fresh-normalizer", action="store_true",
                   help="with --resume: start a new reward normaliser if the checkpoint has none")
    args = p.parse_args(argv)
    if args.list_presets:
        width = max(map(len, PRESETS))
        print("\n".join(f"{name:<{width}}  {description(name)}" for name in sorted(PRESETS)))
        return 0
    if args.resume:
        config = args.resume / "config.json"
        if not config.is_file():
            raise UserError(f"--resume {args.resume}: no config.json there; is it a densesumo run folder?")
        try:
            cfg = TrainConfig(**json.loads(config.read_text())["config"])
        except (ValueError, KeyError, TypeError) as exc:
            raise UserError(f"--resume {args.resume}: config.json is not a densesumo run config ({exc})") from None
        if args.total_steps:
            cfg = cfg.replace(total_steps=args.total_steps)
        if args.backend or args.processes is not None or args.actors is not None or args.address is not None:
            workers = args.actors if args.actors is not None else args.processes  # (the same field)
            cfg = cfg.replace(backend=args.backend or cfg.backend,
                              processes=cfg.processes if workers is None else workers,
                              address=cfg.address if args.address is None else args.address)
        if args.local_worker is not None:
            cfg = cfg.replace(local_worker=args.local_worker)
        _check_split(cfg)
        train(cfg, args.resume, resume=True, fresh_normalizer=args.fresh_normalizer)
        return 0
    cfg = PRESETS[args.preset]
    overrides = {k: v for k, v in dict(total_steps=args.total_steps, n_envs=args.n_envs, seed=args.seed,
                                       n_steps=args.n_steps, n_minibatches=args.n_minibatches,
                                       checkpoint_every=args.checkpoint_every, eval_every=args.eval_every,
                                       eval_episodes=args.eval_episodes,
                                       init_from=args.init_from and str(locate(args.init_from)),
                                       backend=args.backend, address=args.address,
                                       update_threads=args.update_threads, local_worker=args.local_worker,
                                       processes=args.actors if args.actors is not None else args.processes).items()
                 if v is not None}
    if args.curriculum:
        overrides["curriculum"] = args.curriculum
    env = dict(cfg.env)
    if args.shield:
        env["shield"] = True
    if args.courtesy_cost is not None:
        if not args.courtesy_cost >= 0:
            raise UserError(f"--courtesy-cost {args.courtesy_cost}: must be >= 0")
        env["courtesy_cost"] = args.courtesy_cost
    if args.collision_penalty is not None:
        if not 0 <= args.collision_penalty <= 1e4:
            raise UserError(f"--collision-penalty {args.collision_penalty}: must be from 0 to 10000")
        env["collision_penalty"] = args.collision_penalty
    overrides["env"] = env
    cfg = cfg.replace(**overrides)
    for name in ("total_steps", "n_envs", "n_steps", "n_minibatches", "checkpoint_every", "eval_every",
                 "eval_episodes", "update_threads"):
        if getattr(cfg, name) < 1:
            raise UserError(f"--{name.replace('_', '-')} {getattr(cfg, name)}: must be at least 1")
    if not 0 <= cfg.seed < 2**31:
        raise UserError(f"--seed {cfg.seed}: must be from 0 to 2**31 - 1")
    _check_split(cfg)
    run_dir = args.run_dir or output_root() / "runs" / f"{cfg.preset}-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        path = train(cfg, run_dir)
    except FileExistsError as exc:
        raise UserError(str(exc)) from None
    print(f"model: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
