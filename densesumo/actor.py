"""The trained Beta policy's deterministic actor, for evaluation: weights only, float64, batch-invariant.

:class:`BetaActor` is the actor half of :class:`~densesumo.policies.BetaPolicy` (its grid extractor, its
MLP and the Beta head) rebuilt from the weights alone, and it computes the deterministic action (the Beta
mean mapped onto ``Box(-1, 1)``, docs/benchmark.md; or, with ``action="mode"``, the Beta mode (α − 1)/(α + β − 2),
the authors' deterministic action) in float64 before rounding to the float32 the env takes.

- **Nothing in a model file runs.** :func:`load_actor` reads only ``policy.pth`` of a stable-baselines3
  ``model.zip`` (or a bare state-dict ``.pt``) with ``torch.load(weights_only=True)``, which refuses any
  pickled object, and takes the layer sizes from the tensors' shapes; the zip's ``data`` entry (where SB3
  keeps pickled objects) is never read.
- **A batch acts as its rows would alone.** CPU kernels sum in an order that depends on the batch size, so a
  float32 forward of 16 observations differs from 16 forwards of one in the last bits (measured: up to
  6·10⁻⁷), and an episode played in a batch would drift from the same episode played alone. In float64 those
  differences are ~10⁻¹⁶ and vanish in the rounding to float32 (``tests/test_actor.py``: no action of thousands
  differs), so the batched evaluation runner plays each seed as the single-env runner does.
- **A policy with memory acts through a session.** A policy of several frames (``frame_history``) or with an LSTM
  (:class:`~densesumo.policies.RecurrentBetaPolicy`: features + LSTM output, the LSTM cell written out here in
  float64) needs each episode's past: :class:`ActorSession` keeps it per slot, cleared when a slot's episode
  starts, as training cleared it.
"""

from __future__ import annotations

import io
import pickle
import zipfile
from pathlib import Path

import numpy as np
import torch as th
from torch import nn

from densesumo.observation import GRID_CHANNELS

OCCUPANCY_MARK = "occupancy_fraction"
"""The buffer an extractor trained on the fractional occupancy grid carries (``ObservationConfig.occupancy``), so that
its weights alone say which grid it reads (:func:`occupancy_of`)."""


def occupancy_of(state: dict[str, th.Tensor]) -> str:
    """The occupancy encoding the policy of these weights was trained on: ``"fraction"`` or the paper's ``"binary"``."""
    return "fraction" if any(k.endswith("features_extractor." + OCCUPANCY_MARK) for k in state) else "binary"


class ModelFileError(ValueError):
    """A model file that is not a densesumo Beta policy's weights; the message says what is wrong."""


ACTIONS = ("mean", "mode")
"""The deterministic actions a :class:`BetaActor` takes: the Beta mean (the benchmark's) or its mode (the authors')."""
MODE_EPS = 1e-9
"""Where α + β − 2 is below this (α = β = 1 within rounding: a flat Beta, no mode) the mode action is the mean."""


