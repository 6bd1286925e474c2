"""The window's returns and the masked statistics the updates take over the valid samples of a window."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import torch

#: the param-group settings that choose an optimizer's implementation, kept when a state dict is loaded
OPTIMIZER_MODE_KEYS = ("fused", "foreach", "differentiable")


def window_discounts(dones: torch.Tensor, gamma: float, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """``gamma^(t - t0)`` of every step, ``t0`` the first step of its episode segment in the window: the weight of the
    step's reward in the window return (:func:`window_returns`).

    :param dones: ``(H, N)`` episode ends (termination or truncation)
    :param gamma: discount factor
    :param dtype: dtype of the discounts
    :return: ``(H, N)`` discounts
    """
    discount = torch.ones(dones.shape[1:], dtype=dtype, device=dones.device)
    discounts = []
    for t in range(dones.shape[0]):
        discounts.append(discount)
        discount = torch.where(dones[t], torch.ones_like(discount), discount * gamma)
    return torch.stack(discounts)


def window_returns(
    rewards: torch.Tensor, next_values: torch.Tensor, dones: torch.Tensor, gamma: float, discounts: torch.Tensor | None = None
) -> torch.Tensor:
    """The short-horizon return of each env over one window (docs/algorithm.md, step 2, eq. 1; SHAC's actor objective).

    ``R = sum_t gamma^(t - t0) r_t + gamma^(k) V(s_end)`` summed over the episode segments of the window: the
    discount restarts where an episode starts, and every segment is closed by its bootstrap, at an episode
    end and at the window's end.

    :param rewards: ``(H, N)`` rewards (differentiable)
    :param next_values: ``(H, N)`` value of the state after each step: the target critic's value of the
        final observation, already 0 after a termination (differentiable)
    :param dones: ``(H, N)`` episode ends (termination or truncation)
    :param gamma: discount factor
    :param discounts: :func:`window_discounts` of ``dones``, if already computed
    :return: ``(N,)`` window returns
    """
    if discounts is None:
        discounts = window_discounts(dones, gamma, rewards.dtype)
    closes = dones.clone()
    closes[-1] = True
    bootstrap = torch.where(closes, discounts * gamma * next_values, torch.zeros_like(next_values))
    return (discounts * rewards).sum(dim=0) + bootstrap.sum(dim=0)


def masked_mean(values: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` over the samples with ``valid == 1`` (the last dimension); 0 if there are none."""
    return (values * valid).sum(dim=-1) / valid.sum().clamp(min=1.0)


def masked_explained_variance(predicted: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """SB3's ``explained_variance`` (``1 - Var[target - predicted] / Var[target]``, NaN when ``Var[target]`` is 0) over
    the samples with ``valid == 1``, computed on the device."""
    weights = valid.reshape(-1)
    count = weights.sum().clamp(min=1.0)

    def variance(values: torch.Tensor) -> torch.Tensor:
        values = torch.where(weights > 0, values.reshape(-1), torch.zeros_like(weights))
        mean = (weights * values).sum() / count
        return (weights * (values - mean).square()).sum() / count

    target_variance = variance(target)
    explained = 1.0 - variance(target - predicted) / target_variance
    return torch.where(target_variance > 0, explained, torch.full_like(explained, float("nan")))


def detached(value: Any) -> Any:
    """``value`` with every tensor in it (also inside lists, tuples and dicts) detached from its graph."""
    if isinstance(value, torch.Tensor):
        return value.detach()
    if isinstance(value, dict):
        return {key: detached(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(detached(item) for item in value)
    return value


@contextmanager
def kept_optimizer_modes(optimizers: list[torch.optim.Optimizer]) -> Iterator[None]:
    """Load state dicts into ``optimizers`` inside this context and keep the implementation they were built with.

    ``load_state_dict()`` replaces the param groups' settings with the saved ones: a model saved with ``sync_free=False``
    brings ``fused=None`` into a model that steps with ``found_inf`` (and the reverse). An optimizer saved after a critic
    graph was captured also holds the graph's settings (a captured step, a learning rate in a CUDA tensor): the loading
    model captures its own graph, if any, and until then steps as usual.
    """
    modes = [[{key: group.get(key) for key in OPTIMIZER_MODE_KEYS} for group in opt.param_groups] for opt in optimizers]
    yield
    for optimizer, groups_mode in zip(optimizers, modes, strict=True):
        for group, mode in zip(optimizer.param_groups, groups_mode, strict=True):
            group.update(mode)
            if isinstance(group.get("lr"), torch.Tensor):
                group["lr"] = float(group["lr"])
            if group.get("capturable"):
                group["capturable"] = False
