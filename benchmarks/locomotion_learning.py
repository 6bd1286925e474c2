"""Learning on the robots: RPO vs SHAC vs SB3 PPO on one locomotion env, same env-step budget, seeds and evaluation.

    python -m benchmarks.locomotion_learning --env WarpHopper-v0 --algo rpo --seed 0 --budget 2000000   # one run
    python -m benchmarks.locomotion_learning --env WarpHopper-v0 --report                               # table, plots

Every run takes its settings from this package's ``hyperparams/<algo>.yml`` entry for the env (the YAML is the one
source; ``--n-envs`` overrides its ``n_envs``), trains for ``--budget`` env steps (all envs together) and every
``--eval-every`` env steps evaluates the deterministic policy on ``--eval-episodes`` full episodes (up to the 1000-step
limit) from a fixed set of start states (the evaluation env is reset with seed ``10_000 + seed`` before every
evaluation, so all evaluations of a seed start from the same states, for every algorithm). Wall seconds exclude the
evaluations. ``--algo`` is ``rpo``, ``shac``, ``sapo``, ``gippo`` or ``ppo``.

A run is resumable: after each evaluation it saves its model (``RPO/SHAC/PPO.save``, with PPO's ``VecNormalize``
statistics) and its curve under ``benchmarks/results/locomotion/<env>/<algo>_seed<seed>/``; started again with the
same arguments it loads them and continues (``learn(..., reset_num_timesteps=False)``), the curve going on where it
stopped. ``--budget`` may be raised between sittings (a linear learning-rate schedule then runs over the new total
from where it stands).

``--report`` reads every curve of the env (finished or not) and prints the table of final returns (a run's final
return is the mean of its last 3 evaluations) and of the env steps each algorithm needs to reach a target, by two
criteria (:data:`CRITERIA`): the first evaluation at or above the target, and the first one after which no evaluation
falls below it; a run whose final return is below the target counts as "never" by both. The targets are the median
final returns of SHAC and of PPO (RPO's steps to SHAC's final return against SHAC's own, and likewise for PPO).
It writes ``benchmarks/results/locomotion_learning_<env>.json`` and ``.png`` (return vs env steps and vs wall seconds).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecNormalize

from benchmarks.common import RESULTS, machine, print_table, save_figure, write_json, zoo_entry
from sb3_rpo import GIPPO, RPO, SAPO, SHAC, make_differentiable_vec_env

ALGOS: dict[str, type] = {"rpo": RPO, "shac": SHAC, "ppo": PPO, "sapo": SAPO, "gippo": GIPPO}
EVAL_SEED_OFFSET = 10_000


#: where the runs' folders are (``--results``)
RUNS = RESULTS / "locomotion"


def run_dir(env_id: str, algo: str, seed: int) -> Path:
    return RUNS / env_id / f"{algo}_seed{seed}"


@torch.no_grad()
def evaluate(
    model: Any, env_id: str, n_episodes: int, seed: int, normalizer: VecNormalize | None, device: str = "cpu"
) -> tuple[float, float]:
    """Mean return and mean length of ``n_episodes`` deterministic episodes, one per env of a batched simulation.

    Each env runs until its first episode ends (termination or the time limit); later steps are not counted.
    """
    env = _eval_envs.get((env_id, n_episodes))
    if env is None:
        env = make_differentiable_vec_env(env_id, n_envs=n_episodes, device=device).torch_env
        _eval_envs[(env_id, n_episodes)] = env
    obs, _ = env.reset(seed=EVAL_SEED_OFFSET + seed)
    returns = torch.zeros(n_episodes, device=env.device)
    lengths = torch.zeros(n_episodes, device=env.device)
    running = torch.ones(n_episodes, dtype=torch.bool, device=env.device)
    while bool(running.any()):
        observation = obs.cpu().numpy()
        if normalizer is not None:
            observation = normalizer.normalize_obs(observation)
        action, _ = model.predict(observation, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(torch.as_tensor(action, dtype=torch.float32, device=env.device))
        returns += torch.where(running, reward, torch.zeros_like(reward))
        lengths += running.float()
        running &= ~(terminated | truncated)
    return float(returns.mean()), float(lengths.mean())


_eval_envs: dict[tuple[str, int], Any] = {}


class CurveLog(BaseCallback):
    """Evaluate every ``every`` env steps, append ``(env steps, wall seconds, mean return, mean length)``, checkpoint.

    :param run: the run's folder (``model.zip``, ``curve.json``)
    :param history: the curve so far (resumed runs)
    :param wall_offset: training seconds of earlier sittings
    """

    def __init__(
        self, env_id: str, seed: int, every: int, n_episodes: int, run: Path, history: list, wall_offset: float, device: str
    ):
        super().__init__()
        self.device = device
        self.env_id, self.seed, self.every, self.n_episodes, self.run = env_id, seed, every, n_episodes, run
        self.history = history
        self.wall_offset = wall_offset
        self.next_eval = (history[-1][0] if history else 0) + every
        self._eval_seconds = 0.0
        self._start = 0.0
        self.meta: dict[str, Any] = {}

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()
        if not self.history:
            self._evaluate()

    def wall(self) -> float:
        return self.wall_offset + time.perf_counter() - self._start - self._eval_seconds

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.next_eval:
            self.next_eval += self.every
            self._evaluate()
        return True

    def _evaluate(self) -> None:
        began = time.perf_counter()
        normalizer = self.model.get_vec_normalize_env()
        mean, length = evaluate(self.model, self.env_id, self.n_episodes, self.seed, normalizer, self.device)
        self._eval_seconds += time.perf_counter() - began
        self.history.append((int(self.num_timesteps), self.wall(), mean, length))
        wall = self.wall()
        print(
            f"{self.run.name}: {self.num_timesteps:>9} steps {wall:7.0f} s  return {mean:8.1f}  length {length:6.1f}",
            flush=True,
        )
        self.save()

    def save(self) -> None:
        """Write the checkpoint and the curve, each file whole or not at all: a run stopped while saving (a time limit's
        signal) resumes from its previous checkpoint instead of failing on a truncated file. The curve goes last, so
        that it never names a step the model files have not reached."""
        self.run.mkdir(parents=True, exist_ok=True)
        self.model.save(self.run / "model.partial.zip")
        os.replace(self.run / "model.partial.zip", self.run / "model.zip")
        normalizer = self.model.get_vec_normalize_env()
        if normalizer is not None:
            normalizer.save(str(self.run / "vec_normalize.partial.pkl"))
            os.replace(self.run / "vec_normalize.partial.pkl", self.run / "vec_normalize.pkl")
        curve = {**self.meta, "curve": self.history, "wall_seconds": self.wall()}
        (self.run / "curve.partial.json").write_text(json.dumps(curve, indent=1))
        os.replace(self.run / "curve.partial.json", self.run / "curve.json")


def make_model(
    algo: str,
    env_id: str,
    seed: int,
    n_envs: int | None,
    run: Path,
    device: str = "cpu",
    overrides: dict[str, Any] | None = None,
) -> tuple[Any, dict[str, Any], bool]:
    """:return: the model (loaded from ``run`` when a checkpoint exists), its YAML settings, whether it was resumed"""
    settings = zoo_entry(algo, env_id, overrides)
    settings.pop("n_timesteps", None)
    settings.pop("policy", None)
    n_envs = int(n_envs or settings.pop("n_envs"))
    settings.pop("n_envs", None)
    normalize = bool(settings.pop("normalize", False))
    resumed = (run / "model.zip").exists()
    cls = ALGOS[algo]
    if algo == "ppo":
        env = make_differentiable_vec_env(env_id, n_envs=n_envs, seed=seed, device=device)
        if normalize:
            if resumed:
                env = VecNormalize.load(str(run / "vec_normalize.pkl"), env)
            else:
                env = VecNormalize(env, gamma=settings.get("gamma", 0.99))
        if resumed:
            return cls.load(run / "model.zip", env=env, device=device), settings, True
        return cls("MlpPolicy", env, seed=seed, device=device, **settings), settings, False
    if resumed:
        return cls.load(run / "model.zip", env=env_id, device=device), settings, True
    return cls("MlpPolicy", env_id, n_envs=n_envs, seed=seed, device=device, **settings), settings, False


def train(args: argparse.Namespace) -> None:
    run = run_dir(args.env, args.algo, args.seed)
    model, settings, resumed = make_model(args.algo, args.env, args.seed, args.n_envs, run, args.device, args.set)
    history, wall_offset = [], 0.0
    if resumed:
        saved = json.loads((run / "curve.json").read_text())
        history, wall_offset = [tuple(point) for point in saved["curve"]], float(saved["wall_seconds"])
    elif (run / "curve.json").exists():
        # the checkpoint did not travel (a replaced machine, state left behind): say so before the curve is overwritten
        done = json.loads((run / "curve.json").read_text())["curve"][-1][0]
        print(f"{run.name}: a curve to {done:,} steps but no model.zip: starting over from step 0", flush=True)
    log = CurveLog(args.env, args.seed, args.eval_every, args.eval_episodes, run, history, wall_offset, args.device)
    log.meta = {
        "env": args.env,
        "algo": args.algo,
        "seed": args.seed,
        "n_envs": model.n_envs,
        "budget": args.budget,
        "eval_episodes": args.eval_episodes,
        "eval_every": args.eval_every,
        "settings": {key: repr(value) for key, value in settings.items()},
        "machine": machine(args.device),
        "device": args.device,
    }
    # SB3's train/* and rollout/* keys per iteration (dR/du statistics, excluded envs, KL...); an earlier sitting's file
    # is kept under the step count it ended at
    run.mkdir(parents=True, exist_ok=True)
    if resumed and (run / "progress.csv").exists():
        (run / "progress.csv").rename(run / f"progress_to{model.num_timesteps}.csv")
    model.set_logger(configure(str(run), ["csv"]))
    remaining = args.budget - model.num_timesteps
    if remaining <= 0:
        print(f"{run.name}: already at {model.num_timesteps} of {args.budget} steps")
        return
    model.learn(remaining, callback=log, reset_num_timesteps=not resumed)
    if log.history[-1][0] != model.num_timesteps:
        log._evaluate()
    log.meta["finished"] = True
    log.save()


# --------------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------------
#: a run's final return: the mean of its last evaluations (one evaluation of 16 deterministic episodes is noisy)
FINAL_EVALUATIONS = 3

#: the two "steps to reach a target" criteria of the report
CRITERIA = {
    "first": "first evaluation at or above the target, counted only if the run's final return is at or above it too",
    "stays": "first evaluation at or above the target after which no later evaluation is below it",
}


def final_return(curve: np.ndarray) -> float:
    return float(curve[-FINAL_EVALUATIONS:, 2].mean())


def steps_to_target(curve: np.ndarray, target: float, criterion: str) -> float | None:
    """Env steps until the curve reaches ``target`` by ``criterion`` (a key of :data:`CRITERIA`); None if it does not."""
    above = curve[:, 2] >= target
    if final_return(curve) < target or not above.any():
        return None
    if criterion == "first":
        return float(curve[int(np.argmax(above)), 0])
    if not above[-1]:
        return None
    last_below = np.nonzero(~above)[0]
    return float(curve[0 if last_below.size == 0 else int(last_below[-1]) + 1, 0])


def report(env_id: str) -> None:
    runs = []
    for path in sorted((RUNS / env_id).glob("*/curve.json")):
        saved = json.loads(path.read_text())
        saved["curve"] = np.array(saved["curve"], dtype=float)
        runs.append(saved)
    if not runs:
        raise SystemExit(f"no runs of {env_id} under {RUNS / env_id}")
    algos = [a for a in ALGOS if any(r["algo"] == a for r in runs)]
    finals = {a: float(np.median([final_return(r["curve"]) for r in runs if r["algo"] == a])) for a in algos}
    rows = []
    for algo in algos:
        mine = [r for r in runs if r["algo"] == algo]
        last = [r["curve"][-1] for r in mine]
        best = [float(r["curve"][:, 2].max()) for r in mine]
        steps, seconds = np.median([p[0] for p in last]), np.median([r["wall_seconds"] for r in mine])
        rows.append([
            algo.upper(), len(mine), f"{steps:,.0f}", f"{seconds:,.0f}", f"{finals[algo]:.0f}",
            " / ".join(f"{final_return(r['curve']):.0f}" for r in mine), f"{np.median(best):.0f}",
            f"{np.median([p[3] for p in last]):.0f}",
        ])  # fmt: skip
    headers = ["algo", "seeds", "env steps", "train s", "final return (median)", "final per seed", "best (median)",
               "final length"]  # fmt: skip
    print(f"final return: mean of the last {FINAL_EVALUATIONS} evaluations of a run")
    table = print_table(headers, rows)

    ratios: dict[str, Any] = {}
    crossing_rows = []
    for baseline in ("shac", "ppo"):
        if baseline not in finals or "rpo" not in finals:
            continue
        target = finals[baseline]
        for criterion in CRITERIA:
            steps_by_algo = {
                algo: [steps_to_target(r["curve"], target, criterion) for r in runs if r["algo"] == algo]
                for algo in ("rpo", baseline)
            }
            medians = {a: float(np.median([np.inf if s is None else s for s in v])) for a, v in steps_by_algo.items()}
            ratio = medians["rpo"] / medians[baseline] if np.isfinite(medians[baseline]) else None
            ratios[f"rpo_over_{baseline}_steps_to_{baseline}_final_{criterion}"] = ratio
            label = f"{baseline.upper()} final ({target:.0f}), {criterion}"
            for algo, values in steps_by_algo.items():
                shown = " / ".join("never" if s is None else f"{s:,.0f}" for s in values)
                crossing_rows.append([label, algo.upper(), shown, f"{medians[algo]:,.0f}"])
            crossing_rows.append([label, "RPO / " + baseline.upper(), "", "n/a" if ratio is None else f"{ratio:.2f}"])
    crossing = ""
    if crossing_rows:
        print("\nenv steps to reach a target; criteria: " + "; ".join(f"{k}: {v}" for k, v in CRITERIA.items()))
        crossing = print_table(["target, criterion", "algo", "per seed", "median"], crossing_rows)
    payload = {
        "env": env_id,
        "machine": machine(),
        "runs": [{**r, "curve": r["curve"].tolist()} for r in runs],
        "final_median": finals,
        "final_return": f"mean of the last {FINAL_EVALUATIONS} evaluations",
        "ratios": ratios,
        "criteria": CRITERIA,
        "table": table,
        "crossing_table": crossing,
    }
    print("wrote", write_json(f"locomotion_learning_{env_id}", payload))
    plot(env_id, runs, algos)


def plot(env_id: str, runs: list[dict], algos: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    # one colour per algorithm: zip over a fixed triple would silently drop a fourth (SAPO) from the plot
    for index, algo in enumerate(algos):
        color = f"C{index}"
        mine = [r["curve"] for r in runs if r["algo"] == algo]
        for curve in mine:
            for ax, x in zip(axes, (curve[:, 0], curve[:, 1]), strict=True):
                ax.plot(x, curve[:, 2], color=color, alpha=0.3, linewidth=0.8)
        # the median over seeds, at the evaluations all of them reached (they evaluate at the same env steps)
        length = min(len(curve) for curve in mine)
        median = np.median(np.stack([curve[:length, 2] for curve in mine]), axis=0)
        seconds = np.median(np.stack([curve[:length, 1] for curve in mine]), axis=0)
        label = f"{algo.upper()} (median of {len(mine)} seeds)"
        axes[0].plot(mine[0][:length, 0], median, color=color, linewidth=2, label=label)
        axes[1].plot(seconds, median, color=color, linewidth=2)
    for ax, label in zip(
        axes, ("env steps", "training seconds (2-core CPU, one thread per run, evaluations excluded)"), strict=True
    ):
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("deterministic evaluation return (thin: each seed)")
    axes[0].legend()
    n_episodes = runs[0].get("eval_episodes", "?")
    fig.suptitle(f"{env_id}: {n_episodes} full episodes from fixed start states per seed", fontsize=10)
    fig.tight_layout()
    save_figure(fig, RESULTS / f"locomotion_learning_{env_id}.png", dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="WarpHopper-v0")
    parser.add_argument("--algo", choices=sorted(ALGOS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--budget", type=int, default=2_000_000, help="env steps of all envs together")
    parser.add_argument("--n-envs", type=int, default=None, help="override the YAML entry's n_envs")
    parser.add_argument("--eval-every", type=int, default=65_536)
    parser.add_argument("--eval-episodes", type=int, default=16)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="cpu", help="cpu or cuda:N (the policy and the simulation)")
    parser.add_argument("--results", default=None, help="folder of the runs (default benchmarks/results/locomotion)")
    parser.add_argument("--report", action="store_true", help="aggregate the saved curves of --env, no training")
    parser.add_argument(
        "--set",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="override entries of the YAML settings (values in YAML, e.g. kl_coef=1.0 learning_rate=lin_5e-4); "
        "give such runs their own --results folder",
    )
    args = parser.parse_args()
    args.set = {key: yaml.safe_load(value) for key, value in (item.split("=", 1) for item in args.set)}
    torch.set_num_threads(args.threads)
    if args.results is not None:
        global RUNS
        RUNS = Path(args.results)
    if args.report:
        report(args.env)
    elif args.algo is None:
        parser.error("--algo is required unless --report")
    else:
        train(args)


if __name__ == "__main__":
    main()
