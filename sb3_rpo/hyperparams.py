"""The shipped hyperparameters: ``hyperparams/<algo>.yml``, in rl-zoo3's format, found in the checkout or the wheel."""

from __future__ import annotations

import contextlib
import importlib.metadata
import sysconfig
from pathlib import Path
from typing import Any

#: name of the data-files folder of an installed wheel (``<prefix>/share/sb3-rpo/hyperparams``)
DATA_FOLDER = ("share", "sb3-rpo", "hyperparams")
#: entries of a YAML file that are not constructor keywords (rl-zoo3 reads them itself)
NOT_CONSTRUCTOR_KEYWORDS = ("n_timesteps", "policy", "n_envs", "normalize")


def hyperparams_dir() -> Path:
    """The folder of this package's YAML files: ``hyperparams/`` of the checkout, else that of the installed wheel.

    :raises FileNotFoundError: if neither is there
    """
    checkout = Path(__file__).resolve().parent.parent
    if (checkout / "pyproject.toml").is_file() and (checkout / "hyperparams").is_dir():
        return checkout / "hyperparams"
    # A wheel installs hyperparams/*.yml as data files, under the install scheme's data path.
    with contextlib.suppress(importlib.metadata.PackageNotFoundError):
        for file in importlib.metadata.distribution("sb3-rpo").files or ():
            if tuple(file.parts[-4:-1]) == DATA_FOLDER:
                return Path(str(file.locate())).resolve().parent
    data = Path(sysconfig.get_path("data")).joinpath(*DATA_FOLDER)
    if data.is_dir():
        return data
    raise FileNotFoundError(
        f"sb3-rpo's hyperparams/ folder is neither in the checkout ({checkout}) nor installed under {data}: "
        "reinstall the package, or pass --conf-file"
    )


def shipped_entry(algo: str, env_id: str, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``hyperparams/<algo>.yml`` entry of ``env_id`` with ``overrides`` applied, converted as rl-zoo3 converts it.

    ``lin_<x>`` becomes a linear schedule from ``x`` to 0 and a ``policy_kwargs`` string is evaluated, as rl-zoo3 does;
    :data:`NOT_CONSTRUCTOR_KEYWORDS` (``n_timesteps``, ``policy``, ...) stay in for the caller to take out.

    :param overrides: entries replacing the file's (before the conversions), like rl-zoo3's ``--hyperparams``
    :raises KeyError: if the file has no entry for ``env_id``
    """
    import yaml
    from stable_baselines3.common.utils import LinearSchedule
    from torch import nn  # noqa: F401  (policy_kwargs may name nn.ReLU)

    path = hyperparams_dir() / f"{algo}.yml"
    with open(path) as handle:
        entries = yaml.load(handle, Loader=yaml.UnsafeLoader)  # noqa: S506 - our own file, rl-zoo3's loader
    if env_id not in entries:
        raise KeyError(f"{path} has no entry for {env_id}; it has {', '.join(sorted(entries))}")
    settings = {**entries[env_id], **(overrides or {})}
    for key, value in list(settings.items()):
        if isinstance(value, str) and value.startswith("lin_"):
            settings[key] = LinearSchedule(float(value[4:]), 0.0, 1.0)
    if isinstance(settings.get("policy_kwargs"), str):
        settings["policy_kwargs"] = eval(settings["policy_kwargs"])  # noqa: S307 - rl-zoo3 does the same
    return settings
