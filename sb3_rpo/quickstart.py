"""Train RPO (or SHAC) on a differentiable Warp env, evaluate as it learns, and show the result.

    python -m sb3_rpo.quickstart                       # RPO on WarpPendulum-v0, ~12k env steps, about a minute on a CPU
    python -m sb3_rpo.quickstart --algo shac --timesteps 24576

Prints a table of (env steps, seconds, evaluation return), saves the model and a learning-curve PNG
under ``--out`` (default ``runs/quickstart/<algo>_<env>``). The settings are those of the env's entry in
``hyperparams/<algo>.yml`` (a test keeps the two equal).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.utils import LinearSchedule

from sb3_rpo.common.vec_env import make_differentiable_vec_env
from sb3_rpo.rpo import RPO
from sb3_rpo.shac import SHAC
from warp_envs import set_warp_verbose

#: tuned settings per (algo, env id): the quickstart's defaults, equal to hyperparams/<algo>.yml
SETTINGS: dict[tuple[str, str], dict[str, Any]] = {
    ("rpo", "WarpPendulum-v0"): {
        "n_timesteps": 12_288,
        "n_envs": 8,
        "n_steps": 32,
        "gamma": 0.95,
        "learning_rate": LinearSchedule(3e-3, 0.0, 1.0),
        "critic_learning_rate": 5e-3,
        "n_epochs": 8,
        "batch_size": 64,
        "policy_kwargs": {"net_arch": [64, 64]},
    },
    ("shac", "WarpPendulum-v0"): {
        "n_timesteps": 24_576,
        "n_envs": 4,
        "n_steps": 32,
        "gamma": 0.95,
        "learning_rate": LinearSchedule(3e-3, 0.0, 1.0),
        "critic_learning_rate": 5e-3,
        "policy_kwargs": {"net_arch": [64, 64]},
    },
}
ALGOS = {"rpo": RPO, "shac": SHAC}


class _EvaluateEvery(BaseCallback):
    """Evaluate every ``every`` env steps, always from the same start states (``eval_seed``), and print a row."""

    def __init__(self, eval_env, every: int, n_episodes: int, eval_seed: int) -> None:
        super().__init__()
        self.eval_env, self.every, self.n_episodes, self.eval_seed = eval_env, every, n_episodes, eval_seed
        self.next_eval = every
        self.rows: list[tuple[int, float, float, float]] = []
        self._start = time.perf_counter()
        self._eval_time = 0.0

    def _on_step(self) -> bool:
        # the last window is evaluated after its update, by the caller
        if self.next_eval <= self.num_timesteps < self.model._total_timesteps:
            self.next_eval += self.every
            self.evaluate()
        return True

    def evaluate(self) -> None:
        began = time.perf_counter()
        self.eval_env.seed(self.eval_seed)
        mean, std = evaluate_policy(self.model, self.eval_env, n_eval_episodes=self.n_episodes, deterministic=True)
        self._eval_time += time.perf_counter() - began
        seconds = time.perf_counter() - self._start - self._eval_time
        self.rows.append((self.num_timesteps, seconds, float(mean), float(std)))
        print(f"| {self.num_timesteps:9d} | {seconds:7.1f} | {mean:9.1f} +- {std:5.1f} |", flush=True)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=sorted(ALGOS), default="rpo")
    parser.add_argument("--env", default="WarpPendulum-v0")
    parser.add_argument("--timesteps", type=int, default=None, help="env steps (default: the tuned budget)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--eval-every", type=int, default=1024, help="env steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=32)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--verbose", action="store_true", help="show Warp's kernel-module messages")
    args = parser.parse_args(argv)
    # importing warp_envs made Warp quiet (its per-module lines would land inside the table)
    set_warp_verbose(args.verbose)
    if (args.algo, args.env) not in SETTINGS:
        known = ", ".join(f"{algo} on {env}" for algo, env in SETTINGS)
        parser.error(f"no tuned settings for {args.algo} on {args.env}; the quickstart knows {known} (sb3_rpo.zoo: all envs)")
    settings = dict(SETTINGS[(args.algo, args.env)])
    timesteps = args.timesteps or settings.pop("n_timesteps")
    settings.pop("n_timesteps", None)
    out = args.out or Path("runs") / "quickstart" / f"{args.algo}_{args.env}"
    out.mkdir(parents=True, exist_ok=True)
    if args.device == "cpu":
        torch.set_num_threads(1)  # small networks: one thread is fastest

    model = ALGOS[args.algo]("MlpPolicy", args.env, seed=args.seed, device=args.device, **settings)
    eval_env = make_differentiable_vec_env(args.env, n_envs=args.eval_episodes, device=args.device)
    print(f"{args.algo.upper()} on {args.env}: {timesteps} env steps, {model.n_envs} envs x {model.n_steps}-step windows")
    print("| env steps | seconds | eval return (mean +- std) |\n|-----------|---------|---------------------------|")
    callback = _EvaluateEvery(eval_env, args.eval_every, args.eval_episodes, eval_seed=args.seed + 1000)
    callback.init_callback(model)
    callback.evaluate()
    model.learn(timesteps, callback=callback)
    callback.evaluate()
    model.save(out / "model")
    steps, seconds, mean, std = callback.rows[-1]
    result = {"algo": args.algo, "env": args.env, "seed": args.seed, "env_steps": steps, "seconds": seconds,
              "eval_return_mean": mean, "eval_return_std": std, "curve": callback.rows}  # fmt: skip
    (out / "result.json").write_text(json.dumps(result, indent=2))
    _plot(callback.rows, out / "learning_curve.png", f"{args.algo.upper()} on {args.env} (seed {args.seed})")
    print(f"final evaluation return {mean:.1f} +- {std:.1f} after {steps} env steps ({seconds:.0f} s of training)")
    print(f"saved {out / 'model.zip'}, {out / 'result.json'}, {out / 'learning_curve.png'}")
    return result


def _plot(rows: list[tuple[int, float, float, float]], path: Path, title: str) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no plot (pip install 'sb3-rpo[extra]')")
        return
    steps = [r[0] for r in rows]
    means = [r[2] for r in rows]
    stds = [r[3] for r in rows]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, means, marker="o")
    low = [m - s for m, s in zip(means, stds, strict=True)]
    high = [m + s for m, s in zip(means, stds, strict=True)]
    ax.fill_between(steps, low, high, alpha=0.2)
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
