"""rl-zoo3 and Optuna for RPO, SHAC, SAPO and PPO on the Warp envs: ``python -m sb3_rpo.zoo train|enjoy|record_video <args>``.

The same as rl-zoo3's ``train``, ``enjoy`` and ``record_video`` (every argument of theirs works), with these differences:

- ``rpo``, ``shac`` and ``sapo`` are in rl-zoo3's algorithm table, with Optuna samplers and trial converters
  (:mod:`sb3_rpo.zoo_samplers`);
- the YAML files default to this package's ``hyperparams/`` (an explicit ``--conf-file`` wins);
- a differentiable Warp env id is built as ONE natively batched simulation of ``n_envs`` envs
  (:func:`~sb3_rpo.vec_env.make_differentiable_vec_env`), for any algorithm, ppo included, for training,
  evaluation, optimisation and enjoy. It is handed to rl-zoo3 through its vec-env hook (``vec_env_class``, the
  class rl-zoo3's ``make_vec_env`` builds the env with), so rl-zoo3's own wrappers still apply to it. Finished
  episodes go to ``monitor.csv`` in the run's folder, SB3's ``Monitor`` format, for rl-zoo3's plot scripts;
- a few rl-zoo3 rough edges are handled: ``--trial-id 0``, trials of killed workers left ``RUNNING``, trials that
  diverge (pruned rather than ending the worker), workers racing to create a new database's tables, and errors
  that say what to do;
- ``enjoy`` shows the env in a window (``render_mode="human"``) where there is a display, and runs with
  ``--no-render`` where there is none; ``record_video`` writes an MP4 (SB3's ``VecVideoRecorder``), or with ``--gif``
  an animated GIF (``--gif-width`` pixels wide), of a trained model; both need the ``render`` extra;
- rl-zoo3's plot scripts are passed through (``plot_train``, ``all_plots``, ``plot_from_file``), with ``--save FILE``
  to write the figures rather than show them.

This module only talks to the env through :mod:`warp_envs.protocol` and Gymnasium's registry. Nothing in the package
imports it; usage is in ``docs/zoo.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import importlib
import importlib.metadata
import importlib.util
import inspect
import os
import random
import runpy
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import stable_baselines3.common.vec_env as sb3_vec_env
import torch
import yaml
from stable_baselines3.common.monitor import ResultsWriter
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env import VecEnv

try:
    import optuna
    import rl_zoo3.enjoy
    import rl_zoo3.train
    import rl_zoo3.utils
    from huggingface_sb3 import EnvironmentName
    from optuna.trial import TrialState
    from rl_zoo3.exp_manager import ExperimentManager
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
    from rl_zoo3.utils import ALGOS, SimpleLinearSchedule, get_model_path
except ImportError as error:  # pragma: no cover - depends on the installation
    raise ImportError(f"sb3_rpo.zoo needs the zoo extra ({error}): pip install 'sb3-rpo[zoo]'") from error

import warp_envs
from sb3_rpo.hyperparams import hyperparams_dir
from sb3_rpo.rpo import RPO, NonFiniteTrainingError
from sb3_rpo.sapo import SAPO
from sb3_rpo.shac import SHAC
from sb3_rpo.vec_env import SB3VecEnvAdapter, make_differentiable_vec_env
from sb3_rpo.zoo_samplers import (
    convert_rpo_params,
    convert_sapo_params,
    convert_shac_params,
    sample_rpo_params,
    sample_sapo_params,
    sample_shac_params,
    suggest_n_envs,
)
from warp_envs.rendering import has_display

#: the algorithms this package adds to rl-zoo3: name -> (class, sampler, converter)
ZOO_ALGOS: dict[str, tuple[type, Callable, Callable]] = {
    "rpo": (RPO, sample_rpo_params, convert_rpo_params),
    "shac": (SHAC, sample_shac_params, convert_shac_params),
    "sapo": (SAPO, sample_sapo_params, convert_sapo_params),
}

#: algorithms that backpropagate through the simulation and so need a differentiable env
DIFFERENTIABLE_ALGOS = frozenset(ZOO_ALGOS)

#: hyperparameters that may be a schedule string ``lin_<initial value>``, besides rl-zoo3's own
SCHEDULE_KEYS = ("critic_learning_rate", "clip_range_low", "clip_range_high")

COMMANDS = ("train", "enjoy", "record_video")
#: rl-zoo3's plot scripts, passed through (with ``--save FILE``)
PLOT_COMMANDS = ("plot_train", "all_plots", "plot_from_file")


class ZooConfigError(ValueError):
    """A command line or YAML entry the zoo cannot run; the message says what to do."""


# --------------------------------------------------------------------------------------------------
# Registration and files
# --------------------------------------------------------------------------------------------------
def register() -> None:
    """Add ``rpo``, ``shac`` and ``sapo`` to rl-zoo3's algorithm, sampler and converter tables (again is a no-op)."""
    for name, (algo, sampler, converter) in ZOO_ALGOS.items():
        ALGOS[name] = algo
        HYPERPARAMS_SAMPLER[name] = sampler
        HYPERPARAMS_CONVERTER[name] = converter


