"""A Beta-distribution actor-critic for stable-baselines3 PPO (paper §III-C, Fig. 2; docs/benchmark.md, "PPO").

- :class:`GridEgoExtractor`: Conv2d(4→32, kernel 3 lanes × 9 cells, stride 4 along the road) on the
  (4, 3, 101) grid → 32 × 24 = 768 → Linear 64 → Linear 64, with the 9-value ego vector concatenated.
- :class:`BetaPolicy`: actor and critic each get their own extractor (no shared parameters, as the
  paper says trained more stably); actor head Linear 64 → Linear 64 → α, β = 1 + softplus(Linear) per
  action dimension; critic head Linear 64 → value. About 128k parameters.
- :class:`BetaDistribution`: a Beta per action dimension on [0, 1], mapped linearly onto ``Box(-1, 1)``
  (the env's action space, so SB3's clipping never changes an action). Deterministic = the Beta mean
  (the mode is 0/0 at α = β = 1).
- :class:`RecurrentBetaPolicy` (the ``e1-recurrent`` recipe, docs/ablation.md): the same network with an LSTM
  after each extractor whose output is *added* to the features (a residual memory, as many units as features).
  Its weights start at zero, so it outputs 0 and the policy acts exactly as the feedforward one it was started
  from; training grows it only as far as remembering earlier steps pays (sb3-contrib's ``RecurrentPPO``).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import torch as th
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn
from torch.distributions import Beta

from densesumo.actor import OCCUPANCY_MARK
from densesumo.config import OCCUPANCY
from densesumo.observation import EGO_VECTOR_NAMES, GRID_CHANNELS

_EPS = 1e-6
_LOG2 = math.log(2.0)


WIDTHS = dict(channels=32, hidden=64, pi=(64, 64), vf=(64,))
"""The paper's layer widths (the authors' network): grid channels, the grid branch's hidden units, the actor's and
the critic's MLP."""


