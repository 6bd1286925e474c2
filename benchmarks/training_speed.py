"""Training speed of RPO and SHAC: seconds per iteration, and where they go (window, policy epochs, critic, other).

    python -m benchmarks.training_speed --device cpu --envs WarpPendulum-v0 --num-envs 64 256
    python -m benchmarks.training_speed --device cuda:0 --envs WarpPendulum-v0 WarpAnt-v0 --num-envs 1024 4096 16384 --tag gpu

Each row is timed twice, on the same model after a warm-up iteration:

- ``s / iteration``: ``learn()`` over ``--iterations`` iterations, untouched; the device is synchronised only at the
  start and the end. This is the training speed.
- the split: the same iterations again with the device synchronised around each phase, so that each phase's time
  is its own: the window (rollout, its backward pass and the iteration's readout: ``collect_rollouts``), the policy
  epochs (``_train_actor``), the critic regression and target update (``_train_critic``), and the rest of
  ``learn()`` (logging, schedules, the KL and explained variance after the update). The extra synchronisations
  cost time of their own, which the split's total shows against the untouched one.

``--modes`` compares, in one run on one machine: ``eager`` (``sync_free=False``: every check read on the host where it
is made, the iteration before it was made sync-free), ``sync_free`` (no host reads inside the iteration, fused Adam, the critic
phase launched eagerly) and ``captured`` (the default on CUDA: ``sync_free`` with the critic phase replayed as one
CUDA graph). Writes ``benchmarks/results/training_speed_<tag>.json``.
"""

from __future__ import annotations

import argparse
import functools
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path

import torch

from benchmarks.common import machine, print_table, write_json
from sb3_rpo import RPO, SHAC

PHASES = {"window": "collect_rollouts", "policy epochs": "_train_actor", "critic": "_train_critic"}


def synchronize(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def timed_phases(model: RPO, device: str) -> tuple[dict[str, float], Callable[[], None]]:
    """Wrap the model's phase methods to add up their synchronised wall time; returns the totals and an undo."""
    totals: dict[str, float] = defaultdict(float)

    def wrap(phase: str, method: Callable) -> Callable:
        @functools.wraps(method)
        def timed(*args, **kwargs):
            synchronize(device)
            began = time.perf_counter()
            result = method(*args, **kwargs)
            synchronize(device)
            totals[phase] += time.perf_counter() - began
            return result

        return timed

    for phase, name in PHASES.items():
        setattr(model, name, wrap(phase, getattr(model, name)))

    def undo() -> None:
        for name in PHASES.values():
            delattr(model, name)

    return totals, undo


MODES = {
    "eager": {"sync_free": False},
    "sync_free": {"sync_free": True, "capture_critic_update": False},
    "captured": {"sync_free": True, "capture_critic_update": True},
}


def measure(algo: str, env_id: str, num_envs: int, device: str, iterations: int, net_arch: list[int], mode: str):
    model = {"rpo": RPO, "shac": SHAC}[algo]("MlpPolicy", env_id, n_envs=num_envs, device=device, seed=0,
                                             policy_kwargs={"net_arch": net_arch}, **MODES[mode])  # fmt: skip
    per_iteration = model.n_steps * num_envs
    model.learn(2 * per_iteration)  # warm-up: kernel compilation, graph capture, the allocator
    synchronize(device)
    began = time.perf_counter()
    model.learn(per_iteration * iterations, reset_num_timesteps=False)
    synchronize(device)
    seconds = (time.perf_counter() - began) / iterations

    totals, undo = timed_phases(model, device)
    synchronize(device)
    began = time.perf_counter()
    model.learn(per_iteration * iterations, reset_num_timesteps=False)
    synchronize(device)
    split_total = (time.perf_counter() - began) / iterations
    undo()
    split = {phase: totals[phase] / iterations for phase in PHASES}
    split["other"] = split_total - sum(split.values())
    return {
        "seconds_per_iteration": seconds,
        "env_steps_per_second": per_iteration / seconds,
        "split_seconds_per_iteration": split,
        "split_total_seconds_per_iteration": split_total,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--envs", nargs="+", default=["WarpPendulum-v0"])
    parser.add_argument("--algos", nargs="+", default=["rpo", "shac"])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[64, 256])
    parser.add_argument("--modes", nargs="+", default=None, choices=list(MODES),
                        help="default: all three on CUDA, eager and sync_free on the CPU")  # fmt: skip
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--net-arch", type=int, nargs="+", default=[400, 200, 100], help="the paper's default MLP")
    parser.add_argument("--time-budget", type=float, default=None, help="seconds; rows not started by then are skipped")
    parser.add_argument("--tag", default=None)
    parser.add_argument("--out-dir", type=Path, default=None, help="also write the result file here")
    args = parser.parse_args()
    tag = args.tag or torch.device(args.device).type
    if args.modes is None:
        args.modes = list(MODES) if args.device.startswith("cuda") else ["eager", "sync_free"]
    began = time.perf_counter()
    rows, records = [], []
    for env_id in args.envs:
        for num_envs in args.num_envs:
            for algo in args.algos:
                for mode in args.modes:
                    if args.time_budget is not None and time.perf_counter() - began > args.time_budget:
                        print(f"time budget spent: {env_id} {algo} {num_envs} {mode} not measured", flush=True)
                        continue
                    result = measure(algo, env_id, num_envs, args.device, args.iterations, args.net_arch, mode)
                    records.append({"env": env_id, "algo": algo, "num_envs": num_envs, "mode": mode, **result})
                    split = result["split_seconds_per_iteration"]
                    rows.append([env_id, algo.upper(), num_envs, mode, f"{result['env_steps_per_second']:,.0f}",
                                 f"{1e3 * result['seconds_per_iteration']:.1f}",
                                 *(f"{1e3 * split[phase]:.1f}" for phase in [*PHASES, "other"]),
                                 f"{result['seconds_per_iteration'] / split['window']:.2f}"])  # fmt: skip
                    print(records[-1], flush=True)
    headers = ["env", "algo", "envs", "mode", "env-steps/s", "ms / iteration", "window ms", "policy epochs ms",
               "critic ms", "other ms", "iteration / window"]  # fmt: skip
    table = print_table(headers, rows)
    payload = {"machine": machine(args.device), "device": args.device, "net_arch": args.net_arch,
               "iterations": args.iterations, "results": records, "table": table}  # fmt: skip
    path = write_json(f"training_speed_{tag}", payload)
    if args.out_dir is not None:
        args.out_dir.mkdir(parents=True, exist_ok=True)
        (args.out_dir / path.name).write_text(path.read_text())
    print("wrote", path)


if __name__ == "__main__":
    main()
