"""Differentiable, natively batched simulation environments on NVIDIA Warp.

Importing this package registers the environments with Gymnasium:

- ``gymnasium.make_vec(id, num_envs=N, device=...)`` gives the batched torch env (differentiable),
- ``gymnasium.make(id)`` gives an ordinary numpy ``gymnasium.Env`` (a batch of one on the CPU).

The contract every env honours is in :mod:`warp_envs.protocol`.

Importing it also turns Warp's per-module load messages off (:func:`set_warp_verbose`), which would otherwise
interleave with a training log; set the environment variable ``WARP_ENVS_VERBOSE=1`` to keep them.
"""

import os

import warp

from warp_envs.protocol import DifferentiableVectorEnv, is_differentiable_env, missing_members
from warp_envs.registration import ENV_IDS, register_envs
from warp_envs.single_env import WarpSingleEnv
from warp_envs.vector_env import WarpVectorEnv, make_vector_env


def set_warp_verbose(verbose: bool) -> None:
    """Show or hide Warp's info messages (a line per kernel module loaded or compiled); warnings always show.

    :param verbose: whether to show them
    """
    if hasattr(warp.config, "log_level"):  # Warp 1.20 replaced config.quiet by a log level
        warp.config.log_level = warp.LOG_INFO if verbose else warp.LOG_WARNING
    else:
        warp.config.quiet = not verbose


register_envs()
set_warp_verbose(os.environ.get("WARP_ENVS_VERBOSE", "0").lower() not in ("", "0", "false", "no"))

__all__ = [
    "ENV_IDS",
    "DifferentiableVectorEnv",
    "WarpSingleEnv",
    "WarpVectorEnv",
    "is_differentiable_env",
    "make_vector_env",
    "missing_members",
    "register_envs",
    "set_warp_verbose",
]