class BetaDistribution(Distribution):
    """Independent Betas, one per action dimension, on [−1, 1] (x ∈ [0, 1] ↦ 2x − 1)."""

    def __init__(self, action_dim: int) -> None:
        super().__init__()
        self.action_dim = action_dim
        self.distribution: Beta | None = None

    def proba_distribution_net(self, latent_dim: int) -> nn.Module:
        """One linear layer giving the pre-softplus (α, β) of every dimension."""
        return nn.Linear(latent_dim, 2 * self.action_dim)

    def proba_distribution(self, params: th.Tensor) -> BetaDistribution:
        """Set α = 1 + softplus(·), β = 1 + softplus(·) from the head's output."""
        alpha, beta = th.chunk(1.0 + nn.functional.softplus(params), 2, dim=-1)
        # (no argument checks: α, β > 1 by construction and log_prob clamps into (0, 1); torch's checks cost
        # about a fifth of a rollout's forward pass and change no number)
        self.distribution = Beta(alpha, beta, validate_args=False)
        return self

    def log_prob(self, actions: th.Tensor) -> th.Tensor:
        """Log-density of actions in [−1, 1], summed over dimensions (clamped off the bounds)."""
        x = ((actions + 1.0) / 2.0).clamp(_EPS, 1.0 - _EPS)
        return (self.distribution.log_prob(x) - _LOG2).sum(dim=-1)

    def entropy(self) -> th.Tensor:
        """Analytic entropy on [−1, 1] (the Beta's plus log 2 per dimension)."""
        return (self.distribution.entropy() + _LOG2).sum(dim=-1)

    def sample(self) -> th.Tensor:
        return 2.0 * self.distribution.rsample() - 1.0

    def mode(self) -> th.Tensor:
        """The mean, our deterministic action."""
        return 2.0 * self.distribution.mean - 1.0

    def actions_from_params(self, params: th.Tensor, deterministic: bool = False) -> th.Tensor:
        self.proba_distribution(params)
        return self.get_actions(deterministic=deterministic)

    def log_prob_from_params(self, params: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        actions = self.actions_from_params(params)
        return actions, self.log_prob(actions)


class GridEgoExtractor(BaseFeaturesExtractor):
    """The authors' "others" branch on the grid, with the ego vector concatenated raw. ``occupancy``: the grid's
    encoding the policy reads (``"fraction"`` leaves a mark in its weights, :data:`OCCUPANCY_MARK`)."""

    def __init__(self, observation_space: gym.spaces.Dict, channels: int = WIDTHS["channels"],
                 hidden: int = WIDTHS["hidden"], occupancy: str = "binary") -> None:
        grid = observation_space["grid"]
        ego = observation_space["ego"]
        c, lanes, cells = grid.shape
        conv = nn.Conv2d(c, channels, kernel_size=(lanes, 9), stride=(1, 4))
        with th.no_grad():
            flat = conv(th.zeros(1, *grid.shape)).numel()
        super().__init__(observation_space, features_dim=hidden + ego.shape[0])
        self.grid_net = nn.Sequential(
            conv, nn.ReLU(), nn.Flatten(), nn.Linear(flat, hidden), nn.ReLU(), nn.Linear(hidden, hidden),
            nn.ReLU(),
        )
        self.conv_out = flat
        if occupancy not in OCCUPANCY:
            raise ValueError(f"occupancy={occupancy!r}: one of {', '.join(map(repr, OCCUPANCY))}")
        if occupancy == "fraction":
            self.register_buffer(OCCUPANCY_MARK, th.ones(()))

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        return th.cat([self.grid_net(obs["grid"]), obs["ego"]], dim=-1)


def _beta_defaults(action_space: gym.spaces.Space, kwargs: dict[str, Any]) -> None:
    """Check the action space and fill in the paper's network (unshared extractors, ReLU, its widths)."""
    if not isinstance(action_space, gym.spaces.Box) or not (
        (action_space.low == -1).all() and (action_space.high == 1).all()
    ):
        raise ValueError(f"a Beta policy needs the action space Box(-1, 1), got {action_space}")
    kwargs.setdefault("features_extractor_class", GridEgoExtractor)
    kwargs.setdefault("share_features_extractor", False)
    kwargs.setdefault("net_arch", dict(pi=list(WIDTHS["pi"]), vf=list(WIDTHS["vf"])))
    kwargs.setdefault("activation_fn", nn.ReLU)


class _BetaHeads:
    """The Beta head and the value head on the MLP, initialised as SB3's orthogonal scheme (a mixin for an
    ``ActorCriticPolicy``)."""

    def _build(self, lr_schedule) -> None:
        self.action_dist = BetaDistribution(int(self.action_space.shape[0]))
        self._build_mlp_extractor()
        self.action_net = self.action_dist.proba_distribution_net(self.mlp_extractor.latent_dim_pi)
        self.value_net = nn.Linear(self.mlp_extractor.latent_dim_vf, 1)
        if self.ortho_init:
            gains = {self.pi_features_extractor: math.sqrt(2), self.vf_features_extractor: math.sqrt(2),
                     self.mlp_extractor: math.sqrt(2), self.action_net: 0.01, self.value_net: 1.0}
            for module, gain in gains.items():
                module.apply(lambda m, g=gain: self.init_weights(m, gain=g))
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> BetaDistribution:
        return self.action_dist.proba_distribution(self.action_net(latent_pi))


class BetaPolicy(_BetaHeads, ActorCriticPolicy):
    """ActorCriticPolicy with a Beta action distribution and unshared actor / critic."""

    def __init__(self, observation_space: gym.spaces.Space, action_space: gym.spaces.Box, lr_schedule,
                 **kwargs: Any) -> None:
        _beta_defaults(action_space, kwargs)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)


FORGET_BIAS = 1.0
"""The LSTMs' forget-gate bias at the start (σ(1) = 0.73 of the memory kept per 0.2 s step; 0 would keep half)."""