class BetaActor(nn.Module):
    """Grid extractor → ego vector concatenated → MLP → (α, β) = 1 + softplus(·) → mean (or mode), in float64."""

    def __init__(self, state: dict[str, th.Tensor], action: str = "mean") -> None:
        super().__init__()
        if action not in ACTIONS:
            raise ValueError(f"action={action!r}: expected one of {', '.join(ACTIONS)}")
        self.action = action
        g = "pi_features_extractor.grid_net."
        try:
            conv_w = state[g + "0.weight"]
            lin = sorted({int(k[len(g):].split(".")[0]) for k in state if k.startswith(g)} - {0})
            mlp = sorted({int(k.split(".")[2]) for k in state if k.startswith("mlp_extractor.policy_net.")})
            head = state["action_net.weight"]
        except (KeyError, ValueError, IndexError) as exc:
            raise ModelFileError(f"not the weights of a densesumo Beta policy (missing {exc})") from None
        out_c, in_c, kh, kw = conv_w.shape
        if in_c % GRID_CHANNELS:
            raise ModelFileError(f"the grid layer takes {in_c} channels, not a multiple of {GRID_CHANNELS}")
        self.history = in_c // GRID_CHANNELS
        """Frames the policy sees at once (1: the paper's; more: :class:`FrameHistory` stacks them)."""
        self.occupancy = occupancy_of(state)
        """The grid's occupancy encoding the policy was trained on (``ObservationConfig.occupancy``): its env must
        build the same grid."""
        self.conv = nn.Conv2d(in_c, out_c, kernel_size=(kh, kw), stride=(1, 4))
        self.grid = nn.ModuleList(nn.Linear(state[f"{g}{i}.weight"].shape[1], state[f"{g}{i}.weight"].shape[0])
                                  for i in lin)
        self.mlp = nn.ModuleList(nn.Linear(state[f"mlp_extractor.policy_net.{i}.weight"].shape[1],
                                           state[f"mlp_extractor.policy_net.{i}.weight"].shape[0]) for i in mlp)
        self.head = nn.Linear(head.shape[1], head.shape[0])
        self.recurrent = "lstm_actor.weight_ih_l0" in state
        """Whether the policy has an LSTM (its memory: :attr:`memory_units` hidden and as many cell values)."""
        self.memory_units = 0
        if self.recurrent:
            w_ih, w_hh = state["lstm_actor.weight_ih_l0"], state["lstm_actor.weight_hh_l0"]
            units = w_hh.shape[1]
            reads = self.mlp[0].in_features if len(self.mlp) else head.shape[1]  # the residual: one unit a feature
            if w_ih.shape != (4 * units, units) or w_hh.shape != (4 * units, units) or units != reads or any(
                    k.startswith("lstm_actor.") and k[-1] != "0" for k in state):
                raise ModelFileError(f"the actor's LSTM ({tuple(w_ih.shape)}, {tuple(w_hh.shape)}) is not the "
                                     f"one-layer residual LSTM of a densesumo recurrent policy")
            self.memory_units = units
            self.lstm_ih = nn.Linear(units, 4 * units)
            self.lstm_hh = nn.Linear(units, 4 * units)
        mine = {"conv.weight": g + "0.weight", "conv.bias": g + "0.bias", "head.weight": "action_net.weight",
                "head.bias": "action_net.bias"}
        if self.recurrent:
            mine.update({f"lstm_{w}.{p}": f"lstm_actor.{p}_{w}_l0" for w in ("ih", "hh") for p in ("weight", "bias")})
        mine.update({f"grid.{j}.{p}": f"{g}{i}.{p}" for j, i in enumerate(lin) for p in ("weight", "bias")})
        mine.update({f"mlp.{j}.{p}": f"mlp_extractor.policy_net.{i}.{p}" for j, i in enumerate(mlp)
                     for p in ("weight", "bias")})
        try:
            self.load_state_dict({k: state[v] for k, v in mine.items()})
        except (KeyError, RuntimeError) as exc:
            raise ModelFileError(f"the weights do not fit a densesumo Beta policy ({exc})") from None
        self.double().eval()

    @th.no_grad()
    def features(self, grid: th.Tensor, ego: th.Tensor) -> th.Tensor:
        """The actor extractor's output: the grid branch, then the ego vector."""
        x = th.relu(self.conv(grid)).flatten(1)
        for layer in self.grid:
            x = th.relu(layer(x))
        return th.cat([x, ego], dim=-1)

    @th.no_grad()
    def remember(self, x: th.Tensor, memory: th.Tensor) -> th.Tensor:
        """One LSTM step (torch's gate order: input, forget, cell, output) from ``memory`` (hidden, cell: shape
        (2, batch, units)); the new memory, whose hidden half the MLP reads added to the features."""
        i, f, g, o = (self.lstm_ih(x) + self.lstm_hh(memory[0])).chunk(4, dim=-1)
        c = th.sigmoid(f) * memory[1] + th.sigmoid(i) * th.tanh(g)
        return th.stack([th.sigmoid(o) * th.tanh(c), c])

    @th.no_grad()
    def concentrations(self, grid: th.Tensor, ego: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The Beta's (α, β) per action dimension for a batch of observations (a stateless policy's)."""
        return self.concentrations_of(self._features_alone(grid, ego))

    @th.no_grad()
    def concentrations_of(self, x: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """The Beta's (α, β) per action dimension from the MLP's input (features, plus memory if any)."""
        for layer in self.mlp:
            x = th.relu(layer(x))
        alpha, beta = th.chunk(1.0 + nn.functional.softplus(self.head(x)), 2, dim=-1)
        return alpha, beta

    @th.no_grad()
    def action_of(self, x: th.Tensor) -> th.Tensor:
        """The deterministic action on [−1, 1] from the MLP's input."""
        alpha, beta = self.concentrations_of(x)
        unit = alpha / (alpha + beta)  # the action on [0, 1]: the mean, or the mode where the Beta has one
        if self.action == "mode":
            flat = alpha + beta - 2.0
            unit = th.where(flat > MODE_EPS, (alpha - 1.0) / flat.clamp(min=MODE_EPS), unit)
        return 2.0 * unit - 1.0

    @th.no_grad()
    def forward(self, grid: th.Tensor, ego: th.Tensor) -> th.Tensor:
        return self.action_of(self._features_alone(grid, ego))

    def _features_alone(self, grid: th.Tensor, ego: th.Tensor) -> th.Tensor:
        """The features, for acting on them alone: refused for a recurrent policy, whose MLP also reads its memory."""
        if self.recurrent:
            raise TypeError("a recurrent policy acts through an ActorSession, which keeps each episode's memory")
        return self.features(grid, ego)

    @property
    def stateless(self) -> bool:
        """Whether each action depends on its observation alone (no frame history, no LSTM)."""
        return self.history == 1 and not self.recurrent

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The deterministic action (float32) of one observation, or of a batch (a leading batch axis), of a
        stateless policy (one with memory: :class:`ActorSession`)."""
        grid = np.asarray(obs["grid"], dtype=np.float64)
        single = grid.ndim == 3
        ego = np.asarray(obs["ego"], dtype=np.float64)
        if single:
            grid, ego = grid[None], ego[None]
        a = self(th.from_numpy(grid), th.from_numpy(ego)).numpy().astype(np.float32)
        return a[0] if single else a


class ActorSession:
    """An actor's episodes in ``slots`` slots, each with its own past: the last frames of a policy of several, the
    LSTM memory of a recurrent one (nothing for a stateless actor). :meth:`start` clears a slot's past when its
    episode begins (a slot beyond the session's grows it); :meth:`act` takes the newest observation of slots
    ``0 … B−1`` (a leading slot axis of B), so one session serves rollouts of any number of slots up to its own."""

    def __init__(self, actor: BetaActor, slots: int = 1) -> None:
        self.actor = actor
        self.frames = FrameHistory(actor.history, slots) if actor.history > 1 else None
        self.memory = th.zeros(2, slots, actor.memory_units, dtype=th.float64) if actor.recurrent else None
        self.slots = int(slots)

    def start(self, slot: int) -> None:
        """A new episode in ``slot``: its earlier frames and memory are gone."""
        if slot >= self.slots:
            self._grow(slot + 1)
        if self.frames is not None:
            self.frames.start(slot)
        if self.memory is not None:
            self.memory[:, slot] = 0.0

    def _grow(self, slots: int) -> None:
        if self.frames is not None:
            self.frames.grow(slots)
        if self.memory is not None:
            self.memory = th.cat([self.memory, self.memory.new_zeros(2, slots - self.slots, self.memory.shape[2])], 1)
        self.slots = slots

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The deterministic action (float32) of each of the first B slots (B: the observations' leading axis),
        each slot's past updated."""
        b = len(obs["grid"])
        if b > self.slots:
            raise ValueError(f"observations of {b} slots for a session of {self.slots}: start each slot first")
        if self.frames is not None:
            obs = self.frames.push(obs)
        if self.memory is None:
            return self.actor.act(obs)
        grid = th.from_numpy(np.asarray(obs["grid"], dtype=np.float64))
        x = self.actor.features(grid, th.from_numpy(np.asarray(obs["ego"], dtype=np.float64)))
        self.memory[:, :b] = self.actor.remember(x, self.memory[:, :b])
        return self.actor.action_of(x + self.memory[0, :b]).numpy().astype(np.float32)


class FrameHistory:
    """The last ``history`` observations of each of ``slots`` episodes, stacked as the policy of that many frames
    was trained on them (SB3's ``VecFrameStack``, ``channels_order`` first for the grid and last for the ego
    vector): oldest first, newest last, zeros for the frames before the episode began."""

    def __init__(self, history: int, slots: int = 1) -> None:
        self.history, self.slots = int(history), int(slots)
        self.grid: np.ndarray | None = None
        self.ego: np.ndarray | None = None

    def start(self, slot: int) -> None:
        """A new episode in ``slot``: its earlier frames are gone."""
        if self.grid is not None:
            self.grid[slot] = 0.0
            self.ego[slot] = 0.0

    def grow(self, slots: int) -> None:
        """Room for ``slots`` episodes; the new slots' past is empty."""
        if self.grid is not None and slots > self.slots:
            self.grid = np.concatenate([self.grid, np.zeros((slots - self.slots, *self.grid.shape[1:]),
                                                            dtype=self.grid.dtype)])
            self.ego = np.concatenate([self.ego, np.zeros((slots - self.slots, *self.ego.shape[1:]),
                                                          dtype=self.ego.dtype)])
        self.slots = max(self.slots, int(slots))

    def push(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Add the newest observation of slots ``0 … B−1`` (a leading slot axis of B) and return their stacks."""
        grid, ego = np.asarray(obs["grid"]), np.asarray(obs["ego"])
        if self.grid is None:
            self.grid = np.zeros((self.slots, grid.shape[1] * self.history, *grid.shape[2:]), dtype=grid.dtype)
            self.ego = np.zeros((self.slots, ego.shape[-1] * self.history), dtype=ego.dtype)
        b, c, e = len(grid), grid.shape[1], ego.shape[-1]
        self.grid[:b, :-c] = self.grid[:b, c:].copy()
        self.grid[:b, -c:] = grid
        self.ego[:b, :-e] = self.ego[:b, e:].copy()
        self.ego[:b, -e:] = ego
        return {"grid": self.grid[:b].copy(), "ego": self.ego[:b].copy()}


def load_state(path: str | Path) -> dict[str, th.Tensor]:
    """The policy's weights from a SB3 ``model.zip`` (its ``policy.pth``) or a state-dict file, weights only."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such file")
    try:
        if zipfile.is_zipfile(path):
            with zipfile.ZipFile(path) as z:
                names = z.namelist()
                if "policy.pth" in names:
                    blob = z.read("policy.pth")
                elif any(n.endswith("/data.pkl") for n in names):  # torch's own file (a zip too): a bare state dict
                    blob = path.read_bytes()
                else:
                    raise ModelFileError(f"{path}: a zip without policy.pth, not a stable-baselines3 model")
        else:
            blob = path.read_bytes()
        state = th.load(io.BytesIO(blob), map_location="cpu", weights_only=True)
    except ModelFileError:
        raise
    except pickle.UnpicklingError:  # a pickled object (refused by weights_only), or not a torch file at all
        raise ModelFileError(f"{path}: could not be loaded as weights only: it is not a torch state dict or it "
                             f"holds pickled objects, which densesumo never loads") from None
    except Exception as exc:  # a torn zip, a truncated file
        raise ModelFileError(f"{path}: could not be loaded ({type(exc).__name__}: {exc})") from None
    if not isinstance(state, dict) or not all(isinstance(v, th.Tensor) for v in state.values()):
        raise ModelFileError(f"{path}: holds no state dict of tensors")
    return state


def load_actor(path: str | Path, action: str = "mean") -> BetaActor:
    """The deterministic actor of the Beta policy saved at ``path``, taking the Beta's ``action`` (see the module
    docstring)."""
    return BetaActor(load_state(path), action)