def default_conf_file(algo: str) -> str | None:
    """:return: this package's YAML file of ``algo``, or None to leave rl-zoo3's default (its own file)"""
    with contextlib.suppress(FileNotFoundError):
        path = hyperparams_dir() / f"{algo}.yml"
        if path.is_file():
            return str(path)
    return None


# --------------------------------------------------------------------------------------------------
# Envs
# --------------------------------------------------------------------------------------------------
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


# --------------------------------------------------------------------------------------------------
# Optuna storage
# --------------------------------------------------------------------------------------------------
def storage_url(storage: str) -> str:
    """rl-zoo3's storage argument, with ``postgresql://`` pointed at psycopg 3 when psycopg2 is missing.

    SQLAlchemy's default PostgreSQL driver is psycopg2; the zoo extra installs psycopg (3).
    """
    for prefix in ("postgresql://", "postgres://"):
        if (
            storage.startswith(prefix)
            and importlib.util.find_spec("psycopg2") is None
            and importlib.util.find_spec("psycopg") is not None
        ):
            return "postgresql+psycopg://" + storage[len(prefix) :]
    return storage


def open_storage(storage: str) -> optuna.storages.BaseStorage:
    """The Optuna storage of rl-zoo3's ``--storage``: a journal file when it ends in ``.log`` (rl-zoo3's rule), else a
    database URL."""
    if storage.endswith(".log"):
        Path(storage).parent.mkdir(parents=True, exist_ok=True)
        return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(storage))
    from sqlalchemy.exc import IntegrityError, ProgrammingError

    attempts = 5
    for attempt in range(attempts):
        try:
            return optuna.storages.RDBStorage(storage_url(storage))
        except (IntegrityError, ProgrammingError):
            # Workers started together on a new database race to create Optuna's tables; the loser finds them made.
            if attempt == attempts - 1:
                raise
            time.sleep(0.2 + random.random())
    raise AssertionError("unreachable")


