"""The rl-zoo3 bridge (sb3_rpo.zoo): YAML files, registration, train/enjoy/optimize through the zoo, and its errors.

Runs rl-zoo3 in this process (``sb3_rpo.zoo.main``) with short budgets and one torch thread; the worker-process
tests of distributed optimisation are in test_zoo_storage.py.
"""

import importlib
import inspect
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import optuna
import pytest
import torch
import yaml
from optuna.trial import TrialState
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import load_results

import sb3_rpo.zoo as zoo
import sb3_rpo.zoo.monitor as zoo_monitor
import warp_envs
from sb3_rpo import GIPPO, RPO, SAPO, SHAC, SB3VecEnvAdapter, make_differentiable_vec_env
from sb3_rpo.hyperparams import hyperparams_dir
from sb3_rpo.zoo.samplers import N_ENVS_CHOICES, NET_ARCHS

ROOT = Path(__file__).resolve().parent.parent
ALGOS = {"rpo": RPO, "shac": SHAC, "sapo": SAPO, "gippo": GIPPO, "ppo": PPO}
#: keys rl-zoo3 reads from an entry itself (not passed to the algorithm)
ZOO_KEYS = {"n_envs", "n_timesteps", "policy", "normalize", "env_kwargs", "env_wrapper", "vec_env_wrapper", "frame_stack",
            "callback", "monitor_kwargs"}  # fmt: skip
#: locomotion ids trained with their YAML entries (benchmarks/locomotion_learning.py; the GPU suite's with n_envs=4096), and by
#: which algorithms: their result comment is measured
TRAINED_ROBOTS = {
    "WarpHopper-v0": {"rpo", "shac", "sapo", "ppo", "gippo"},
    "WarpAnt-v0": {"rpo", "shac", "sapo", "ppo"},
    "WarpQuadruped-v0": {"rpo", "shac", "sapo", "ppo"},
    "WarpHumanoid-v0": {"rpo", "shac", "ppo"},
}
#: rl-zoo3's usual arguments for short runs: one torch thread (much faster on a few shared cores), fixed seed
QUICK = ["--num-threads", "1", "--seed", "0", "--verbose", "0"]


def _entries(algo: str) -> dict:
    with open(ROOT / "hyperparams" / f"{algo}.yml") as handle:
        return yaml.safe_load(handle)


def _zoo(*args: str) -> int:
    return zoo.main([str(arg) for arg in args])


def _run_folder(log_folder: Path, algo: str, env_id: str = "WarpPendulum-v0") -> Path:
    runs = sorted((log_folder / algo).glob(f"{env_id}_*"))
    assert len(runs) == 1, runs
    return runs[0]


# ------------------------------------------------------------------------------------------------
# YAML files and registration (no training)
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", warp_envs.ENV_IDS)
@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_every_env_id_has_a_valid_entry(algo, env_id):
    entries = _entries(algo)
    assert env_id in entries, f"hyperparams/{algo}.yml has no entry for {env_id}: every registered env id needs one"
    entry = entries[env_id]
    assert {"n_timesteps", "policy", "n_envs"} <= set(entry)
    accepted = set(inspect.signature(ALGOS[algo].__init__).parameters) | ZOO_KEYS
    assert set(entry) <= accepted, f"not arguments of {algo}: {set(entry) - accepted}"
    for key, value in entry.items():
        # YAML 1.1 reads 1e-3 as a string: rl-zoo3 needs !!float 1e-3
        assert not (isinstance(value, str) and re.fullmatch(r"[-+]?[\d.]+e[-+]?\d+", value)), f"{key}: {value}"
    assert isinstance(eval(entry.get("policy_kwargs", "{}"), {"nn": torch.nn}), dict)
    # the entry states what it reached and with which budget: "# <id>: <mean> +- <std> after <n>k steps ...",
    # or that it has not been measured yet and why: "# <id>: not measured yet (<reason>) ..."
    text = (ROOT / "hyperparams" / f"{algo}.yml").read_text()
    measured = r"-?\d+ \+- \d+ after [\d.]+k steps"
    # the robots that have been trained must say what they reached
    status = measured if algo in TRAINED_ROBOTS.get(env_id, ()) else rf"(?:{measured}|not measured yet \(.+\))"
    result = rf"^# {re.escape(env_id)}: {status}.*\n(?:#.*\n)*{re.escape(env_id)}:"
    assert re.search(result, text, re.MULTILINE), f"the entry {env_id} lacks its result comment"


