"""``densesumo train-predictor``: fit the predictor on a recording, and report ADE/FDE on held-out episodes.

Episodes are split by index: every ``--holdout-every``-th episode (default 10th) is held out, never trained
on; the checkpoint with the best held-out best-of-K ADE is ``predictor.pt``. A run folder holds
``checkpoint.pt`` (model, optimiser, epoch, RNG: ``--resume`` continues from it), ``predictor.pt``,
``progress.csv``, TensorBoard events and ``report.json`` / ``report.md`` (the held-out figures beside
constant velocity and constant velocity with the cooperation rule).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from densesumo.atomic import write_text
from densesumo.drivers import idm_accel
from densesumo.errors import UserError
from densesumo.prediction import dataset
from densesumo.prediction import samples as sm
from densesumo.prediction.model import Predictor, PredictorConfig, load, most_likely, save

PROGRESS_COLUMNS = ["epoch", "wall_s", "train_loss", "train_min_ade", "val_min_ade", "val_ade_ml", "lr"]


def split(rec: dataset.Recording, holdout_every: int) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(len(rec.episodes["episode"]))
    held = rec.episodes["episode"] % holdout_every == holdout_every - 1
    return k[~held], k[held]


# --- baselines and metrics ------------------------------------------------------------------------
def cv_coop(batch: sm.Batch, horizon: int, dt: float, lane_width: float = 3.0) -> np.ndarray:
    """Constant velocity with the cooperation rule: a target behind the ego whose lane the ego's body
    reaches into follows the ego (IDM, the drivers' mean parameters, the ego's true future); the rest
    keep their velocity. (B, T, H, 2) displacements."""
    ref = batch.ref  # (B, T, 4)
    cv = sm.constant_velocity(ref, horizon, dt)
    ego = batch.ego_future[:, None, :horizon]  # (B, 1, H, 4)
    now = batch.ego_now[:, None]  # (B, 1, 4)
    behind = now[..., 0] > ref[..., 0]
    overlaps = np.abs(now[..., 1] - ref[..., 1]) < lane_width * 0.5 + 0.9
    follow = behind & overlaps & (batch.targets >= 0)
    x, v = ref[..., 0].copy(), ref[..., 3].copy()
    out = cv.copy()
    v0 = np.maximum(v, 0.5)  # its own speed: no free-road acceleration, only the reaction to the ego
    for k in range(horizon):
        gap = ego[:, :, k, 0] - x - 4.0
        a = idm_accel(v, v0, np.maximum(gap, 0.1), ego[:, :, k, 3], 4.0, 1.5, 2.0, 3.0, 2.0)
        a = np.clip(a, -9.0, 3.0)
        x = x + np.maximum(v * dt + 0.5 * a * dt * dt, 0.0)
        v = np.maximum(v + a * dt, 0.0)
        out[..., k, 0] = np.where(follow, x - ref[..., 0], cv[..., k, 0])
        out[..., k, 1] = np.where(follow, 0.0, cv[..., k, 1])
    return out


def displacement_errors(pred: np.ndarray, future: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample ADE over the first ``steps`` (valid ones) and FDE at ``steps`` (NaN if absent then)."""
    err = np.linalg.norm(pred[..., :steps, :] - future[..., :steps, :], axis=-1)
    ok = ~np.isnan(err)
    ade = np.where(ok.any(-1), np.nansum(err, -1) / np.maximum(ok.sum(-1), 1), np.nan)
    return ade, err[..., steps - 1]


@torch.inference_mode()
def evaluate(model: Predictor, scenes: sm.SceneSet, batch_scenes: int = 256, horizons_s=(1.0, 2.0)) -> dict:
    """Held-out ADE/FDE (m) of the predictor (most likely mode, best of K), CV and CV + cooperation rule,
    over all targets and split by whether the target yielded to the ego (at t0 … t0 + H)."""
    h = model.cfg.horizon
    rows: dict[str, list] = {"yield": [], **{f"{m}_{k}_{s}": [] for m in ("ml", "best", "cv", "coop")
                                             for k in ("ade", "fde") for s in horizons_s}}
    for lo in range(0, len(scenes), batch_scenes):
        b = sm.make_batch(scenes, np.arange(lo, min(lo + batch_scenes, len(scenes))), h)
        pred, logits, mask = model.predict_batch(b)
        m = mask.numpy()
        fut = b.future[m]
        ml = most_likely(pred, logits).numpy()
        cand = {"ml": ml, "cv": sm.constant_velocity(b.ref, h, model.cfg.dt)[m],
                "coop": cv_coop(b, h, model.cfg.dt)[m]}
        rows["yield"].append(b.yielding[m])
        for s in horizons_s:
            steps = min(h, round(s / model.cfg.dt))
            for name, p in cand.items():
                ade, fde = displacement_errors(p, fut, steps)
                rows[f"{name}_ade_{s}"].append(ade)
                rows[f"{name}_fde_{s}"].append(fde)
            all_k = [displacement_errors(pred[:, :, k].numpy(), fut, steps) for k in range(model.cfg.modes)]
            rows[f"best_ade_{s}"].append(np.min([a for a, _ in all_k], axis=0))
            rows[f"best_fde_{s}"].append(np.min([f for _, f in all_k], axis=0))
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in rows.items()}
    y = cat.pop("yield").astype(bool)
    out: dict = {"targets": int(len(y)), "yielding_targets": int(y.sum())}
    for group, sel in (("all", np.ones_like(y)), ("yielding", y), ("not_yielding", ~y)):
        out[group] = {k: float(np.nanmean(v[sel])) if sel.any() else None for k, v in cat.items()}
    return out