def _this_machine() -> str:
    # The pid namespace tells containers sharing a host name apart; a pid only means something inside one.
    try:
        namespace = os.readlink("/proc/self/ns/pid")
    except OSError:
        namespace = ""
    return f"{socket.gethostname()} {namespace}".strip()


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def fail_trials_of_dead_workers(storage: str | optuna.storages.BaseStorage, study_name: str) -> list[int]:
    """Mark ``FAIL`` the ``RUNNING`` trials whose worker ran on this machine and no longer exists.

    A worker killed mid-trial leaves its trial ``RUNNING`` for ever: Optuna's heartbeat, which would notice, is not
    switched on by rl-zoo3. Workers record ``worker_machine`` and ``worker_pid`` on their trials, so the next worker
    started on the same machine can tell. Finished trials are not touched.

    :param storage: rl-zoo3's ``--storage`` (a ``.log`` journal file or a database URL), or the storage itself
    :param study_name: the study
    :return: the numbers of the trials marked ``FAIL``
    """
    optuna_storage = open_storage(storage) if isinstance(storage, str) else storage
    try:
        study_id = optuna_storage.get_study_id_from_name(study_name)
    except KeyError:
        return []
    machine = _this_machine()
    failed = []
    for trial in optuna_storage.get_all_trials(study_id, deepcopy=False, states=(TrialState.RUNNING,)):
        pid = trial.user_attrs.get("worker_pid")
        if trial.user_attrs.get("worker_machine") != machine or not isinstance(pid, int) or _process_alive(pid):
            continue
        trial_id = optuna_storage.get_trial_id_from_study_id_trial_number(study_id, trial.number)
        # another worker may have done it in between (Optuna raises UpdateFinishedTrialError, a RuntimeError)
        with contextlib.suppress(RuntimeError):
            optuna_storage.set_trial_user_attr(trial_id, "failed_because", f"its worker (pid {pid}) died")
            if optuna_storage.set_trial_state_values(trial_id, TrialState.FAIL):
                failed.append(trial.number)
    return failed


