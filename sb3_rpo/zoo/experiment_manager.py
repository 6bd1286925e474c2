"""rl-zoo3's ExperimentManager with the differentiable envs built natively batched, and the zoo's rough edges handled."""

from __future__ import annotations

import inspect
import os
import threading
from pathlib import Path
from typing import Any

import optuna
import rl_zoo3.train
import yaml
from optuna.trial import TrialState
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER
from rl_zoo3.utils import SimpleLinearSchedule
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env import VecEnv

from sb3_rpo.common.guards import NonFiniteTrainingError
from sb3_rpo.zoo.monitor import _handing_over, make_batched_env
from sb3_rpo.zoo.registration import (
    DIFFERENTIABLE_ALGOS,
    ZooConfigError,
    check_algo_env,
    default_conf_file,
    is_differentiable_id,
)
from sb3_rpo.zoo.samplers import suggest_n_envs
from sb3_rpo.zoo.storage import _this_machine, fail_trials_of_dead_workers, open_storage, storage_url

#: hyperparameters that may be a schedule string ``lin_<initial value>``, besides rl-zoo3's own
SCHEDULE_KEYS = ("critic_learning_rate", "clip_range_low", "clip_range_high")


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
        schedule would start over and its logs and evaluations would begin again at step 0. Its ``learn`` has no way to
        pass ``learn``'s arguments, so the model's ``learn`` takes ``reset_num_timesteps=False`` for the call.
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
        trial_hyperparams = self.load_trial(self.storage, self.study_name, self.trial_id)
        custom, trial_id = self.custom_hyperparams, self.trial_id
        self.custom_hyperparams, self.trial_id = {**trial_hyperparams, **(custom or {})}, None
        try:
            return super().read_hyperparameters()
        finally:
            self.custom_hyperparams, self.trial_id = custom, trial_id

    def load_trial(self, storage: str, study_name: str, trial_id: int | None = None, convert: bool = True) -> dict[str, Any]:
        """rl-zoo3's ``load_trial``: the hyperparameters of trial ``trial_id`` of a study, or of its best trial.

        Opens any storage of ``--storage`` (:func:`~sb3_rpo.zoo.storage.open_storage`), and says what is wrong with the
        study or the trial number.

        :param storage: rl-zoo3's ``--storage``
        :param study_name: the study
        :param trial_id: the trial's number; None for the best trial
        :param convert: turn the trial's parameters into hyperparameters of a YAML entry (the algorithm's converter)
        :return: the hyperparameters, or with ``convert=False`` the trial's parameters
        """
        try:
            study = optuna.load_study(storage=open_storage(storage), study_name=study_name)
        except KeyError as error:
            raise ZooConfigError(f"there is no study {study_name!r} in {storage}") from error
        trials = study.trials
        if trial_id is None:
            finished = [trial for trial in trials if trial.state == TrialState.COMPLETE]
            if not finished:
                raise ZooConfigError(f"study {study_name!r} has no finished trial yet")
            trial = study.best_trial
        elif 0 <= trial_id < len(trials):
            trial = trials[trial_id]
        else:
            raise ZooConfigError(
                f"study {study_name!r} has {len(trials)} trials (numbers 0 to {len(trials) - 1}), no trial {trial_id}"
            )
        print(f"Retraining trial {trial.number} of study {study_name!r} ({trial.state.name}, value {trial.value})")
        return HYPERPARAMS_CONVERTER[self.algo](trial.params) if convert else dict(trial.params)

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
