"""rl-zoo3 and Optuna for RPO, SHAC, SAPO, GI-PPO and PPO on the Warp envs: ``python -m sb3_rpo.zoo <command> <args>``.

The same as rl-zoo3's ``train``, ``enjoy`` and ``record_video`` (every argument of theirs works), with these differences:

- ``rpo``, ``shac``, ``sapo`` and ``gippo`` are in rl-zoo3's algorithm table, with Optuna samplers and trial converters
  (:mod:`sb3_rpo.zoo.samplers`);
- the YAML files default to this package's ``hyperparams/`` (an explicit ``--conf-file`` wins);
- a differentiable Warp env id is built as ONE natively batched simulation of ``n_envs`` envs
  (:func:`~sb3_rpo.common.vec_env.make_differentiable_vec_env`), for any algorithm, ppo included, for training,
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

This package only talks to the env through :mod:`warp_envs.protocol` and Gymnasium's registry. Nothing else in
``sb3_rpo`` imports it; usage is in ``docs/zoo.md``. Its modules, one concern each: :mod:`~sb3_rpo.zoo.registration`
(the algorithm table, YAML files, env-id checks),
:mod:`~sb3_rpo.zoo.samplers` (Optuna search spaces), :mod:`~sb3_rpo.zoo.monitor` (the batched env and its episode log),
:mod:`~sb3_rpo.zoo.storage` (Optuna storage, trials of dead workers), :mod:`~sb3_rpo.zoo.experiment_manager`,
:mod:`~sb3_rpo.zoo.enjoy` (enjoy, record_video, GIFs), :mod:`~sb3_rpo.zoo.savefig_backend` (``--save``) and
:mod:`~sb3_rpo.zoo.cli` (the command line, and where rl-zoo3 has no hook for the bridge).
"""

try:
    import optuna  # noqa: F401
    import rl_zoo3.train  # noqa: F401
except ImportError as error:  # pragma: no cover - depends on the installation
    raise ImportError(f"sb3_rpo.zoo needs the zoo extra ({error}): pip install 'sb3-rpo[zoo]'") from error

from sb3_rpo.zoo.cli import COMMANDS, PLOT_COMMANDS, main, plot, run
from sb3_rpo.zoo.experiment_manager import ZooExperimentManager
from sb3_rpo.zoo.monitor import EpisodeLog, make_batched_env
from sb3_rpo.zoo.registration import (
    DIFFERENTIABLE_ALGOS,
    ZOO_ALGOS,
    ZooConfigError,
    check_algo_env,
    check_env_id,
    default_conf_file,
    is_differentiable_id,
    register,
)
from sb3_rpo.zoo.storage import fail_trials_of_dead_workers, open_storage, storage_url

__all__ = [
    "COMMANDS",
    "DIFFERENTIABLE_ALGOS",
    "PLOT_COMMANDS",
    "ZOO_ALGOS",
    "EpisodeLog",
    "ZooConfigError",
    "ZooExperimentManager",
    "check_algo_env",
    "check_env_id",
    "default_conf_file",
    "fail_trials_of_dead_workers",
    "is_differentiable_id",
    "main",
    "make_batched_env",
    "open_storage",
    "plot",
    "register",
    "run",
    "storage_url",
]