# --------------------------------------------------------------------------------------------------
# rl-zoo3's experiment manager, with the Warp envs
# --------------------------------------------------------------------------------------------------
class ZooExperimentManager(ExperimentManager):
    """rl-zoo3's :class:`~rl_zoo3.exp_manager.ExperimentManager` that builds differentiable env ids natively batched.

    Takes rl-zoo3's arguments; ``config=None`` means this package's YAML file of the algorithm.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        bound = inspect.signature(ExperimentManager.__init__).bind(self, *args, **kwargs)
        arguments = bound.arguments
        arguments["config"] = arguments.get("config") or default_conf_file(arguments["algo"])
        if arguments.get("storage"):
            arguments["storage"] = storage_url(arguments["storage"])
        super().__init__(*bound.args[1:], **bound.kwargs)
        self._env_lock = threading.Lock()

    def learn(self, model: Any) -> None:
        """rl-zoo3's ``learn``; with ``--trained-agent`` the run goes on: ``-n`` more steps, counters and schedules continued.

        rl-zoo3 itself restarts the step count of a loaded agent (``reset_num_timesteps=True``), so its learning-rate
        schedule would start over and its logs and evaluations would begin again at step 0.
        """
        if not self.continue_training:
            super().learn(model)
            return
        learn = model.learn

        def continued(*args: Any, **kwargs: Any) -> Any:
            return learn(*args, **{**kwargs, "reset_num_timesteps": False})

        model.learn = continued
        try:
            super().learn(model)
        finally:
            del model.learn

    # Hyperparameters ----------------------------------------------------------------------------
    def setup_experiment(self) -> tuple[Any, dict[str, Any]] | None:
        check_algo_env(self.algo, self.env_name.gym_id)
        if self.trial_id is not None and not (self.storage and self.study_name):
            raise ZooConfigError("--trial-id reads the trial from a study: pass --storage and --study-name too")
        if self.optimize_hyperparameters and self.n_jobs > 1 and self.algo in DIFFERENTIABLE_ALGOS:
            raise ZooConfigError(
                "--n-jobs > 1 runs trials in threads of one process, but each trial of rpo/shac picks its own number of "
                "envs: start several workers on one --storage and --study-name instead (docs/zoo.md)"
            )
        return super().setup_experiment()

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        self._check_conf_entry()
        if self.trial_id is None:
            return super().read_hyperparameters()
        # rl-zoo3 applies the trial under `if self.trial_id:`, which skips trial 0: apply it here, where rl-zoo3 would,
        # under the command line's -params.
        assert self.storage is not None and self.study_name is not None
        trial_hyperparams = self._trial_hyperparams(self.storage, self.study_name, self.trial_id)
        custom, trial_id = self.custom_hyperparams, self.trial_id
        self.custom_hyperparams, self.trial_id = {**trial_hyperparams, **(custom or {})}, None
        try:
            return super().read_hyperparameters()
        finally:
            self.custom_hyperparams, self.trial_id = custom, trial_id

    def _trial_hyperparams(self, storage: str, study_name: str, trial_id: int) -> dict[str, Any]:
        try:
            study = optuna.load_study(storage=open_storage(storage), study_name=study_name)
        except KeyError as error:
            raise ZooConfigError(f"there is no study {study_name!r} in {storage}") from error
        trials = study.trials
        if not 0 <= trial_id < len(trials):
            raise ZooConfigError(
                f"study {study_name!r} has {len(trials)} trials (numbers 0 to {len(trials) - 1}), no trial {trial_id}"
            )
        trial = trials[trial_id]
        print(f"Retraining trial {trial.number} of study {study_name!r} ({trial.state.name}, value {trial.value})")
        return HYPERPARAMS_CONVERTER[self.algo](trial.params)

    def _check_conf_entry(self) -> None:
        if not self.config.endswith((".yml", ".yaml")):
            return
        env_id = self.env_name.gym_id
        if not os.path.isfile(self.config):
            raise ZooConfigError(f"the hyperparameter file {self.config} does not exist")
        with open(self.config) as handle:
            entries = yaml.safe_load(handle) or {}
        if env_id not in entries and "default" not in entries and not self._is_atari:
            hint = ""
            zoo_file = Path(rl_zoo3.train.__file__).parent / "hyperparams" / f"{self.algo}.yml"
            if zoo_file.is_file() and env_id in (yaml.safe_load(zoo_file.read_text()) or {}):
                hint = f" rl-zoo3's own file has one: --conf-file {zoo_file}."
            raise ZooConfigError(
                f"{self.config} has no entry for {env_id!r}. Add one (n_timesteps and policy are required; copy "
                f"another env's entry to start) or pass --conf-file with a file that has one.{hint}"
            )
        entry = entries.get(env_id, entries.get("default")) or {}
        if "n_timesteps" not in entry and self.n_timesteps <= 0:
            raise ZooConfigError(f"the entry {env_id!r} of {self.config} lacks n_timesteps: add it, or pass -n STEPS")

    @staticmethod
    def _preprocess_schedules(hyperparams: dict[str, Any]) -> dict[str, Any]:
        hyperparams = ExperimentManager._preprocess_schedules(hyperparams)
        # RPO's other schedules take rl-zoo3's "lin_<initial value>" too; floats and None go through as they are.
        for key in SCHEDULE_KEYS:
            value = hyperparams.get(key)
            if isinstance(value, str):
                kind, _, initial = value.partition("_")
                if kind != "lin" or not initial:
                    raise ZooConfigError(f"{key}: {value!r} is neither a number nor 'lin_<initial value>'")
                hyperparams[key] = SimpleLinearSchedule(initial)
        return hyperparams

    # Envs ---------------------------------------------------------------------------------------
    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        env_id = self.env_name.gym_id
        if not is_differentiable_id(env_id):
            return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        if self.env_wrapper is not None:
            raise ZooConfigError(
                f"env_wrapper wraps single numpy envs, but {env_id!r} is one batched simulation: remove env_wrapper from "
                "its YAML entry (vec_env_wrapper works, for algorithms that accept wrappers)"
            )
        env_kwargs = self.eval_env_kwargs if eval_env else self.env_kwargs
        log_dir = None if eval_env or no_log else self.save_path
        batched = make_batched_env(env_id, n_envs, get_device(self.device), self.seed, env_kwargs, log_dir)
        # Through rl-zoo3's own path, so that its VecEnv wrappers (vec_env_wrapper, normalize, frame_stack) still apply.
        with self._env_lock:
            vec_env_class, self.vec_env_class = self.vec_env_class, _handing_over(batched)  # type: ignore[assignment]
            try:
                return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
            finally:
                self.vec_env_class = vec_env_class

    # Optimisation -------------------------------------------------------------------------------
    def objective(self, trial: optuna.Trial) -> float:
        trial.set_user_attr("worker_machine", _this_machine())
        trial.set_user_attr("worker_pid", os.getpid())
        if self.algo in DIFFERENTIABLE_ALGOS:
            # rl-zoo3 builds the trial's env from self.n_envs (and scales the evaluation frequency by it)
            self.n_envs = suggest_n_envs(trial)
        try:
            return super().objective(trial)
        except NonFiniteTrainingError as error:
            # a diverging trial is a bad sample, as rl-zoo3 treats NaN errors: prune it and go on with the study
            trial.set_user_attr("pruned_because", str(error)[:1000])
            print(f"Trial {trial.number} diverged: {error}")
            raise optuna.TrialPruned(str(error)) from error

    def hyperparameters_optimization(self) -> None:
        if self.storage:
            # opening it first creates a new database's tables, safely against workers starting at the same time
            storage = open_storage(self.storage)
            if self.study_name:
                failed = fail_trials_of_dead_workers(storage, self.study_name)
                if failed:
                    print(f"Marked FAIL the trials {failed}, left RUNNING by workers of this machine that died")
        super().hyperparameters_optimization()


# --------------------------------------------------------------------------------------------------
# enjoy
# --------------------------------------------------------------------------------------------------
def _batched_test_env(create_test_env: Callable[..., VecEnv]) -> Callable[..., VecEnv]:
    """rl-zoo3's ``create_test_env``, building differentiable env ids as one batched simulation (on the CPU: enjoy
    steps numpy arrays one step at a time)."""

    def batched_test_env(env_id: str, n_envs: int = 1, *args: Any, **kwargs: Any) -> VecEnv:
        if not is_differentiable_id(env_id):
            return create_test_env(env_id, n_envs, *args, **kwargs)
        names = ("stats_path", "seed", "log_dir", "should_render", "hyperparams", "env_kwargs", "vec_env_cls")
        kwargs.update(zip(names, args, strict=False))
        env_kwargs = dict(kwargs.get("env_kwargs") or {})
        # rl-zoo3 asks for "human" through should_render (create_test_env), record_video for "rgb_array" in env_kwargs
        render_mode = env_kwargs.pop("render_mode", "human" if kwargs.get("should_render", True) else None)
        batched_kwargs = env_kwargs if render_mode is None else {**env_kwargs, "render_mode": render_mode}
        batched = make_batched_env(env_id, n_envs, "cpu", kwargs.get("seed", 0), batched_kwargs, kwargs.get("log_dir"))
        kwargs.update(env_kwargs=env_kwargs, should_render=False, vec_env_cls=_handing_over(batched))
        return create_test_env(env_id, n_envs, **kwargs)

    return batched_test_env


def _check_trained_model(args: argparse.Namespace) -> None:
    # rl-zoo3 downloads a missing model from the Hugging Face hub, where none of ours is: say what to do instead.
    if args.algo not in DIFFERENTIABLE_ALGOS and not is_differentiable_id(args.env):
        return
    try:
        get_model_path(
            args.exp_id,
            args.folder,
            args.algo,
            EnvironmentName(args.env),
            args.load_best,
            args.load_checkpoint,
            args.load_last_checkpoint,
        )
    except (AssertionError, ValueError) as error:
        raise ZooConfigError(
            f"no trained {args.algo} model for {args.env} in {args.folder!r} ({error}). Train one first, "
            f"e.g. `sb3-rpo-zoo train --algo {args.algo} --env {args.env} -f logs`, then pass the same folder: -f logs"
        ) from error


# --------------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------------
def _gif_arguments(argv: Sequence[str]) -> tuple[list[str], int | None]:
    """:return: ``argv`` without this bridge's ``--gif [--gif-width N]`` and the GIF's width (``None``: no ``--gif``)"""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--gif", action="store_true")
    parser.add_argument("--gif-width", type=int, default=None)
    known, rest = parser.parse_known_args(argv)
    if known.gif_width is not None and not known.gif:
        raise ZooConfigError("--gif-width goes with --gif (an MP4 keeps the frames' size)")
    if known.gif_width is not None and known.gif_width < 1:
        raise ZooConfigError(f"--gif-width must be a positive number of pixels, got {known.gif_width}")
    if not known.gif:
        return rest, None
    return rest, known.gif_width or 0


def _gif_recorder(width: int) -> type:
    """SB3's ``VecVideoRecorder`` writing an animated GIF (Pillow) instead of an MP4 (moviepy); ``width`` 0 keeps the
    frames' width."""
    from stable_baselines3.common.vec_env import VecVideoRecorder

    from sb3_rpo.video import write_gif

    class GifVideoRecorder(VecVideoRecorder):
        def _start_video_recorder(self) -> None:
            super()._start_video_recorder()
            self.video_path = str(Path(self.video_path).with_suffix(".gif"))

        def _stop_recording(self) -> None:
            if self.recorded_frames:  # step_wait has said where
                write_gif(self.video_path, np.stack(self.recorded_frames), self.frames_per_sec, width or None)
            self.recorded_frames = []
            self.recording = False

    return GifVideoRecorder