class RecurrentBetaPolicy(_BetaHeads, RecurrentActorCriticPolicy):
    """:class:`BetaPolicy` with a residual LSTM after each extractor (actor and critic their own): the MLP reads
    features + LSTM output. Every LSTM weight starts at 0 (the forget bias at :data:`FORGET_BIAS`), so the output
    is 0 until training moves the weights from the cell input: started from a feedforward policy's weights
    (``densesumo.policies.recurrent_from``) it acts exactly as that policy did."""

    def __init__(self, observation_space: gym.spaces.Space, action_space: gym.spaces.Box, lr_schedule,
                 **kwargs: Any) -> None:
        _beta_defaults(action_space, kwargs)
        if kwargs["features_extractor_class"] is not GridEgoExtractor:
            raise ValueError("RecurrentBetaPolicy adds its LSTM to GridEgoExtractor's features")
        hidden = (kwargs.get("features_extractor_kwargs") or {}).get("hidden", WIDTHS["hidden"])
        kwargs["lstm_hidden_size"] = hidden + observation_space["ego"].shape[0]  # the residual: one unit a feature
        kwargs.setdefault("enable_critic_lstm", True)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)
        with th.no_grad():
            for lstm in (self.lstm_actor, self.lstm_critic):
                for p in lstm.parameters():
                    p.zero_()
                n = lstm.hidden_size  # torch's gate order: input, forget, cell, output
                lstm.bias_ih_l0[n:2 * n] = FORGET_BIAS

    @staticmethod
    def _process_sequence(features: th.Tensor, lstm_states: tuple[th.Tensor, th.Tensor], episode_starts: th.Tensor,
                          lstm: nn.LSTM) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        """The LSTM over each sequence, its output added to the features. sb3-contrib's minibatches are sequences
        cut where an episode starts, so a start is only ever a sequence's first step: then the memory of the
        sequences that start an episode is cleared and the LSTM runs over all steps in one call (sb3-contrib
        steps through them one call at a time whenever any episode starts). Otherwise, its way."""
        n_seq = lstm_states[0].shape[1]
        starts = episode_starts.reshape((n_seq, -1))
        if starts[:, 1:].any():
            out, states = RecurrentActorCriticPolicy._process_sequence(features, lstm_states, episode_starts, lstm)
        else:
            keep = (1.0 - starts[:, 0]).view(1, n_seq, 1)
            seq = features.reshape((n_seq, -1, lstm.input_size)).swapaxes(0, 1)
            out, states = lstm(seq, (keep * lstm_states[0], keep * lstm_states[1]))
            out = th.flatten(out.transpose(0, 1), start_dim=0, end_dim=1)
        return features + out, states  # the same row order (sequence by sequence, as sb3-contrib's)


def recurrent_from(state: dict[str, th.Tensor], like: dict[str, th.Tensor]) -> dict[str, th.Tensor]:
    """Weights of a :class:`RecurrentBetaPolicy` (a state dict, or its optimizer's moments by parameter name) that
    acts as the feedforward policy of ``state`` did: every layer of ``state``, the LSTMs as ``like`` has them (a
    fresh recurrent policy's: zero output). ``like`` gives the layers and their shapes."""
    out = {}
    for name, t in like.items():
        if name.startswith(("lstm_actor.", "lstm_critic.")):
            out[name] = t
        elif name not in state or state[name].shape != t.shape:
            raise ValueError(f"{name}: {tuple(t.shape)} in the recurrent policy, "
                             f"{tuple(state[name].shape) if name in state else 'missing'} in the feedforward one")
        else:
            out[name] = state[name]
    return out


def is_recurrent(state: dict[str, th.Tensor]) -> bool:
    """Whether a policy's weights have the actor's LSTM (:class:`RecurrentBetaPolicy`)."""
    return "lstm_actor.weight_ih_l0" in state


EGO_FEATURES = len(EGO_VECTOR_NAMES)


def frames_of(state: dict[str, th.Tensor]) -> int:
    """The frames a policy's weights see at once (its grid layer's input channels / 4)."""
    return int(state["pi_features_extractor.grid_net.0.weight"].shape[1]) // GRID_CHANNELS


