"""Sample efficiency on WarpPendulum-v0: RPO vs SHAC vs SB3 PPO, several seeds, same evaluation protocol.

    python benchmarks/sample_efficiency.py --seeds 0 1 2 3 4

Every ``--eval-every`` env steps the deterministic policy is evaluated on 32 episodes (a fixed set of start
states per evaluation seed); the table reports the env steps and the training wall time (evaluations excluded)
until the mean return first reaches -200, and the final return. RPO and SHAC use the quickstart's tuned
settings (== hyperparams/*.yml); PPO uses rl-zoo3's tuned Pendulum-v1 settings on the numpy VecEnv face of the
same env (one batched Warp simulation of 4 envs behind SB3's VecEnv API).
Writes ``benchmarks/results/sample_efficiency.json`` and ``sample_efficiency.png``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from common import RESULTS, EvaluationLog, machine, print_table, summary, write_json
from stable_baselines3 import PPO

from sb3_rpo import RPO, SHAC, make_differentiable_vec_env
from sb3_rpo.quickstart import SETTINGS

ENV_ID = "WarpPendulum-v0"
THRESHOLD = -200.0
#: rl-zoo3 2.9's hyperparams/ppo.yml entry for Pendulum-v1 (same spaces, dynamics and rewards as WarpPendulum-v0)
PPO_ZOO_PENDULUM = {
    "n_timesteps": 100_000,
    "n_envs": 4,
    "n_steps": 1024,
    "gae_lambda": 0.95,
    "gamma": 0.9,
    "n_epochs": 10,
    "ent_coef": 0.0,
    "learning_rate": 1e-3,
    "clip_range": 0.2,
    "use_sde": True,
    "sde_sample_freq": 4,
}
BUDGETS = {"rpo": 16_384, "shac": 32_768, "ppo": 100_000}


def run(algo: str, seed: int, eval_every: int, n_episodes: int) -> dict:
    if algo == "ppo":
        settings = dict(PPO_ZOO_PENDULUM)
        settings.pop("n_timesteps")
        env = make_differentiable_vec_env(ENV_ID, n_envs=settings.pop("n_envs"), seed=seed)
        model = PPO("MlpPolicy", env, seed=seed, device="cpu", **settings)
    else:
        settings = dict(SETTINGS[(algo, ENV_ID)])
        settings.pop("n_timesteps")
        model = {"rpo": RPO, "shac": SHAC}[algo]("MlpPolicy", ENV_ID, seed=seed, device="cpu", **settings)
    eval_env = make_differentiable_vec_env(ENV_ID, n_envs=n_episodes)
    log = EvaluationLog(eval_env, every=eval_every, n_episodes=n_episodes, eval_seed=10_000 + seed)
    began = time.perf_counter()
    model.learn(BUDGETS[algo], callback=log)
    total = time.perf_counter() - began
    reached = log.first_reaching(THRESHOLD)
    return {
        "algo": algo,
        "seed": seed,
        "curve": log.history,
        "steps_to_threshold": None if reached is None else reached[0],
        "seconds_to_threshold": None if reached is None else reached[1],
        "final_return": log.history[-1][2],
        "total_seconds_with_evaluation": total,
    }


def aggregate(runs: list[dict], algos: list[str]) -> tuple[str, dict[str, float]]:
    """The table, and the ratios of median env steps to the threshold.

    A run that never reached the threshold counts as infinitely many steps (see :func:`common.summary`); a ratio is
    given only where both medians are finite.
    """
    rows, medians = [], {}
    for algo in algos:
        mine = [r for r in runs if r["algo"] == algo]
        steps = [r["steps_to_threshold"] for r in mine]
        seconds = [r["seconds_to_threshold"] for r in mine]
        median = float(np.median([np.inf if s is None else s for s in steps]))
        medians[algo] = median
        finals = [r["final_return"] for r in mine]
        rows.append([algo.upper(), len(mine), BUDGETS[algo], summary(steps), summary(seconds), f"{np.mean(finals):.0f}"])
    headers = ["algo", "seeds", "budget", "env steps to -200: median [min, max]", "train seconds to -200", "final return"]
    table = print_table(headers, rows)
    ratios = {
        f"{other}_steps_over_rpo_steps": medians[other] / medians["rpo"]
        for other in ("ppo", "shac")
        if other in medians and "rpo" in medians and np.isfinite(medians[other]) and np.isfinite(medians["rpo"])
    }
    return table, ratios


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", default=["rpo", "shac", "ppo"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--eval-every", type=int, default=1024)
    parser.add_argument("--eval-episodes", type=int, default=32)
    parser.add_argument("--from-results", action="store_true", help="re-aggregate and re-plot the saved JSON, no training")
    args = parser.parse_args()
    torch.set_num_threads(1)  # small networks: one thread is fastest, and runs do not compete for cores

    if args.from_results:
        saved = json.loads((RESULTS / "sample_efficiency.json").read_text())
        runs, info = saved["runs"], saved["machine"]
    else:
        runs, info = [], machine()
        for algo in args.algos:
            for seed in args.seeds:
                result = run(algo, seed, args.eval_every, args.eval_episodes)
                print(f"{algo} seed {seed}: -200 at {result['steps_to_threshold']} steps / "
                      f"{result['seconds_to_threshold']} s; final {result['final_return']:.0f}", flush=True)  # fmt: skip
                runs.append(result)
    algos = [a for a in args.algos if any(r["algo"] == a for r in runs)]
    table, ratios = aggregate(runs, algos)
    print("ratios of median env steps to -200:", {k: round(v, 2) for k, v in ratios.items()})
    payload = {"machine": info, "env": ENV_ID, "threshold": THRESHOLD, "budgets": BUDGETS, "runs": runs,
               "ratios": ratios, "table": table, "ppo_settings": PPO_ZOO_PENDULUM}  # fmt: skip
    print("wrote", write_json("sample_efficiency", payload))
    plot(runs, algos)


def plot(runs: list[dict], algos: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for algo in algos:
        curves = [np.array(r["curve"]) for r in runs if r["algo"] == algo]
        length = min(len(c) for c in curves)
        steps = curves[0][:length, 0]
        returns = np.stack([c[:length, 2] for c in curves])
        seconds = np.median(np.stack([c[:length, 1] for c in curves]), axis=0)
        for ax, x in zip(axes, (steps, seconds), strict=True):
            (line,) = ax.plot(x, np.median(returns, axis=0), label=f"{algo.upper()} ({len(curves)} seeds)")
            ax.fill_between(x, returns.min(axis=0), returns.max(axis=0), color=line.get_color(), alpha=0.2)
    for ax, label in zip(axes, ("env steps", "training seconds (CPU, evaluations excluded)"), strict=True):
        ax.axhline(THRESHOLD, color="k", linestyle="--", linewidth=0.8)
        ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("evaluation return (median, min-max over seeds)")
    axes[0].legend()
    fig.suptitle(f"{ENV_ID}: deterministic evaluation over 32 episodes", fontsize=10)
    fig.tight_layout()
    RESULTS.mkdir(parents=True, exist_ok=True)
    fig.savefig(RESULTS / "sample_efficiency.png", dpi=120)


if __name__ == "__main__":
    main()