def test_register_adds_rpo_shac_sapo_and_gippo_to_rl_zoo3():
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
    from rl_zoo3.utils import ALGOS as ZOO_ALGOS

    zoo.register()
    zoo.register()  # again: a no-op
    assert ZOO_ALGOS["rpo"] is RPO and ZOO_ALGOS["shac"] is SHAC and ZOO_ALGOS["sapo"] is SAPO and ZOO_ALGOS["ppo"] is PPO
    assert ZOO_ALGOS["gippo"] is GIPPO
    ours = {"rpo", "shac", "sapo", "gippo"}
    assert ours <= set(HYPERPARAMS_SAMPLER) and ours <= set(HYPERPARAMS_CONVERTER)
    assert hyperparams_dir() == ROOT / "hyperparams"
    assert zoo.default_conf_file("rpo") == str(ROOT / "hyperparams" / "rpo.yml")
    assert zoo.default_conf_file("sac") is None  # rl-zoo3's own file then


@pytest.mark.parametrize("algo", ["rpo", "shac", "sapo", "gippo"])
def test_sampled_hyperparameters_build_the_algorithm_and_convert_back(algo):
    from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER

    zoo.register()
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(3):
        trial = study.ask()
        sampled = HYPERPARAMS_SAMPLER[algo](trial, 1, 4, {})
        names = {"n_envs", "n_steps", "learning_rate", "critic_learning_rate", "net_arch"}
        if algo == "rpo":
            names |= {"n_epochs", "clip_range_low", "clip_range_high", "kl_coef", "ent_coef"}
        if algo == "sapo":
            names |= {"ent_coef_initial"}
        if algo == "gippo":
            names |= {"n_epochs", "clip_range", "alpha", "alpha_learning_rate", "max_out_of_range_ratio"}
        assert set(trial.params) == names
        assert trial.params["n_envs"] in N_ENVS_CHOICES and "n_envs" not in sampled
        # --trial-id: the converter gives the same hyperparameters, and the number of envs
        assert HYPERPARAMS_CONVERTER[algo](trial.params) == {**sampled, "n_envs": trial.params["n_envs"]}
        model = ALGOS[algo]("MlpPolicy", "WarpPendulum-v0", n_envs=2, **sampled)
        assert model.n_steps == trial.params["n_steps"]
        assert model.policy_kwargs["net_arch"] == NET_ARCHS[trial.params["net_arch"]]
        if algo == "sapo":
            assert float(model.entropy_coefficient()) == pytest.approx(trial.params["ent_coef_initial"])
        if algo == "gippo":
            assert (model.alpha, model.clip_range) == (trial.params["alpha"], trial.params["clip_range"])
        study.tell(trial, 0.0)


# ------------------------------------------------------------------------------------------------
# Errors that say what to do
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "--algo", "rpo", "--env", "WarpPendulm-v0"], "did you mean 'WarpPendulum-v0'"),
        (["train", "--algo", "rpo", "--env", "Pendulum-v1"], "needs a differentiable, natively batched env"),
        (["train", "--algo", "shac", "--env", "CartPole-v1"], "--algo ppo"),
        (["train", "--algo", "ppo", "--env", "CartPole-v1"], "rl-zoo3's own file has one: --conf-file"),
        (["train", "--algo", "rpo", "--env", "WarpPendulum-v0", "--trial-id", "0"], "pass --storage and --study-name"),
        (["enjoy", "--algo", "rpo", "--env", "WarpPendulum-v0"], "Train one first"),
        (["fit", "--algo", "rpo"], "unknown command 'fit'"),
    ],
)
def test_errors_say_what_to_do(args, message, tmp_path, capsys):
    assert _zoo(*args, "-f", tmp_path) == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # nothing was started


def test_missing_entry_in_a_conf_file_says_what_to_add(tmp_path, capsys):
    conf = tmp_path / "mine.yml"
    conf.write_text("WarpAcrobotSwingUp-v0:\n  n_timesteps: 100\n  policy: MlpPolicy\n")
    assert _zoo("train", "--algo", "rpo", "--env", "WarpPendulum-v0", "--conf-file", conf, "-f", tmp_path) == 2
    err = capsys.readouterr().err
    assert f"{conf} has no entry for 'WarpPendulum-v0'" in err and "n_timesteps and policy are required" in err
    conf.write_text("WarpPendulum-v0:\n  policy: MlpPolicy\n")
    assert _zoo("train", "--algo", "rpo", "--env", "WarpPendulum-v0", "--conf-file", conf, "-f", tmp_path) == 2
    assert "lacks n_timesteps" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------------