def widen_history(tensors: dict[str, th.Tensor], history: int, frames: int) -> dict[str, th.Tensor]:
    """Weights of a policy of ``frames`` frames (a state dict, or its optimizer's moments by parameter name),
    widened for ``history`` frames so that the wider policy acts as the narrower one did: the frames it adds (the
    oldest, first in the stacks) get zero weights. The grid layers (``…grid_net.0.weight``: 4·h input channels)
    and the first layers after the extractors (``mlp_extractor.*_net.0.weight``: the grid features, then the
    9·h ego values) grow; every other tensor is kept."""
    if history < frames:
        raise ValueError(f"a policy of {frames} frames cannot be narrowed to {history}")
    out = {}
    for name, t in tensors.items():
        if name.endswith("grid_net.0.weight"):
            pad = th.zeros(t.shape[0], GRID_CHANNELS * (history - frames), *t.shape[2:], dtype=t.dtype)
            t = th.cat([pad, t], dim=1)
        elif name.startswith("mlp_extractor.") and name.endswith("_net.0.weight"):
            cut = t.shape[1] - EGO_FEATURES * frames  # the grid features, then the ego vectors
            pad = th.zeros(t.shape[0], EGO_FEATURES * (history - frames), dtype=t.dtype)
            t = th.cat([t[:, :cut], pad, t[:, cut:]], dim=1)
        out[name] = t
    return out


def policy_widths(width: int, occupancy: str = "binary") -> dict[str, Any]:
    """``BetaPolicy`` keyword arguments for every layer ``width`` times as wide as the paper's, reading the grid of
    ``occupancy`` (1 and ``"binary"``: none, the paper's network as the defaults build it)."""
    out: dict[str, Any] = {}
    if width != 1:
        out = dict(features_extractor_kwargs=dict(channels=WIDTHS["channels"] * width, hidden=WIDTHS["hidden"] * width),
                   net_arch=dict(pi=[n * width for n in WIDTHS["pi"]], vf=[n * width for n in WIDTHS["vf"]]))
    if occupancy != "binary":
        out.setdefault("features_extractor_kwargs", {})["occupancy"] = occupancy
    return out


def widen_layers(tensors: dict[str, th.Tensor], like: dict[str, th.Tensor], frames: int = 1) -> dict[str, th.Tensor]:
    """Weights of a policy (a state dict, or its optimizer's moments by parameter name) put into a wider network of
    the same layers, so that the wider one acts (and values) exactly as the narrower did: each layer's first units
    are the old ones and read only the old units below them; the units added read everything, with ``like``'s
    values (a fresh wider network's initialisation; for Adam's moments, what the trainer gives them), and nothing
    reads them yet, so they start to count only as training moves the weights on them. ``like`` gives every
    tensor's wider shape. The inputs of the first layers after the extractors (``mlp_extractor.*_net.0.weight``)
    are the grid features, then the 9·``frames`` ego values: the old grid features come first and the ego values
    last."""
    out = {}
    for name, new in like.items():
        old = tensors[name]
        if old.shape == new.shape:
            out[name] = old
            continue
        if old.dim() != new.dim() or any(o > n for o, n in zip(old.shape, new.shape, strict=True)):
            raise ValueError(f"{name}: {tuple(old.shape)} does not fit into {tuple(new.shape)}")
        t = new.detach().clone()
        rows = old.shape[0]
        if old.dim() == 1:
            t[:rows] = old
        else:
            n_old, n_new = old.shape[1], new.shape[1]
            cols = th.arange(n_old)
            if name.startswith("mlp_extractor.") and name.endswith("_net.0.weight"):  # grid features, then ego
                ego = EGO_FEATURES * frames
                cols = th.cat([th.arange(n_old - ego), th.arange(n_new - ego, n_new)])
            t[:rows] = 0.0  # the old units read no new unit
            t[:rows, cols] = old
        out[name] = t
    return out


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
