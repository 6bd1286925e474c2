"""Policies for RPO and SHAC: a reparameterised Gaussian actor in pre-tanh space, critics and their targets."""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn
from torch.nn import functional as F

from sb3_rpo.common.normalization import ObservationNormalizer

LOG_STD_MIN = -20.0
LOG_STD_MAX = 2.0


def build_mlp(
    input_dim: int, output_dim: int, hidden_sizes: list[int], activation_fn: type[nn.Module], layer_norm: bool
) -> nn.Sequential:
    """An MLP ``input -> [Linear -> (LayerNorm) -> activation] * len(hidden_sizes) -> Linear -> output``."""
    layers: list[nn.Module] = []
    last = input_dim
    for size in hidden_sizes:
        layers.append(nn.Linear(last, size))
        if layer_norm:
            layers.append(nn.LayerNorm(size))
        layers.append(activation_fn())
        last = size
    layers.append(nn.Linear(last, output_dim))
    return nn.Sequential(*layers)


def diagonal_gaussian_log_prob(u: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """:return: ``log N(u; mean, diag(std^2))``, summed over the last dimension"""
    z = (u - mean) / std
    return (-0.5 * z.square() - torch.log(std) - 0.5 * math.log(2 * math.pi)).sum(dim=-1)


def diagonal_gaussian_entropy(std: torch.Tensor) -> torch.Tensor:
    """:return: the entropy of ``N(., diag(std^2))``, summed over the last dimension"""
    return (torch.log(std) + 0.5 * math.log(2 * math.pi * math.e)).sum(dim=-1)


def squashed_gaussian_entropy_estimate(
    u: torch.Tensor, mean: torch.Tensor, std: torch.Tensor, log_action_scale: torch.Tensor
) -> torch.Tensor:
    """The one-sample entropy estimate ``-log pi(a|s)`` of the squashed action ``a = low + (tanh(u) + 1) * scale``,
    summed over the last dimension, in reparameterised form (SAPO's entropy term).

    With ``u = mean + std * eps``,
    ``-log pi(a|s) = sum(log std + eps^2 / 2 + log(2 pi) / 2 + log scale + log(1 - tanh(u)^2))``.
    The noise ``eps = (u - mean) / std`` is held fixed (detached), so the estimate depends on the parameters through
    ``std`` and through ``u`` only: its derivative in ``u`` is the tanh correction's, and ``log N(u; mean, std)``'s own
    dependence on ``u`` and ``mean``, which cancels along the reparameterised path, is never formed.

    :param u: pre-tanh actions (in the graph)
    :param mean: mean of the pre-tanh Gaussian
    :param std: its standard deviation (in the graph)
    :param log_action_scale: ``log((high - low) / 2)`` per action dimension
    """
    noise = ((u - mean) / std).detach()
    # log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), finite for any u
    log_tanh_derivative = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
    per_dimension = torch.log(std) + 0.5 * noise.square() + 0.5 * math.log(2 * math.pi) + log_action_scale
    return (per_dimension + log_tanh_derivative).sum(dim=-1)


def diagonal_gaussian_kl(mean_p: torch.Tensor, std_p: torch.Tensor, mean_q: torch.Tensor, std_q: torch.Tensor) -> torch.Tensor:
    """Closed-form ``KL(p || q)`` of two diagonal Gaussians, summed over the last dimension."""
    return (torch.log(std_q / std_p) + (std_p.square() + (mean_p - mean_q).square()) / (2 * std_q.square()) - 0.5).sum(dim=-1)


class GaussianActor(nn.Module):
    """``s -> (mu(s), sigma(s))`` of a Gaussian over pre-tanh actions ``u``.

    :param obs_dim: observation size
    :param action_dim: action size
    :param hidden_sizes: hidden layer sizes
    :param activation_fn: activation after each hidden layer
    :param layer_norm: whether a LayerNorm precedes each activation
    :param log_std_init: initial log standard deviation
    :param state_dependent_std: whether the std is a second head of the network (``True``) or a free
        parameter per action dimension (``False``)
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden_sizes: list[int],
        activation_fn: type[nn.Module],
        layer_norm: bool,
        log_std_init: float,
        state_dependent_std: bool,
    ) -> None:
        super().__init__()
        self.state_dependent_std = state_dependent_std
        self.action_dim = action_dim
        self.net = build_mlp(obs_dim, action_dim * (2 if state_dependent_std else 1), hidden_sizes, activation_fn, layer_norm)
        if state_dependent_std:
            head: nn.Linear = self.net[-1]  # type: ignore[assignment]
            with torch.no_grad():
                head.bias[action_dim:].fill_(log_std_init)
        else:
            self.log_std = nn.Parameter(torch.full((action_dim,), float(log_std_init)))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.net(obs)
        if self.state_dependent_std:
            mean, log_std = out[..., : self.action_dim], out[..., self.action_dim :]
        else:
            mean, log_std = out, self.log_std.expand_as(out)
        return mean, torch.exp(torch.clamp(log_std, LOG_STD_MIN, LOG_STD_MAX))


class RPOPolicy(BasePolicy):
    """Actor, critics, target critics and observation normaliser of RPO and SHAC.

    The actor is a Gaussian over pre-tanh actions ``u``; the env receives ``tanh(u)`` mapped onto the
    action bounds (``squash_output=True``, so SB3's ``predict`` rescales). Ratio, KL, entropy and noise
    regeneration all live in ``u`` space. The actor and the critics read normalised observations.

    :param observation_space: observation space (a ``Box``)
    :param action_space: action space (a bounded ``Box``)
    :param lr_schedule: learning-rate schedule of the actor
    :param critic_lr_schedule: learning-rate schedule of the critics (the actor's when None)
    :param net_arch: hidden sizes; a list for both networks, or ``dict(pi=[...], vf=[...])``
    :param activation_fn: activation function of the hidden layers
    :param layer_norm: whether hidden layers are followed by LayerNorm
    :param log_std_init: initial log standard deviation of the actor (SHAC: -1)
    :param state_dependent_std: whether the std is predicted from the state
    :param n_critics: number of critics (2 for twin critics)
    :param critic_reduction: how target values of several critics are combined: ``"mean"`` or ``"min"``
    :param normalize_observations: whether observations are normalised by running statistics
    :param observation_clip: normalised observations are clipped to ``[-observation_clip, observation_clip]``
    :param optimizer_class: optimizer of the actor and of the critics
    :param optimizer_kwargs: optimizer keyword arguments (default: ``betas=(0.7, 0.95)`` for Adam, as SHAC)
    :param fused_optimizer: run Adam and AdamW fused (``fused=True``: one kernel per step, and a step whose gradients
        are non-finite is skipped on the device, without the host reading them) unless ``optimizer_kwargs`` chooses
        ``fused`` or ``foreach`` itself; other optimizers are left as they are
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        critic_lr_schedule: Schedule | None = None,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.SiLU,
        layer_norm: bool = True,
        log_std_init: float = -1.0,
        state_dependent_std: bool = False,
        n_critics: int = 1,
        critic_reduction: str = "mean",
        normalize_observations: bool = True,
        observation_clip: float = 10.0,
        optimizer_class: type[torch.optim.Optimizer] = torch.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        fused_optimizer: bool = False,
    ) -> None:
        adam = optimizer_class in (torch.optim.Adam, torch.optim.AdamW)
        if optimizer_kwargs is None:
            optimizer_kwargs = {"betas": (0.7, 0.95)} if adam else {}
        build_kwargs = dict(optimizer_kwargs)
        if fused_optimizer and adam and not {"fused", "foreach"} & build_kwargs.keys():
            build_kwargs["fused"] = True
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=True,
            normalize_images=False,
        )
        if not isinstance(action_space, spaces.Box) or not np.all(np.isfinite([action_space.low, action_space.high])):
            raise ValueError(f"RPOPolicy needs a bounded Box action space, got {action_space}")
        if critic_reduction not in ("mean", "min"):
            raise ValueError(f"critic_reduction must be 'mean' or 'min', got {critic_reduction!r}")
        if n_critics < 1:
            raise ValueError(f"n_critics must be at least 1, got {n_critics}")
        if net_arch is None:
            net_arch = [400, 200, 100]
        if isinstance(net_arch, dict):
            actor_sizes, critic_sizes = list(net_arch.get("pi", [])), list(net_arch.get("vf", []))
        else:
            actor_sizes, critic_sizes = list(net_arch), list(net_arch)
        self.fused_optimizer = fused_optimizer
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.layer_norm = layer_norm
        self.log_std_init = log_std_init
        self.state_dependent_std = state_dependent_std
        self.n_critics = n_critics
        self.critic_reduction = critic_reduction
        self.normalize_observations = normalize_observations
        self.observation_clip = observation_clip

        obs_dim = int(np.prod(observation_space.shape))
        action_dim = int(np.prod(action_space.shape))
        self.obs_normalizer = ObservationNormalizer(obs_dim, enabled=normalize_observations, clip=observation_clip)
        self.actor = GaussianActor(
            obs_dim, action_dim, actor_sizes, activation_fn, layer_norm, log_std_init, state_dependent_std
        )
        self.critics = nn.ModuleList(
            [build_mlp(obs_dim, 1, critic_sizes, activation_fn, layer_norm) for _ in range(n_critics)]
        )
        self.target_critics = copy.deepcopy(self.critics)
        self.target_critics.requires_grad_(False)
        self.register_buffer("action_low", torch.as_tensor(action_space.low, dtype=torch.float32))
        self.register_buffer("action_high", torch.as_tensor(action_space.high, dtype=torch.float32))

        critic_lr_schedule = lr_schedule if critic_lr_schedule is None else critic_lr_schedule
        self.actor_optimizer = optimizer_class(self.actor.parameters(), lr=lr_schedule(1), **build_kwargs)
        self.critic_optimizer = optimizer_class(self.critics.parameters(), lr=critic_lr_schedule(1), **build_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        # SB3's base adds normalize_images, which this policy fixes (its observations are not images).
        data.pop("normalize_images", None)
        data.update(
            lr_schedule=self._dummy_schedule,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            layer_norm=self.layer_norm,
            log_std_init=self.log_std_init,
            state_dependent_std=self.state_dependent_std,
            n_critics=self.n_critics,
            critic_reduction=self.critic_reduction,
            normalize_observations=self.normalize_observations,
            observation_clip=self.observation_clip,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
            fused_optimizer=self.fused_optimizer,
        )
        return data

    # ----------------------------------------------------------------------------------------------
    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        """:return: observations normalised by the current (frozen) running statistics"""
        return self.obs_normalizer(obs)

    def distribution(self, normalized_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:return: mean and std of the Gaussian over pre-tanh actions"""
        return self.actor(normalized_obs)

    def squash(self, u: torch.Tensor) -> torch.Tensor:
        """Map pre-tanh actions onto the action bounds: ``low + (tanh(u) + 1) (high - low) / 2`` (differentiable)."""
        low = self.action_low.to(u.dtype)
        high = self.action_high.to(u.dtype)
        return low + (torch.tanh(u) + 1.0) * 0.5 * (high - low)

    @property
    def log_action_scale(self) -> torch.Tensor:
        """``log((high - low) / 2)``: the log-determinant per dimension of :meth:`squash` at ``u = 0``."""
        return torch.log(0.5 * (self.action_high - self.action_low))

    def values(self, normalized_obs: torch.Tensor) -> torch.Tensor:
        """:return: ``(n_critics, batch)`` values of every critic"""
        return torch.stack([critic(normalized_obs).squeeze(-1) for critic in self.critics])

    def target_values(self, normalized_obs: torch.Tensor) -> torch.Tensor:
        """:return: ``(batch,)`` target-critic values, combined by ``critic_reduction``"""
        values = torch.stack([critic(normalized_obs).squeeze(-1) for critic in self.target_critics])
        return values.min(dim=0).values if self.critic_reduction == "min" else values.mean(dim=0)

    def predict_values(self, obs: torch.Tensor) -> torch.Tensor:
        """:return: ``(batch, 1)`` value of raw observations (mean of the critics), as SB3's ``predict_values``"""
        return self.values(self.normalize(obs)).mean(dim=0).unsqueeze(-1)

    def forward(self, obs: torch.Tensor, deterministic: bool = False) -> torch.Tensor:
        return self._predict(obs, deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> torch.Tensor:
        # Actions in [-1, 1]: BasePolicy.predict maps them onto the bounds (squash_output=True).
        mean, std = self.distribution(self.normalize(observation.float()))  # type: ignore[union-attr]
        u = mean if deterministic else mean + std * torch.randn_like(mean)
        return torch.tanh(u)