def report_markdown(rep: dict) -> str:
    names = {"ml": "predictor (most likely of K)", "best": "predictor (best of K)", "cv": "constant velocity",
             "coop": "constant velocity + cooperation rule"}
    lines = [f"Held-out targets: {rep['targets']} ({rep['yielding_targets']} yielding to the ego).", ""]
    for group in ("all", "yielding", "not_yielding"):
        g = rep[group]
        lines += [f"**{group.replace('_', ' ')}**", "", "| model | ADE 1 s | FDE 1 s | ADE 2 s | FDE 2 s |",
                  "|---|---|---|---|---|"]
        for m, label in names.items():
            cells = [g.get(f"{m}_{k}_{s}") for s in (1.0, 2.0) for k in ("ade", "fde")]
            lines.append(f"| {label} | " + " | ".join("–" if c is None else f"{c:.3f}" for c in cells) + " |")
        lines.append("")
    return "\n".join(lines)


# --- training -------------------------------------------------------------------------------------
def _progress(done: int, total: int, t0: float, extra: str) -> None:
    if not sys.stderr.isatty():
        return
    frac = done / max(total, 1)
    bar = "#" * int(30 * frac)
    print(f"\r[{bar:<30}] {done}/{total} {time.perf_counter() - t0:5.0f} s {extra}", end="", file=sys.stderr,
          flush=True)


