"""The batched simulation as rl-zoo3 builds envs: one SB3 VecEnv, its finished episodes in ``monitor.csv``."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

import torch
from stable_baselines3.common.monitor import ResultsWriter
from stable_baselines3.common.vec_env import VecEnv

from sb3_rpo.common.vec_env import SB3VecEnvAdapter, make_differentiable_vec_env


class EpisodeLog:
    """A differentiable vector env that writes every finished episode to ``monitor.csv`` in ``log_dir``.

    The file is SB3's ``Monitor`` format (``r, l, t``), one row per episode of any of the envs in the order they end,
    so that ``load_results`` and rl-zoo3's ``plot_train`` read one batched simulation as they read n monitored copies.
    It sits under the SB3 adapter, where RPO, SHAC and PPO all step, and changes nothing else: every other member is
    the wrapped env's, gradients included.

    :param env: a differentiable vector env (:mod:`warp_envs.protocol`)
    :param log_dir: folder of ``monitor.csv`` (created if needed)
    :param env_id: the env id, for the file's header
    """

    _own = frozenset({"env", "_writer", "_t_start"})

    def __init__(self, env: Any, log_dir: str, env_id: str) -> None:
        os.makedirs(log_dir, exist_ok=True)
        self._t_start = time.time()
        self._writer = ResultsWriter(log_dir, header={"t_start": self._t_start, "env_id": env_id})
        self.env = env

    def __getattr__(self, name: str) -> Any:
        if name in EpisodeLog._own:
            raise AttributeError(name)
        return getattr(self.env, name)

    def __setattr__(self, name: str, value: Any) -> None:
        # attributes set through the SB3 adapter (set_attr) belong to the env
        if name in EpisodeLog._own:
            object.__setattr__(self, name, value)
        else:
            setattr(self.env, name, value)

    def step(self, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, dict]:
        result = self.env.step(actions)
        info = result[4]
        finished = info.get("_episode")
        if finished is not None and bool(finished.any()):
            index = finished.nonzero().flatten()
            returns = info["episode"]["r"].detach()[index].cpu().tolist()
            lengths = info["episode"]["l"][index].cpu().tolist()
            elapsed = round(time.time() - self._t_start, 6)
            for episode_return, length in zip(returns, lengths, strict=True):
                self._writer.write_row({"r": round(float(episode_return), 6), "l": int(length), "t": elapsed})
        return result

    def close(self) -> None:
        self._writer.close()
        self.env.close()

    def __repr__(self) -> str:
        return f"EpisodeLog({self.env!r})"


def make_batched_env(
    env_id: str,
    n_envs: int,
    device: str | torch.device = "cpu",
    seed: int | None = None,
    env_kwargs: dict[str, Any] | None = None,
    log_dir: str | None = None,
) -> SB3VecEnvAdapter:
    """One natively batched simulation of ``n_envs`` envs as an SB3 VecEnv, optionally logging episodes to a monitor file.

    :param env_id: a differentiable env id
    :param n_envs: number of envs simulated together
    :param device: torch device of the simulation
    :param seed: seed of the first reset
    :param env_kwargs: keyword arguments of the env's constructor
    :param log_dir: folder of ``monitor.csv``; None for no file
    """
    adapter = make_differentiable_vec_env(env_id, n_envs=n_envs, device=device, seed=seed, env_kwargs=env_kwargs)
    if log_dir is None:
        return adapter
    logged = SB3VecEnvAdapter(EpisodeLog(adapter.torch_env, log_dir, env_id))
    logged.seed(seed)
    return logged


def _handing_over(env: VecEnv) -> Callable[..., VecEnv]:
    """A stand-in for a VecEnv class, as rl-zoo3's vec-env hook expects: it returns the batched ``env`` built already,
    and never calls the per-env constructors it is given (no numpy copies are made)."""

    def vec_env_class(env_fns: list[Callable], **_: Any) -> VecEnv:
        if len(env_fns) != env.num_envs:
            raise RuntimeError(f"rl-zoo3 asked for {len(env_fns)} envs, the batched simulation has {env.num_envs}")
        return env

    return vec_env_class
