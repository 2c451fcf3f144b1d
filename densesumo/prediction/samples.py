"""Prediction samples from recorded episodes, and the features the predictor sees (docs/benchmark.md, "Baselines").

A *scene* is one episode at one step t0: the ego and the vehicles within ``SCENE_RANGE_M`` of it along the
road that have ``HISTORY`` frames of history (slot 0 is the ego, then the others by distance along x);
its *targets* are the background vehicles within ``TARGET_RANGE_M`` of the ego (centre distance), whose
next ``horizon`` positions are to be predicted, given the ego's future (its plan).

The same functions featurise the recorded scenes for training and the live scene inside ``sgan-mpc``
(:func:`history_features`, :func:`pool_cells`, :func:`plan_features`), so the two cannot drift apart.
Everything is relative to each vehicle's own position at t0, in metres and m/s scaled to about ±1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HISTORY = 8
"""Frames of history (1.6 s at 0.2 s), t0 − 7 … t0."""
SCENE_RANGE_M = 30.0
TARGET_RANGE_M = 15.0
MAX_AGENTS = 24
MAX_TARGETS = 12
GRID_LANES = 3
GRID_CELLS = 13
CELL_M = 4.0
N_FEATURES = 10
STATE = ("x", "y", "heading", "speed")


def history_features(hist: np.ndarray, ego_hist: np.ndarray, is_ego: np.ndarray, lane_end_x: np.ndarray,
                     lane0_y: np.ndarray, lane_width: np.ndarray) -> np.ndarray:
    """(…, HISTORY, N_FEATURES) encoder input from states (…, HISTORY, 4) = (x, y, heading, speed).

    ``ego_hist`` (…, HISTORY, 4) is the ego's history beside each vehicle's (the interaction); ``is_ego``
    (…) flags the ego's own row; the road arrays broadcast against (…).
    """
    ref = hist[..., -1:, :]  # state at t0
    ego_hist = np.broadcast_to(ego_hist, hist.shape)
    x, y, psi, v = (hist[..., i] for i in range(4))
    ex, ey, ev = ego_hist[..., 0], ego_hist[..., 1], ego_hist[..., 3]
    end = np.clip((lane_end_x[..., None] - ref[..., 0]) / 50.0, -1.0, 1.0)
    lateral = (ref[..., 1] - lane0_y[..., None]) / (2.0 * lane_width[..., None])
    f = np.stack([
        (x - ref[..., 0]) / 10.0, (y - ref[..., 1]) / 2.0, v / 5.0, psi / 0.2,
        (ex - x) / 20.0, (ey - y) / 4.0, ev / 5.0,
        np.broadcast_to(is_ego[..., None].astype(np.float64), x.shape),
        np.broadcast_to(end, x.shape), np.broadcast_to(lateral, x.shape),
    ], axis=-1)
    return f.astype(np.float32)


def pool_cells(x0: np.ndarray, y0: np.ndarray, valid: np.ndarray, targets: np.ndarray,
               lane_width: np.ndarray) -> np.ndarray:
    """Grid cell of every scene vehicle around every target: (…, T, A) in [0, 39), −1 outside or itself.

    ``x0, y0, valid``: (…, A) positions at t0; ``targets``: (…, T) slots into A (−1: none); ``lane_width``
    broadcasts against (…). The grid is 3 lanes (the target's, left, right) × 13 cells of 4 m centred on it.
    """
    t = np.maximum(targets, 0)
    tx = np.take_along_axis(x0, t, axis=-1)[..., :, None]
    ty = np.take_along_axis(y0, t, axis=-1)[..., :, None]
    dx = x0[..., None, :] - tx
    dy = y0[..., None, :] - ty
    lane = np.rint(dy / np.asarray(lane_width)[..., None, None]).astype(np.int64)
    cell = np.floor(dx / CELL_M + GRID_CELLS / 2.0).astype(np.int64)
    ok = (np.abs(lane) <= GRID_LANES // 2) & (cell >= 0) & (cell < GRID_CELLS) & valid[..., None, :]
    ok &= targets[..., :, None] >= 0
    ok &= np.arange(x0.shape[-1]) != t[..., :, None]
    return np.where(ok, (lane + GRID_LANES // 2) * GRID_CELLS + cell, -1)


def plan_features(ego_future: np.ndarray, ref: np.ndarray, dt: float) -> np.ndarray:
    """Decoder input (…, H, 4) from the ego's future states (…, H, 4) and a vehicle's state at t0 (…, 4).

    The ego's position relative to where the vehicle would be at constant velocity, its lateral offset,
    its speed relative to the vehicle's, and the time step.
    """
    h = ego_future.shape[-2]
    lead = np.broadcast_shapes(ego_future.shape[:-2], ref.shape[:-1])
    ego_future = np.broadcast_to(ego_future, (*lead, h, 4))
    k = np.arange(1, h + 1) * dt
    cvx = ref[..., None, 0] + ref[..., None, 3] * np.cos(ref[..., None, 2]) * k
    f = np.stack([
        (ego_future[..., 0] - cvx) / 20.0, (ego_future[..., 1] - ref[..., None, 1]) / 4.0,
        (ego_future[..., 3] - ref[..., None, 3]) / 5.0, np.broadcast_to(np.arange(1, h + 1) / h, ego_future.shape[:-1]),
    ], axis=-1)
    return f.astype(np.float32)


def constant_velocity(ref: np.ndarray, horizon: int, dt: float) -> np.ndarray:
    """(…, H, 2) displacements from t0 at constant speed and heading."""
    k = np.arange(1, horizon + 1) * dt
    return np.stack([ref[..., None, 3] * np.cos(ref[..., None, 2]) * k,
                     ref[..., None, 3] * np.sin(ref[..., None, 2]) * k], axis=-1)


# --- scenes from a recording ------------------------------------------------------------------------
@dataclass
class SceneSet:
    """Every scene of some episodes, as index arrays into one table of dense tracks."""

    tracks: np.ndarray
    """(n_tracks, n_steps, 4) states, NaN where the vehicle is absent."""
    yielding: np.ndarray
    """(n_tracks, n_steps) yielded to the ego at that step."""
    episode: np.ndarray
    """(S,) index into the road arrays."""
    t0: np.ndarray
    agents: np.ndarray
    """(S, MAX_AGENTS) track ids, slot 0 the ego, −1 padding."""
    targets: np.ndarray
    """(S, MAX_TARGETS) slots into ``agents``, −1 padding."""
    lane_end_x: np.ndarray
    lane0_y: np.ndarray
    lane_width: np.ndarray
    dt: float = 0.2

    def __len__(self) -> int:
        return len(self.t0)

    @property
    def n_targets(self) -> int:
        return int((self.targets >= 0).sum())


def build_scenes(rec, episodes: np.ndarray | None = None, horizon: int = 10, stride: int = 1,
                 dt: float = 0.2) -> SceneSet:
    """Scenes of the recording's ``episodes`` (indices into ``rec.episodes``; default all)."""
    veh, eps = rec.vehicles, rec.episodes
    order = np.lexsort((veh["step"], veh["vid"], veh["episode"]))
    cols = {k: v[order] for k, v in veh.items()}
    n_steps = int(eps["steps"].max()) + 1 + horizon if len(eps["steps"]) else 1
    chosen = np.arange(len(eps["episode"])) if episodes is None else np.asarray(episodes)
    bounds = np.searchsorted(cols["episode"], eps["episode"][chosen]), \
        np.searchsorted(cols["episode"], eps["episode"][chosen], side="right")
    tracks, yields, parts = [], [], []
    n_tracks = 0
    for j, (lo, hi) in enumerate(zip(*bounds, strict=True)):
        vid, step = cols["vid"][lo:hi], cols["step"][lo:hi].astype(np.int64)
        ids, a = np.unique(vid, return_inverse=True)  # the ego (−1) is track 0
        dense = np.full((len(ids), n_steps, 4), np.nan, dtype=np.float32)
        dense[a, step] = np.stack([cols[c][lo:hi] for c in STATE], axis=1)
        yl = np.zeros((len(ids), n_steps), dtype=bool)
        yl[a, step] = cols["yielding"][lo:hi]
        parts.append(_scenes_of_episode(dense, n_tracks, int(chosen[j]), horizon, stride))
        tracks.append(dense)
        yields.append(yl)
        n_tracks += len(ids)
    cat = (lambda i: np.concatenate([p[i] for p in parts])) if parts else (lambda i: np.zeros((0,), np.int64))
    return SceneSet(
        tracks=np.concatenate(tracks) if tracks else np.zeros((0, n_steps, 4), np.float32),
        yielding=np.concatenate(yields) if yields else np.zeros((0, n_steps), bool),
        episode=cat(0), t0=cat(1), agents=cat(2).reshape(-1, MAX_AGENTS), targets=cat(3).reshape(-1, MAX_TARGETS),
        lane_end_x=eps["lane_end_x"].astype(np.float64), lane0_y=eps["lane0_y"].astype(np.float64),
        lane_width=eps["lane_width"].astype(np.float64), dt=dt,
    )


def _scenes_of_episode(dense: np.ndarray, first_track: int, episode: int, horizon: int, stride: int):
    present = ~np.isnan(dense[..., 0])
    n_a, n_t = present.shape
    window = np.cumsum(np.concatenate([np.zeros((n_a, 1), int), present.astype(int)], axis=1), axis=1)
    t0 = np.arange(HISTORY - 1, n_t - 1, stride)
    full = (window[:, t0 + 1] - window[:, t0 + 1 - HISTORY]) == HISTORY  # (A, S)
    t0 = t0[full[0]]  # the ego has its history (and the step exists)
    full = full[:, full[0]]
    if not len(t0):
        e = np.zeros(0, np.int64)
        return e, e, np.zeros((0, MAX_AGENTS), np.int64), np.zeros((0, MAX_TARGETS), np.int64)
    x, y = dense[:, t0, 0], dense[:, t0, 1]
    dx = np.abs(x - x[0])
    key = np.where(full & (dx <= SCENE_RANGE_M), dx, np.inf)
    key[0] = -1.0  # the ego first
    slot = np.argsort(key, axis=0, kind="stable")[:MAX_AGENTS]  # (A', S)
    valid = np.take_along_axis(key, slot, axis=0) < np.inf
    agents = np.where(valid, slot + first_track, -1).T  # (S, A')
    dist = np.hypot(x - x[0], y - y[0])
    nxt = present[:, np.minimum(t0 + 1, n_t - 1)]
    is_target = (np.take_along_axis(dist, slot, axis=0) <= TARGET_RANGE_M) & valid & (slot != 0) \
        & np.take_along_axis(nxt, slot, axis=0)
    is_target = is_target.T  # (S, A')
    rank = np.cumsum(is_target, axis=1) - 1
    targets = np.full((len(t0), MAX_TARGETS), -1, dtype=np.int64)
    s_i, a_i = np.nonzero(is_target & (rank < MAX_TARGETS))
    targets[s_i, rank[s_i, a_i]] = a_i
    pad = MAX_AGENTS - agents.shape[1]
    if pad > 0:
        agents = np.pad(agents, ((0, 0), (0, pad)), constant_values=-1)
    keep = (targets >= 0).any(axis=1)
    return np.full(keep.sum(), episode), t0[keep], agents[keep], targets[keep]


@dataclass
class Batch:
    """Model inputs and targets for some scenes (numpy; :meth:`Predictor.loss` takes it)."""

    hist: np.ndarray
    """(B, A, HISTORY, N_FEATURES)."""
    agent_valid: np.ndarray
    """(B, A)."""
    targets: np.ndarray
    """(B, T) slots, −1 padding."""
    cells: np.ndarray
    """(B, T, A) pooling cells."""
    plan: np.ndarray
    """(B, T, H, 4) the ego's future, per target."""
    ref: np.ndarray
    """(B, T, 4) each target's state at t0."""
    future: np.ndarray
    """(B, T, H, 2) true displacements from t0 (NaN where absent)."""
    yielding: np.ndarray
    """(B, T) the target yielded to the ego at some step of t0 … t0 + H."""
    ego_future: np.ndarray
    """(B, H, 4)."""
    ego_now: np.ndarray
    """(B, 4) the ego's state at t0."""


def make_batch(scenes: SceneSet, index: np.ndarray, horizon: int) -> Batch:
    s = scenes
    agents = s.agents[index]  # (B, A)
    valid = agents >= 0
    tr = np.maximum(agents, 0)
    t0 = s.t0[index]
    steps = t0[:, None] + np.arange(-HISTORY + 1, horizon + 1)[None, :]  # (B, HISTORY + H)
    window = s.tracks[tr[:, :, None], steps[:, None, :]]  # (B, A, HISTORY + H, 4)
    hist = window[:, :, :HISTORY]
    ego_hist = hist[:, :1]
    ep = s.episode[index]
    road = (s.lane_end_x[ep][:, None], s.lane0_y[ep][:, None], s.lane_width[ep][:, None])
    is_ego = np.zeros(agents.shape, dtype=bool)
    is_ego[:, 0] = True
    feats = history_features(np.nan_to_num(hist), np.nan_to_num(ego_hist), is_ego, *road)
    feats[~valid] = 0.0
    targets = s.targets[index]
    now = np.nan_to_num(hist[:, :, -1])
    cells = pool_cells(now[..., 0], now[..., 1], valid, targets, s.lane_width[ep])
    tslot = np.maximum(targets, 0)
    ref = np.take_along_axis(hist[:, :, -1], tslot[:, :, None], axis=1)  # (B, T, 4)
    ego_future = _fill_forward(window[:, 0, HISTORY:], hist[:, 0, -1], s.dt)  # (B, H, 4)
    plan = plan_features(ego_future[:, None], np.nan_to_num(ref), s.dt)  # (B, T, H, 4)
    fut = np.take_along_axis(window[:, :, HISTORY:, :2], tslot[:, :, None, None], axis=1)  # (B, T, H, 2)
    future = fut - ref[:, :, None, :2]
    future[targets < 0] = np.nan
    ty = s.yielding[np.take_along_axis(tr, tslot, axis=1)[:, :, None], steps[:, None, HISTORY - 1:]]
    return Batch(feats, valid, targets, cells, plan, np.nan_to_num(ref), future.astype(np.float32),
                 ty.any(axis=2) & (targets >= 0), ego_future, hist[:, 0, -1])


def _fill_forward(future: np.ndarray, last: np.ndarray, dt: float) -> np.ndarray:
    """The ego's future with the steps after its episode ended filled at constant velocity (the plan a
    policy would pass has no gaps)."""
    out = future.copy()
    prev = last.copy()
    for k in range(out.shape[1]):
        gone = np.isnan(out[:, k, 0])
        if gone.any():
            p = prev[gone]
            out[gone, k] = np.stack([p[:, 0] + p[:, 3] * np.cos(p[:, 2]) * dt,
                                     p[:, 1] + p[:, 3] * np.sin(p[:, 2]) * dt, p[:, 2], p[:, 3]], axis=1)
        prev = out[:, k]
    return out