def _peek(command: str, argv: Sequence[str]) -> argparse.Namespace:
    """The arguments the bridge needs before rl-zoo3 parses the command line (with rl-zoo3's defaults)."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--gym-packages", nargs="+", default=[])
    if command in ("enjoy", "record_video"):
        parser.add_argument("-f", "--folder", default="rl-trained-agents")
        parser.add_argument("--exp-id", type=int, default=0)
        parser.add_argument("--load-best", action="store_true")
        parser.add_argument("--load-checkpoint", type=int)
        parser.add_argument("--load-last-checkpoint", action="store_true")
        parser.add_argument("--no-render", action="store_true")
    args, _ = parser.parse_known_args(argv)
    return args


@contextlib.contextmanager
def _patched(owner: Any, name: str, value: Any) -> Iterator[None]:
    previous = getattr(owner, name)
    setattr(owner, name, value)
    try:
        yield
    finally:
        setattr(owner, name, previous)


@contextlib.contextmanager
def _argv(program: str, argv: Sequence[str]) -> Iterator[None]:
    previous = sys.argv
    sys.argv = [program, *argv]
    try:
        yield
    finally:
        sys.argv = previous


def run(command: str, argv: Sequence[str]) -> None:
    """Run rl-zoo3's ``train`` or ``enjoy`` with the bridge in place.

    :param command: ``"train"``, ``"enjoy"`` or ``"record_video"``
    :param argv: rl-zoo3's arguments of that command
    :raises ZooConfigError: for an unknown env id, an algorithm/env mismatch, a missing YAML entry or model
    """
    register()
    argv = list(argv)
    peeked = _peek(command, argv)
    for module in peeked.gym_packages:
        importlib.import_module(module)
    check_env_id(peeked.env)
    check_algo_env(peeked.algo, peeked.env)
    program = f"{Path(sys.argv[0]).name} {command}"
    if command == "train":
        with _patched(rl_zoo3.train, "ExperimentManager", ZooExperimentManager), _argv(program, argv):
            rl_zoo3.train.train()
    elif command == "enjoy":
        _check_trained_model(peeked)
        if is_differentiable_id(peeked.env) and not peeked.no_render and not has_display():
            print(
                f"no display to show {peeked.env} in: running with --no-render "
                f"(`sb3-rpo-zoo record_video --algo {peeked.algo} --env {peeked.env} ...` writes a video instead)"
            )
            argv.append("--no-render")
        batched = _batched_test_env(rl_zoo3.enjoy.create_test_env)
        with _patched(rl_zoo3.enjoy, "create_test_env", batched), _argv(program, argv):
            rl_zoo3.enjoy.enjoy()
    elif command == "record_video":
        _check_trained_model(peeked)
        argv, gif_width = _gif_arguments(argv)
        # record_video is a script: it runs as __main__ and binds create_test_env from rl_zoo3.utils when it starts
        batched = _batched_test_env(rl_zoo3.utils.create_test_env)
        with contextlib.ExitStack() as stack:
            stack.enter_context(_patched(rl_zoo3.utils, "create_test_env", batched))
            if gif_width is not None:
                stack.enter_context(_patched(sb3_vec_env, "VecVideoRecorder", _gif_recorder(gif_width)))
            stack.enter_context(_argv(program, argv))
            runpy.run_module("rl_zoo3.record_video", run_name="__main__", alter_sys=False)
    else:
        raise ZooConfigError(f"unknown command {command!r}: use one of {', '.join(COMMANDS)}")


def plot(command: str, argv: Sequence[str]) -> list[str]:
    """Run one of rl-zoo3's plot scripts; with ``--save FILE`` the figures it would show are written to files instead.

    :param command: ``"plot_train"``, ``"all_plots"`` or ``"plot_from_file"``
    :param argv: the script's arguments, and optionally ``--save FILE`` (several figures: ``FILE`` with ``-1``, ``-2``
        ... before the suffix)
    :return: the files written
    """
    if command not in PLOT_COMMANDS:
        raise ZooConfigError(f"unknown plot command {command!r}: use one of {', '.join(PLOT_COMMANDS)}")
    argv = list(argv)
    save = None
    if "--save" in argv:
        index = argv.index("--save")
        if index + 1 >= len(argv):
            raise ZooConfigError("--save needs a file name, e.g. --save curve.png")
        save = Path(argv.pop(index + 1))
        argv.pop(index)
    import matplotlib

    if save is not None:
        matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    script = getattr(importlib.import_module(f"rl_zoo3.plots.{command}"), command)
    written: list[str] = []

    def save_figures() -> None:
        figures = [plt.figure(number) for number in plt.get_fignums()]
        for index, figure in enumerate(figures, start=1):
            path = save if len(figures) == 1 else save.with_name(f"{save.stem}-{index}{save.suffix}")  # type: ignore[union-attr]
            path.parent.mkdir(parents=True, exist_ok=True)
            figure.savefig(path, dpi=120, bbox_inches="tight")
            written.append(str(path))
        plt.close("all")

    with contextlib.ExitStack() as stack:
        if save is not None:
            stack.enter_context(_patched(plt, "show", save_figures))
        stack.enter_context(_argv(f"{Path(sys.argv[0]).name} {command}", argv))
        script()
    return written


USAGE = """usage: sb3-rpo-zoo {train,enjoy,record_video} [rl-zoo3 arguments]   (or: python -m sb3_rpo.zoo ...)
       sb3-rpo-zoo {plot_train,all_plots,plot_from_file} [rl-zoo3 arguments] [--save FILE]

