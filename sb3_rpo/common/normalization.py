"""Running observation normalisation in torch, kept inside the policy so that it is saved with the model."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn


class ObservationNormalizer(nn.Module):
    """Normalise observations by a running mean and variance (parallel Welford update, as SB3's ``RunningMeanStd``).

    The statistics are buffers: they move with the policy between devices and are part of its ``state_dict``.
    They change only through :meth:`update`, which the algorithm calls after a rollout, so that they stay
    frozen while a rollout is differentiated. Normalisation itself is differentiable in the observation.

    :param obs_dim: size of an observation
    :param enabled: whether to normalise at all (``False``: identity)
    :param clip: normalised observations are clipped to ``[-clip, clip]``
    :param epsilon: added to the variance before the square root, and the initial count
    """

    mean: torch.Tensor
    var: torch.Tensor
    count: torch.Tensor

    def __init__(self, obs_dim: int, enabled: bool = True, clip: float = 10.0, epsilon: float = 1e-4) -> None:
        super().__init__()
        self.enabled = enabled
        self.clip = clip
        self.epsilon = epsilon
        self.register_buffer("mean", torch.zeros(obs_dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(obs_dim, dtype=torch.float64))
        self.register_buffer("count", torch.tensor(epsilon, dtype=torch.float64))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if not self.enabled:
            return obs
        mean = self.mean.to(obs.dtype)
        std = torch.sqrt(self.var + self.epsilon).to(obs.dtype)
        return torch.clamp((obs - mean) / std, -self.clip, self.clip)

    @torch.no_grad()
    def update(
        self,
        obs: torch.Tensor,
        mask: torch.Tensor | None = None,
        sum_over_ranks: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ) -> None:
        """Fold a batch of raw observations ``(..., obs_dim)`` into the statistics.

        :param obs: raw observations
        :param mask: which observations to fold in, broadcastable to ``obs.shape[:-1]`` (e.g. ``(num_envs,)`` for a
            window ``(H, num_envs, obs_dim)``); None for all. Applied as weights, never as an index, so that the
            update needs nothing from the host; an empty mask leaves the statistics as they are
        :param sum_over_ranks: under data parallelism, the sum of a tensor over the ranks
            (:meth:`~sb3_rpo.common.data_parallel.DataParallel.sum`): every rank then folds in the batch of all ranks
        """
        if not self.enabled:
            return
        obs_dim = self.mean.shape[0]
        flat = obs.detach().to(torch.float64).reshape(-1, obs_dim)
        if mask is None:
            weights = torch.ones(flat.shape[0], 1, dtype=torch.float64, device=flat.device)
        else:
            weights = torch.broadcast_to(mask.to(torch.float64), obs.shape[:-1]).reshape(-1, 1)
        batch_count = weights.sum()
        safe_count = batch_count.clamp(min=1.0)
        # zero weights must also silence non-finite rows (0 * inf is NaN)
        flat = torch.where(weights > 0, flat, torch.zeros_like(flat))
        batch_mean = (weights * flat).sum(dim=0) / safe_count
        batch_var = (weights * (flat - batch_mean).square()).sum(dim=0) / safe_count
        if sum_over_ranks is not None:
            # Chan et al.'s pairwise merge of the ranks' batches, through sums of count, count * mean and
            # count * (var + mean^2) (in float64, where the second moment's cancellation costs nothing here)
            sums = sum_over_ranks(torch.cat([batch_count.reshape(1), batch_count * batch_mean,
                                             batch_count * (batch_var + batch_mean.square())]))  # fmt: skip
            batch_count = sums[0]
            safe_count = batch_count.clamp(min=1.0)
            batch_mean = sums[1 : 1 + obs_dim] / safe_count
            batch_var = (sums[1 + obs_dim :] / safe_count - batch_mean.square()).clamp(min=0.0)
        self._fold(batch_count, batch_mean, batch_var)

    def _fold(self, batch_count: torch.Tensor | int, batch_mean: torch.Tensor, batch_var: torch.Tensor) -> None:
        """Parallel Welford step: merge a batch's count, mean and (biased) variance into the running ones."""
        delta = batch_mean - self.mean
        total = self.count + batch_count
        new_mean = self.mean + delta * batch_count / total
        m2 = self.var * self.count + batch_var * batch_count + delta.square() * self.count * batch_count / total
        self.mean.copy_(new_mean)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def extra_repr(self) -> str:
        return f"obs_dim={self.mean.shape[0]}, enabled={self.enabled}, clip={self.clip}"
