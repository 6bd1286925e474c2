"""The zoo's algorithm table, its YAML files and the checks of an env id against an algorithm.

rl-zoo3 takes new algorithms by assignment into its tables: ``rl_zoo3.ALGOS``, as its own documentation adds SBX's
algorithms, and the Optuna samplers and trial converters of ``rl_zoo3.hyperparams_opt``, which it looks up when a search
or a retrained trial starts. It has no entry-point group for them, and ``--gym-packages`` cannot stand in: rl-zoo3
imports those modules only after checking ``--algo`` against ``ALGOS``.
"""

from __future__ import annotations

import contextlib
import difflib
from collections.abc import Callable, Sequence

import gymnasium
import rl_zoo3
from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER

import warp_envs
from sb3_rpo.gippo import GIPPO
from sb3_rpo.hyperparams import hyperparams_dir
from sb3_rpo.rpo import RPO
from sb3_rpo.sapo import SAPO
from sb3_rpo.shac import SHAC
from sb3_rpo.zoo.samplers import (
    convert_gippo_params,
    convert_rpo_params,
    convert_sapo_params,
    convert_shac_params,
    sample_gippo_params,
    sample_rpo_params,
    sample_sapo_params,
    sample_shac_params,
)

#: the algorithms this package adds to rl-zoo3: name -> (class, sampler, converter)
ZOO_ALGOS: dict[str, tuple[type, Callable, Callable]] = {
    "rpo": (RPO, sample_rpo_params, convert_rpo_params),
    "shac": (SHAC, sample_shac_params, convert_shac_params),
    "sapo": (SAPO, sample_sapo_params, convert_sapo_params),
    "gippo": (GIPPO, sample_gippo_params, convert_gippo_params),
}

#: algorithms that backpropagate through the simulation and so need a differentiable env
DIFFERENTIABLE_ALGOS = frozenset(ZOO_ALGOS)


class ZooConfigError(ValueError):
    """A command line or YAML entry the zoo cannot run; the message says what to do."""


def register() -> None:
    """Add ``rpo``, ``shac``, ``sapo`` and ``gippo`` to rl-zoo3's algorithm, sampler and converter tables (again: a
    no-op)."""
    for name, (algo, sampler, converter) in ZOO_ALGOS.items():
        rl_zoo3.ALGOS[name] = algo
        HYPERPARAMS_SAMPLER[name] = sampler
        HYPERPARAMS_CONVERTER[name] = converter


def default_conf_file(algo: str) -> str | None:
    """:return: this package's YAML file of ``algo``, or None to leave rl-zoo3's default (its own file)"""
    with contextlib.suppress(FileNotFoundError):
        path = hyperparams_dir() / f"{algo}.yml"
        if path.is_file():
            return str(path)
    return None


def is_differentiable_id(env_id: str) -> bool:
    """Whether ``env_id`` is registered with a differentiable, natively batched vector entry point.

    This package's ids count without importing their modules (which may need an extra, e.g. Newton).
    """
    if env_id in warp_envs.ENV_IDS:
        return True
    if env_id not in gymnasium.registry:
        return False
    creator = gymnasium.spec(env_id).vector_entry_point
    if isinstance(creator, str):
        from gymnasium.envs.registration import load_env_creator

        try:
            creator = load_env_creator(creator)
        except (ImportError, AttributeError):
            return False
    return bool(getattr(creator, "is_differentiable", False))


def _close_ids(env_id: str, candidates: Sequence[str]) -> str:
    matches = difflib.get_close_matches(env_id, list(candidates), n=1, cutoff=0.5)
    return f" (did you mean {matches[0]!r}?)" if matches else ""


def check_env_id(env_id: str) -> None:
    """:raises ZooConfigError: if ``env_id`` is not registered, naming the closest id and this package's ids"""
    if env_id in gymnasium.registry:
        return
    hint = _close_ids(env_id, [*warp_envs.ENV_IDS, *gymnasium.registry])
    raise ZooConfigError(
        f"unknown env id {env_id!r}{hint}. The differentiable envs of this package are {', '.join(warp_envs.ENV_IDS)}; "
        "ids of other packages need that package imported: --gym-packages PACKAGE"
    )


def check_algo_env(algo: str, env_id: str) -> None:
    """:raises ZooConfigError: if ``algo`` needs a differentiable env and ``env_id`` is not one"""
    if algo in DIFFERENTIABLE_ALGOS and not is_differentiable_id(env_id):
        raise ZooConfigError(
            f"{algo} learns through the simulation and needs a differentiable, natively batched env, but {env_id!r} "
            f"is not one. Use one of this package's envs{_close_ids(env_id, warp_envs.ENV_IDS)}: "
            f"{', '.join(warp_envs.ENV_IDS)}; or train a model-free algorithm on {env_id!r}, e.g. --algo ppo"
        )