# train and enjoy
# ------------------------------------------------------------------------------------------------
class EnvSpy:
    """Records the batched envs the bridge builds, and every numpy single env anything builds."""

    def __init__(self, monkeypatch):
        self.batched: list[dict] = []
        self.single = 0
        build = zoo_monitor.make_differentiable_vec_env

        def batched(env_id, **kwargs):
            self.batched.append({"env_id": env_id, **kwargs})
            return build(env_id, **kwargs)

        def single(*args, **kwargs):
            self.single += 1
            raise AssertionError("the zoo made a numpy copy of a Warp env instead of the batched simulation")

        monkeypatch.setattr(zoo_monitor, "make_differentiable_vec_env", batched)
        monkeypatch.setattr(warp_envs.single_env.WarpSingleEnv, "__init__", single)


#: a few thousand steps of each algorithm on WarpPendulum-v0 (ppo's entry collects 4096 steps per iteration; SHAC takes
#: one policy step per 128 env steps, so it gets twice the budget)
STEPS = {"rpo": 3072, "shac": 6144, "sapo": 6144, "gippo": 2048, "ppo": 4096}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """rpo, shac, sapo, gippo and ppo trained on WarpPendulum-v0 through the zoo: {algo: (log folder, EnvSpy)}."""
    folders = {}
    for algo, steps in STEPS.items():
        with pytest.MonkeyPatch.context() as monkeypatch:
            spy = EnvSpy(monkeypatch)
            folder = tmp_path_factory.mktemp(f"logs_{algo}")
            args = ["train", "--algo", algo, "--env", "WarpPendulum-v0", "-f", folder, "-n", steps, *QUICK]
            assert _zoo(*args, "--eval-freq", steps // 2, "--eval-episodes", 8, "--n-eval-envs", 8) == 0
        folders[algo] = (folder, spy)
    return folders


@pytest.mark.parametrize("algo", sorted(ALGOS))
def test_train_writes_the_zoo_logs_from_one_batched_simulation(trained, algo):
    folder, spy = trained[algo]
    run = _run_folder(folder, algo)
    entry = _entries(algo)["WarpPendulum-v0"]
    # one batched simulation of the YAML's n_envs for training, one of --n-eval-envs for evaluation, no copies
    assert [(b["env_id"], b["n_envs"]) for b in spy.batched] == [("WarpPendulum-v0", 8), ("WarpPendulum-v0", entry["n_envs"])]
    assert spy.single == 0
    # the zoo's usual files: model, best model, evaluations, monitor file (for plot_train), config and command
    for name in ("WarpPendulum-v0.zip", "best_model.zip", "evaluations.npz", "monitor.csv"):
        assert (run / name).is_file(), name
    config = yaml.load((run / "WarpPendulum-v0" / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert dict(config) == entry
    assert (run / "WarpPendulum-v0" / "command.txt").is_file() and (run / "WarpPendulum-v0" / "args.yml").is_file()
    # monitor.csv has every finished episode of the batch, as SB3's load_results reads it
    episodes = load_results(str(run))
    steps = STEPS[algo]
    assert len(episodes) == steps // entry["n_envs"] // 200 * entry["n_envs"]
    assert (episodes["l"] == 200).all() and (episodes["r"] < 0).all() and (episodes["r"] > -200 * 17).all()
    evaluations = np.load(run / "evaluations.npz")
    assert evaluations["results"].shape == (2, 8) and list(evaluations["timesteps"]) == [steps // 2, steps]
    model = ALGOS[algo].load(run / "WarpPendulum-v0.zip")
    assert model.num_timesteps == steps


def test_rpo_and_shac_learn_pendulum_in_a_few_thousand_steps(trained):
    # Evaluations over 8 deterministic episodes; a random policy scores about -1200 to -1500 there. RPO's entry
    # reaches about -200 in 3k steps; SHAC, with one policy step per window, needs about 10k for that.
    (_, rpo_last), (shac_first, shac_last) = (
        np.load(_run_folder(trained[algo][0], algo) / "evaluations.npz")["results"].mean(axis=1) for algo in ("rpo", "shac")
    )
    assert rpo_last > -500
    assert shac_last > shac_first + 300


def test_enjoy_evaluates_the_trained_model(trained, capsys, monkeypatch):
    folder = trained["rpo"][0]
    for name in ("DISPLAY", "WAYLAND_DISPLAY"):  # no window, even where the tests run on a desktop
        monkeypatch.delenv(name, raising=False)
    capsys.readouterr()
    assert _zoo("enjoy", "--algo", "rpo", "--env", "WarpPendulum-v0", "-f", folder, "-n", 400, "--seed", 3) == 0
    out = capsys.readouterr().out
    assert "no display to show WarpPendulum-v0 in: running with --no-render" in out
    rewards = [float(r) for r in re.findall(r"Episode Reward: (-?[\d.]+)", out)]
    assert len(rewards) == 2 and "2 Episodes" in out
    # the same model on the same seeded env, evaluated here, gives the same episodes
    model = RPO.load(_run_folder(folder, "rpo") / "WarpPendulum-v0.zip")
    env = make_differentiable_vec_env("WarpPendulum-v0", n_envs=1, seed=3)
    obs, total, returns = env.reset(), 0.0, []
    for _ in range(400):
        obs, reward, done, _ = env.step(model.predict(obs, deterministic=True)[0])
        total += float(reward[0])
        if done[0]:
            returns.append(total)
            total = 0.0
    np.testing.assert_allclose(rewards, returns, atol=0.02)


def test_each_command_puts_back_what_it_swapped_in_rl_zoo3(trained, tmp_path, capsys):
    """What the bridge swaps in rl-zoo3 and SB3 for a command (docs of sb3_rpo.zoo.cli) is theirs again after it, an
    error included."""
    import rl_zoo3.enjoy
    import rl_zoo3.train
    import rl_zoo3.utils
    import stable_baselines3.common.vec_env as sb3_vec_env

    def names():
        return (rl_zoo3.train.ExperimentManager, rl_zoo3.enjoy.create_test_env, rl_zoo3.utils.create_test_env,
                sb3_vec_env.VecVideoRecorder)  # fmt: skip

    before = names()
    assert before[0] is ExperimentManager and before[1] is before[2]
    folder = trained["rpo"][0]
    assert _zoo("enjoy", "--algo", "rpo", "--env", "WarpPendulum-v0", "-f", folder, "-n", 10, "--no-render") == 0
    assert names() == before
    # stops inside rl-zoo3's train, with ZooExperimentManager in place
    assert _zoo("train", "--algo", "rpo", "--env", "WarpPendulum-v0", "-f", tmp_path, "--trial-id", 0) == 2
    assert "pass --storage and --study-name" in capsys.readouterr().err
    assert names() == before


def test_trained_agent_continues_a_run_from_its_checkpoint(trained, tmp_path):
    """rl-zoo3's --trained-agent: the saved RPO model goes on learning, its step count and schedule continuing."""
    saved = _run_folder(trained["rpo"][0], "rpo") / "WarpPendulum-v0.zip"
    before = RPO.load(saved)
    assert before.num_timesteps == STEPS["rpo"]
    args = ["train", "--algo", "rpo", "--env", "WarpPendulum-v0", "-f", tmp_path, "-n", 1024, *QUICK]
    assert _zoo(*args, "--trained-agent", saved) == 0
    after = RPO.load(_run_folder(tmp_path, "rpo") / "WarpPendulum-v0.zip")
    assert after.num_timesteps == STEPS["rpo"] + 1024
    # the weights moved on from the checkpoint's, and the observation statistics kept counting
    changed = any(not torch.equal(a, b) for a, b in zip(before.policy.parameters(), after.policy.parameters(), strict=True))
    assert changed
    assert float(after.policy.obs_normalizer.count) > float(before.policy.obs_normalizer.count)


def test_rl_zoo3_plot_scripts_read_the_logs(trained, tmp_path):
    folders = [trained[algo][0] for algo in ("rpo", "shac", "ppo")]
    # plot_train: training returns from monitor.csv; all_plots: the evaluations of the three algorithms
    train_args = ["-a", "rpo", "-e", "WarpPendulum-v0", "-f", folders[0], "-w", 2]
    assert _zoo("plot_train", *train_args, "--save", tmp_path / "t.png") == 0
    args = ["-a", "rpo", "shac", "ppo", "-e", "WarpPendulum-v0", "-f", *folders, "--no-million", "-o", tmp_path / "all"]
    assert _zoo("all_plots", *args, "--save", tmp_path / "e.png") == 0
    for name in ("t.png", "e.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert (tmp_path / "all.pkl").is_file()


def test_plot_save_writes_every_figure_a_script_shows(tmp_path, monkeypatch):
    """--save: what a plot script shows goes to files (numbered when there are several), and only during that script."""
    import matplotlib
    from matplotlib import pyplot as plt

    shown = []

    def script():  # a plot script of rl-zoo3's kind: its arguments from sys.argv, its figures shown at the end
        for _ in range(int(sys.argv[1])):
            plt.figure()
            plt.plot([0, 1], [1, 0])
        shown.append(sys.argv[1:])
        plt.show()

    monkeypatch.setattr(importlib.import_module("rl_zoo3.plots.plot_train"), "plot_train", script)
    assert zoo.plot("plot_train", ["2", "--save", str(tmp_path / "figures" / "curve.png")]) == [
        str(tmp_path / "figures" / "curve-1.png"),
        str(tmp_path / "figures" / "curve-2.png"),
    ]
    assert zoo.plot("plot_train", ["1", "--save", str(tmp_path / "one.png")]) == [str(tmp_path / "one.png")]
    assert shown == [["2"], ["1"]] and plt.get_fignums() == []
    for name in ("figures/curve-1.png", "figures/curve-2.png", "one.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    # afterwards the figures are drawn off screen, and neither a later script nor plt.show() saves anything
    assert matplotlib.get_backend().lower() == "agg"
    written = sorted(tmp_path.rglob("*"))
    assert zoo.plot("plot_train", ["1"]) == []
    plt.figure()
    plt.show()
    plt.close("all")
    assert sorted(tmp_path.rglob("*")) == written


def test_an_explicit_conf_file_wins(tmp_path, monkeypatch):
    spy = EnvSpy(monkeypatch)
    conf = tmp_path / "mine.yml"
    entry = {"n_envs": 2, "n_timesteps": 64, "policy": "MlpPolicy", "n_steps": 8, "critic_iterations": 1,
             "learning_rate": "lin_1e-3", "critic_learning_rate": "lin_2e-3"}  # fmt: skip
    conf.write_text(yaml.safe_dump({"WarpPendulum-v0": entry}))
    args = ["train", "--algo", "rpo", "--env", "WarpPendulum-v0", "-f", tmp_path, "--eval-freq", -1, *QUICK]
    assert _zoo(*args, "--conf-file", conf) == 0
    assert [b["n_envs"] for b in spy.batched] == [2]
    model = RPO.load(_run_folder(tmp_path, "rpo") / "WarpPendulum-v0.zip")
    assert model.n_steps == 8 and model.num_timesteps == 64
    # lin_<value> became rl-zoo3's linear schedule for RPO's critic too
    assert model.critic_lr_schedule(1.0) == pytest.approx(2e-3) and model.critic_lr_schedule(0.5) == pytest.approx(1e-3)


# ------------------------------------------------------------------------------------------------
# optimize
# ------------------------------------------------------------------------------------------------
#: rl-zoo3's optimisation arguments of the tests: two evaluations per trial (for the pruner), of two episodes each
OPTIMIZE = ["--n-evaluations", 2, "--eval-episodes", 2, "--no-optim-plots", "--sampler", "random", "--pruner", "median",
            "--n-startup-trials", 1]  # fmt: skip


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """A 2-trial RPO search on WarpPendulum-v0 in a journal file: (storage, log folder)."""
    folder = tmp_path_factory.mktemp("optimize")
    storage = folder / "studies" / "rpo.log"
    args = ["train", "--algo", "rpo", "--env", "WarpPendulum-v0", "-f", folder, "-n", 1024, *QUICK]
    assert _zoo(*args, "-optimize", "--n-trials", 2, "--storage", storage, "--study-name", "s", *OPTIMIZE) == 0
    return storage, folder


def test_optimize_runs_two_trials_in_a_journal_file(study):
    storage, folder = study
    trials = optuna.load_study(storage=zoo.open_storage(str(storage)), study_name="s").trials
    assert [t.number for t in trials] == [0, 1]
    assert trials[0].state == TrialState.COMPLETE and trials[1].state in (TrialState.COMPLETE, TrialState.PRUNED)
    assert -200 * 17 < trials[0].value < 0  # a mean episode return of the pendulum
    assert {"n_envs", "n_steps", "n_epochs", "clip_range_low", "kl_coef", "ent_coef", "net_arch"} <= set(trials[0].params)
    assert all(t.user_attrs["worker_pid"] == os.getpid() for t in trials)
    assert len(trials[0].intermediate_values) == 2  # evaluated twice, for the pruner
    reports = list((folder / "rpo").glob("report_WarpPendulum-v0_2-trials-1024-random-median_*.csv"))
    assert len(reports) == 1 and len(reports[0].read_text().splitlines()) == 3


def test_trial_id_retrains_a_trial(study, monkeypatch):
    storage, folder = study
    spy = EnvSpy(monkeypatch)
    trial = optuna.load_study(storage=zoo.open_storage(str(storage)), study_name="s").trials[0]
    logs = folder / "retrain"
    args = ["train", "--algo", "rpo", "--env", "WarpPendulum-v0", "-f", logs, "-n", 64, "--eval-freq", -1, *QUICK]
    assert _zoo(*args, "--storage", storage, "--study-name", "s", "--trial-id", 0) == 0  # trial 0: rl-zoo3 skips it
    config = yaml.load((_run_folder(logs, "rpo") / "WarpPendulum-v0" / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    for key in ("n_envs", "n_steps", "n_epochs", "learning_rate", "kl_coef"):
        assert config[key] == trial.params[key], key
    assert config["policy_kwargs"] == {"net_arch": NET_ARCHS[trial.params["net_arch"]]}
    assert spy.batched[-1]["n_envs"] == trial.params["n_envs"]
    assert _zoo(*args, "--storage", storage, "--study-name", "s", "--trial-id", 7) == 2


def test_load_trial_reads_a_trial_or_the_best_one(study):
    """rl-zoo3's load_trial, on any storage of --storage, with errors that name the study or the trial numbers."""
    storage, _ = study
    loaded = optuna.load_study(storage=zoo.open_storage(str(storage)), study_name="s")
    manager = zoo.ZooExperimentManager.__new__(zoo.ZooExperimentManager)
    manager.algo = "rpo"
    best = {**loaded.best_trial.params, "policy_kwargs": {"net_arch": NET_ARCHS[loaded.best_trial.params["net_arch"]]}}
    del best["net_arch"]
    assert manager.load_trial(str(storage), "s") == best
    assert manager.load_trial(str(storage), "s", 1, convert=False) == loaded.trials[1].params
    with pytest.raises(zoo.ZooConfigError, match=r"\(numbers 0 to 1\), no trial 2"):
        manager.load_trial(str(storage), "s", 2)
    with pytest.raises(zoo.ZooConfigError, match="no study 'missing'"):
        manager.load_trial(str(storage), "missing")


def test_pruning_stops_a_trial_worse_than_the_median(tmp_path):
    storage = tmp_path / "pruning.log"
    study = optuna.create_study(storage=zoo.open_storage(str(storage)), study_name="p", direction="maximize")
    # a finished trial that scored 0 (the pendulum's best possible return) at both evaluations
    study.add_trial(optuna.trial.create_trial(value=0.0, intermediate_values={1: 0.0, 2: 0.0}))
    args = ["train", "--algo", "rpo", "--env", "WarpPendulum-v0", "-f", tmp_path, "-n", 1024, *QUICK]
    assert _zoo(*args, "-optimize", "--n-trials", 1, "--storage", storage, "--study-name", "p", *OPTIMIZE) == 0
    pruned = optuna.load_study(storage=zoo.open_storage(str(storage)), study_name="p").trials[1]
    assert pruned.state == TrialState.PRUNED
    assert list(pruned.intermediate_values) == [1]  # stopped at its first evaluation, before the second


def test_a_diverging_trial_is_pruned_not_fatal(monkeypatch):
    from sb3_rpo import NonFiniteTrainingError

    manager = zoo.ZooExperimentManager.__new__(zoo.ZooExperimentManager)
    manager.algo = "rpo"

    def diverge(self, trial):
        raise NonFiniteTrainingError("the simulation diverged")

    monkeypatch.setattr(ExperimentManager, "objective", diverge)
    study = optuna.create_study()
    study.optimize(manager.objective, n_trials=1)
    assert study.trials[0].state == TrialState.PRUNED
    assert "diverged" in study.trials[0].user_attrs["pruned_because"]


# ------------------------------------------------------------------------------------------------
# Entry points
# ------------------------------------------------------------------------------------------------
def test_python_m_and_the_console_script_run_the_bridge(tmp_path):
    module = subprocess.run([sys.executable, "-m", "sb3_rpo.zoo", "--help"], capture_output=True, text=True, cwd=tmp_path)
    assert module.returncode == 0 and "sb3-rpo-zoo {train,enjoy,record_video}" in module.stdout
    script = Path(sys.executable).with_name("sb3-rpo-zoo")
    if not script.exists():
        pytest.skip("the console script is not installed (pip install -e '.[zoo]' installs it)")
    listed = subprocess.run([script, "train", "--help"], capture_output=True, text=True, cwd=tmp_path)
    assert listed.returncode == 0 and "rpo" in listed.stdout and "shac" in listed.stdout


def test_the_batched_env_is_the_adapter_with_monitor_statistics(tmp_path):
    env = zoo.make_batched_env("WarpPendulum-v0", n_envs=3, seed=0, log_dir=str(tmp_path))
    assert isinstance(env, SB3VecEnvAdapter) and env.num_envs == 3 and env.torch_env.is_differentiable
    env.reset()
    for _ in range(200):
        env.step(np.zeros((3, 1), dtype=np.float32))
    env.close()
    episodes = load_results(str(tmp_path))
    assert len(episodes) == 3 and (episodes["l"] == 200).all()


@pytest.mark.slow
def test_an_installed_wheel_finds_its_hyperparams_outside_the_checkout(tmp_path):
    # build from a copy of what the wheel is made of, so that setuptools' build/ stays out of the checkout
    source = tmp_path / "source"
    for name in ("pyproject.toml", "README.md"):
        (source / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / name, source / name)
    for name in ("sb3_rpo", "envs", "hyperparams"):
        shutil.copytree(ROOT / name, source / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    wheels = tmp_path / "wheels"
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w", wheels, source]
    subprocess.run(build, check=True, capture_output=True)
    (wheel,) = wheels.glob("sb3_rpo-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        shipped = {Path(name).name for name in archive.namelist() if "/data/share/sb3-rpo/hyperparams/" in name}
    assert shipped == {"rpo.yml", "shac.yml", "sapo.yml", "gippo.yml", "ppo.yml"}
    # a virtual environment that sees this one's packages, with the wheel installed over the editable checkout
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", venv], check=True)
    subprocess.run([venv / "bin" / "pip", "install", "--no-deps", "--no-index", wheel], check=True, capture_output=True)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    train = [venv / "bin" / "sb3-rpo-zoo", "train", "--algo", "rpo", "--env", "WarpPendulum-v0", "-n", "256",
             "--eval-freq", "-1", "-f", "logs", *QUICK]  # fmt: skip
    result = subprocess.run(train, capture_output=True, text=True, cwd=outside)
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"Loading hyperparameters from: {venv / 'share' / 'sb3-rpo' / 'hyperparams' / 'rpo.yml'}" in result.stdout
    assert (outside / "logs" / "rpo" / "WarpPendulum-v0_1" / "WarpPendulum-v0.zip").is_file()


@pytest.mark.parametrize("algo, env_id", sorted(__import__("sb3_rpo.quickstart", fromlist=["SETTINGS"]).SETTINGS))
def test_quickstart_settings_are_the_yaml_entries(algo, env_id):
    """The quickstart (and the learning tests, which use it) trains with exactly what hyperparams/ says."""
    from sb3_rpo.quickstart import SETTINGS

    entry = {key: value for key, value in _entries(algo)[env_id].items() if key != "policy"}
    settings = SETTINGS[(algo, env_id)]
    assert set(entry) == set(settings)
    for key, value in entry.items():
        mine = settings[key]
        if key == "policy_kwargs":
            assert eval(value, {"nn": torch.nn}) == mine
        elif isinstance(value, str) and value.startswith("lin_"):
            start = float(value[4:])  # rl-zoo3: lin_x is progress_remaining * x
            assert [mine(p) for p in (1.0, 0.5, 0.0)] == pytest.approx([start, start / 2, 0.0]), key
        else:
            assert float(value) == pytest.approx(float(mine)), key
