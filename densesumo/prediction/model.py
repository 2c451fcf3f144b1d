"""The interaction-aware predictor: a GRU encoder–decoder with grid pooling, conditioned on the ego's plan.

Social-GAN's generator family (Gupta et al. 2018, as the authors' SGAN+MPC used it: embedding 64, encoder
32, decoder 64, the ego one of the agents), with two changes docs/benchmark.md, "Baselines" asks for: grid pooling
instead of
max pooling over relative positions, and K modes trained with a best-of-K loss plus a mode classifier
instead of a GAN (the authors' own discriminator ended at chance).

- every scene vehicle's 8-frame history → embedding 64 → GRU 32 (the ego is a vehicle of the scene);
- for each target, the others' encodings (projected to 16) are summed into a 3-lane × 13-cell (4 m) grid
  around it, flattened, → 64;
- [own encoding, grid] → MLP → the decoder's initial state (64);
- the decoder GRU 64 steps over the ego's plan (where the ego will be, relative to the target's
  constant-velocity path): the prediction reacts to the candidate the MPC is weighing;
- per step, K = 6 residual displacements over constant velocity; mode logits from the last state.

The encoder and pooling run once per decision; only the decoder runs per candidate (:meth:`decode`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn

from densesumo.errors import UserError
from densesumo.prediction import samples as sm

SCHEMA = "densesumo-predictor/1"


@dataclass(frozen=True)
class PredictorConfig:
    horizon: int = 10
    modes: int = 6
    embed: int = 64
    encoder: int = 32
    decoder: int = 64
    pool_proj: int = 16
    dt: float = 0.2


class Predictor(nn.Module):
    def __init__(self, cfg: PredictorConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or PredictorConfig()
        n_cells = sm.GRID_LANES * sm.GRID_CELLS
        self.embed = nn.Sequential(nn.Linear(sm.N_FEATURES, cfg.embed), nn.ReLU())
        self.encoder = nn.GRU(cfg.embed, cfg.encoder, batch_first=True)
        self.pool_proj = nn.Linear(cfg.encoder, cfg.pool_proj)
        self.pool_out = nn.Sequential(nn.Linear(n_cells * cfg.pool_proj, 64), nn.ReLU())
        self.context = nn.Sequential(nn.Linear(cfg.encoder + 64, 128), nn.ReLU(), nn.Linear(128, cfg.decoder),
                                     nn.Tanh())
        self.plan_embed = nn.Sequential(nn.Linear(4, 32), nn.ReLU())
        self.decoder = nn.GRU(32, cfg.decoder, batch_first=True)
        self.head = nn.Linear(cfg.decoder, cfg.modes * 2)
        self.mode_head = nn.Linear(cfg.decoder, cfg.modes)

    @property
    def n_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    # --- the two halves -------------------------------------------------------------------------
    def encode(self, hist: torch.Tensor, valid: torch.Tensor, targets: torch.Tensor, cells: torch.Tensor
               ) -> torch.Tensor:
        """Decoder initial states (B, T, decoder) from histories (B, A, 8, F) and pooling cells (B, T, A)."""
        b, a, h, f = hist.shape
        _, enc = self.encoder(self.embed(hist.reshape(b * a, h, f)))
        enc = enc[0].reshape(b, a, -1) * valid[..., None]
        n_cells = sm.GRID_LANES * sm.GRID_CELLS
        onehot = nn.functional.one_hot(cells.clamp(min=0), n_cells).to(enc.dtype) * (cells >= 0)[..., None]
        pooled = torch.einsum("btac,bah->btch", onehot, self.pool_proj(enc))  # (B, T, cells, proj)
        own = torch.gather(enc, 1, targets.clamp(min=0)[..., None].expand(-1, -1, enc.shape[-1]))
        grid = self.pool_out(pooled.flatten(2))
        return self.context(torch.cat([own, grid], dim=-1))

    def decode(self, state: torch.Tensor, plan: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Residual displacements (N, H, K, 2) (cumulative, over constant velocity) and mode logits (N, K)
        from initial states (N, decoder) and plan features (N, H, 4); H may be shorter than trained."""
        n, horizon, _ = plan.shape
        # the plan is known in advance (it does not depend on the predictions): one fused GRU call
        out, h = self.decoder(self.plan_embed(plan), state[None].contiguous())
        res = self.head(out).reshape(n, horizon, self.cfg.modes, 2)
        return torch.cumsum(res, dim=1), self.mode_head(h[0])

    # --- training -------------------------------------------------------------------------------
    def predict_batch(self, batch: sm.Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(displacements (N, H, K, 2), logits (N, K), target mask (B, T)) for a :class:`~samples.Batch`."""
        t = torch.as_tensor
        state = self.encode(t(batch.hist), t(batch.agent_valid, dtype=torch.float32), t(batch.targets),
                            t(batch.cells))
        mask = t(batch.targets) >= 0
        res, logits = self.decode(state[mask], t(batch.plan)[mask])
        cv = t(sm.constant_velocity(batch.ref, batch.plan.shape[2], self.cfg.dt), dtype=torch.float32)[mask]
        return cv[:, :, None, :] + res, logits, mask

    def loss(self, batch: sm.Batch, mode_weight: float = 0.1, yield_weight: float = 1.0
             ) -> tuple[torch.Tensor, dict[str, float]]:
        """Best-of-K displacement loss plus ``mode_weight`` × the mode classifier's cross-entropy; targets that
        yield to the ego (5 % of them, the ones the MPC most needs right) count ``yield_weight`` times."""
        pred, logits, mask = self.predict_batch(batch)
        fut = torch.as_tensor(batch.future)[mask]  # (N, H, 2)
        ok = ~torch.isnan(fut[..., 0])
        gt = torch.nan_to_num(fut)
        err = torch.linalg.norm(pred - gt[:, :, None, :], dim=-1)  # (N, H, K)
        per_mode = (err * ok[..., None]).sum(1) / ok.sum(1).clamp(min=1)[:, None]  # (N, K)
        best = per_mode.argmin(dim=1)
        w = 1.0 + (yield_weight - 1.0) * torch.as_tensor(batch.yielding)[mask].to(pred.dtype)
        w = w / w.sum()
        min_ade = per_mode.gather(1, best[:, None])[:, 0]
        reg = (w * min_ade).sum()
        ce = (w * nn.functional.cross_entropy(logits, best, reduction="none")).sum()
        return reg + mode_weight * ce, {"min_ade": float(min_ade.detach().mean()), "mode_ce": float(ce.detach())}


# --- files ----------------------------------------------------------------------------------------
def save(model: Predictor, path: Path, extra: dict | None = None) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"schema": SCHEMA, "config": asdict(model.cfg), "state_dict": model.state_dict(),
                "extra": extra or {}}, tmp)
    tmp.replace(path)


def load(path: Path) -> Predictor:
    """A saved predictor; a missing, corrupt or foreign file raises :class:`UserError` naming it."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"predictor {path} not found: train one with densesumo train-predictor, or use the "
                        f"shipped models/predictor/predictor.pt")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated file, a pickle of something else
        raise UserError(f"predictor {path} could not be read ({type(exc).__name__}: {exc})") from None
    if not isinstance(blob, dict) or blob.get("schema") != SCHEMA:
        raise UserError(f"{path} is not a densesumo predictor (schema {SCHEMA})")
    try:
        model = Predictor(PredictorConfig(**blob["config"]))
        model.load_state_dict(blob["state_dict"])
    except (TypeError, RuntimeError, KeyError) as exc:
        raise UserError(f"predictor {path} does not match this densesumo's model ({exc})") from None
    model.eval()
    return model


def most_likely(pred: torch.Tensor, logits: torch.Tensor) -> torch.Tensor:
    """(N, H, 2): each prediction's most likely mode."""
    k = logits.argmax(dim=-1)
    return torch.gather(pred, 2, k[:, None, None, None].expand(-1, pred.shape[1], 1, 2))[:, :, 0]