rl-zoo3's train and enjoy, with rpo, shac and sapo, this package's hyperparams/ and the Warp envs natively batched;
rl-zoo3's plot scripts, which can write their figures to a file.
  sb3-rpo-zoo train --algo rpo --env WarpPendulum-v0 -f logs
  sb3-rpo-zoo enjoy --algo rpo --env WarpPendulum-v0 -f logs
  sb3-rpo-zoo record_video --algo rpo --env WarpPendulum-v0 -f logs -n 200 -o videos [--gif [--gif-width 240]]
  sb3-rpo-zoo train --algo rpo --env WarpPendulum-v0 -optimize --storage study.log --study-name rpo-pendulum
  sb3-rpo-zoo plot_train -a rpo -e WarpPendulum-v0 -f logs --save curve.png
`sb3-rpo-zoo train --help` lists rl-zoo3's arguments; docs/zoo.md has more."""


def main(argv: Sequence[str] | None = None) -> int:
    """The console script ``sb3-rpo-zoo``: ``sb3-rpo-zoo train|enjoy|record_video <rl-zoo3 arguments>``.

    :param argv: the arguments after the program name (``sys.argv[1:]`` when None)
    :return: the exit status
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command not in (*COMMANDS, *PLOT_COMMANDS):
        print(f"{USAGE}\n\nerror: unknown command {command!r}", file=sys.stderr)
        return 2
    try:
        if command in PLOT_COMMANDS:
            for path in plot(command, rest):
                print(f"Saved {path}")
        else:
            run(command, rest)
    except ZooConfigError as error:
        print(f"sb3-rpo-zoo {command}: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