def train(data: Path, run_dir: Path, epochs: int = 30, batch_scenes: int = 64, lr: float = 1e-3, seed: int = 0,
          holdout_every: int = 10, resume: bool = False, threads: int = 1, max_scenes: int | None = None,
          mode_weight: float = 0.1, yield_weight: float = 1.0, log=print) -> dict:
    torch.set_num_threads(threads)
    rec = dataset.load(data)
    train_eps, held_eps = split(rec, holdout_every)
    if not len(train_eps) or not len(held_eps):
        raise UserError(f"{data}: {len(rec.episodes['episode'])} episodes are too few to hold every "
                        f"{holdout_every}th out; record more or lower --holdout-every")
    cfg = PredictorConfig()
    train_s = sm.build_scenes(rec, train_eps, cfg.horizon)
    held_s = sm.build_scenes(rec, held_eps, cfg.horizon)
    if not len(train_s) or not len(held_s):
        raise UserError(f"{data}: {len(train_s)} training and {len(held_s)} held-out scenes (a scene needs 8 frames "
                        f"of history and a vehicle within 15 m of the ego): record more or longer episodes")
    log(f"{data}: {len(train_s)} training scenes ({train_s.n_targets} targets) from {len(train_eps)} episodes, "
        f"{len(held_s)} held-out scenes ({held_s.n_targets} targets) from {len(held_eps)} episodes")
    ckpt = run_dir / "checkpoint.pt"
    if resume:
        if not ckpt.exists():
            raise UserError(f"--resume: {ckpt} not found")
    elif run_dir.exists() and any(run_dir.iterdir()):
        raise UserError(f"{run_dir} exists and is not empty: pass --resume to continue it, or a new --run-dir")
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    model = Predictor(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs)
    rng = np.random.default_rng(seed)
    start, best = 0, math.inf
    if resume:
        blob = torch.load(ckpt, map_location="cpu", weights_only=False)
        model.load_state_dict(blob["model"])
        opt.load_state_dict(blob["optimizer"])
        sched.load_state_dict(blob["scheduler"])
        rng.bit_generator.state = blob["rng"]
        torch.set_rng_state(blob["torch_rng"])
        start, best = blob["epoch"], blob["best"]
        prog = run_dir / "progress.csv"
        if prog.exists():  # rows logged past the checkpoint (killed between the two writes) are redone
            lines = prog.read_text().splitlines(keepends=True)
            keep = lines[:1] + [ln for ln in lines[1:] if ln.endswith("\n") and int(ln.split(",")[0]) <= start]
            write_text(prog, "".join(keep))
        log(f"resumed {run_dir} after epoch {start} (best held-out minADE {best:.4f} m)")
    meta = {"data": str(data), "recording": rec.manifest["config"], "epochs": epochs, "batch_scenes": batch_scenes,
            "lr": lr, "seed": seed, "holdout_every": holdout_every, "mode_weight": mode_weight,
            "yield_weight": yield_weight, "model": cfg.__dict__,
            "parameters": model.n_parameters}
    write_text(run_dir / "config.json", json.dumps(meta, indent=1) + "\n")
    from torch.utils.tensorboard import SummaryWriter

    tb = SummaryWriter(str(run_dir / "tb"))
    prog_path = run_dir / "progress.csv"
    new = not prog_path.exists()
    t_start = time.perf_counter()
    log(f"predictor: {model.n_parameters} parameters; {epochs} epochs of {math.ceil(len(train_s) / batch_scenes)} "
        f"batches ({threads} torch thread(s))")
    n = len(train_s) if max_scenes is None else min(max_scenes, len(train_s))
    for epoch in range(start, epochs):
        model.train()
        order = rng.permutation(len(train_s))[:n]
        losses, ades = [], []
        t0 = time.perf_counter()
        n_batches = math.ceil(n / batch_scenes)
        for bi in range(n_batches):
            b = sm.make_batch(train_s, order[bi * batch_scenes:(bi + 1) * batch_scenes], cfg.horizon)
            loss, info = model.loss(b, mode_weight, yield_weight)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            losses.append(float(loss.detach()))
            ades.append(info["min_ade"])
            _progress(bi + 1, n_batches, t0, f"epoch {epoch + 1}/{epochs} loss {np.mean(losses[-50:]):.4f}")
        if sys.stderr.isatty():
            print(file=sys.stderr)
        sched.step()
        model.eval()
        val = evaluate(model, held_s)
        val_best, val_ml = val["all"]["best_ade_2.0"], val["all"]["ml_ade_2.0"]
        row = {"epoch": epoch + 1, "wall_s": round(time.perf_counter() - t0, 1), "train_loss": np.mean(losses),
               "train_min_ade": np.mean(ades), "val_min_ade": val_best, "val_ade_ml": val_ml,
               "lr": opt.param_groups[0]["lr"]}
        with prog_path.open("a", newline="") as f:
            w = csv.DictWriter(f, PROGRESS_COLUMNS)
            if new:
                w.writeheader()
                new = False
            w.writerow(row)
        for k in ("train_loss", "train_min_ade", "val_min_ade", "val_ade_ml"):
            tb.add_scalar(k, row[k], epoch + 1)
        tb.flush()
        if val_best < best:
            best = val_best
            save(model, run_dir / "predictor.pt", {"epoch": epoch + 1, "held_out": val, **meta})
        torch.save({"model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                    "rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(), "epoch": epoch + 1,
                    "best": best}, run_dir / "checkpoint.pt.tmp")
        os.replace(run_dir / "checkpoint.pt.tmp", ckpt)
        log(f"epoch {epoch + 1}/{epochs}: train loss {row['train_loss']:.4f}, held-out ADE 2 s best-of-K "
            f"{val_best:.3f} m / most likely {val_ml:.3f} m (CV {val['all']['cv_ade_2.0']:.3f} m), "
            f"{row['wall_s']:.0f} s")
    tb.close()
    final = load(run_dir / "predictor.pt")
    rep = evaluate(final, held_s)
    rep["wall_s_this_session"] = round(time.perf_counter() - t_start, 1)
    write_text(run_dir / "report.json", json.dumps(rep, indent=1) + "\n")
    write_text(run_dir / "report.md", report_markdown(rep) + "\n")
    log(report_markdown(rep))
    return rep


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="densesumo train-predictor", description=(
        "Train the interaction-aware trajectory predictor of sgan-mpc on a recording (densesumo record)."))
    p.add_argument("--data", type=Path, required=True, help="a recording folder")
    p.add_argument("--run-dir", type=Path, required=True)
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--batch-scenes", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--holdout-every", type=int, default=10)
    p.add_argument("--threads", type=int, default=1, help="torch threads (1: leave a core to other work)")
    p.add_argument("--max-scenes", type=int, default=None, help="scenes per epoch (default: all)")
    p.add_argument("--mode-weight", type=float, default=0.1, help="weight of the mode classifier's loss")
    p.add_argument("--yield-weight", type=float, default=1.0,
                   help="how many times a target that yields to the ego counts in the loss")
    p.add_argument("--resume", action="store_true")
    a = p.parse_args(argv)
    for name in ("epochs", "batch_scenes", "holdout_every", "threads"):
        if getattr(a, name) < 1:
            raise UserError(f"--{name.replace('_', '-')} {getattr(a, name)}: must be at least 1")
    train(a.data, a.run_dir, a.epochs, a.batch_scenes, a.lr, a.seed, a.holdout_every, a.resume, a.threads,
          a.max_scenes, a.mode_weight, a.yield_weight, log=lambda s: print(s, file=sys.stderr, flush=True))
    return 0
