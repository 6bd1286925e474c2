"""What data-parallel training costs and buys: seconds per RPO iteration with 1 rank and with W ranks, ``--num-envs``
envs per rank (weak scaling: every rank does the work of the 1-rank run, and the ranks wait for each other at every
all-reduce).

    python -m benchmarks.data_parallel                                  # CPU: 1 and 2 processes (gloo), 1 thread each
    python -m benchmarks.data_parallel --device cuda --ranks 1 2 4 8 --envs WarpAnt-v0 --num-envs 4096
                                                                         # one GPU per rank (NCCL)

The robots run their control steps from captured graphs, as by default (``--no-graphs``: without).

Each configuration runs in fresh processes (one per rank, a file rendezvous, no torchrun needed) that build the env and
the model, run ``--warmup`` iterations, then ``--iterations`` timed ones; the time of an iteration is rank 0's (from one
``on_rollout_start`` to the next). Reported per env and W: the median seconds per iteration, env steps per second of all
ranks, the overhead per iteration ``t(W) - t(1)`` and the scaling efficiency ``steps/s(W) / (W steps/s(1))`` (1 is
linear). Configurations run one after another, so that they do not share cores or GPUs; on a CPU machine each rank gets
one core (``--threads``), and W must not exceed the cores. Writes ``benchmarks/results/data_parallel_<tag>.json`` and
``data_parallel_<tag>.png``.
"""

from __future__ import annotations

import argparse
import datetime
import multiprocessing
import os
import statistics
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any

import torch

from benchmarks.common import RESULTS, machine, print_table, write_json


def _rank(rank: int, world_size: int, folder: str, config: dict[str, Any]) -> None:
    import torch.distributed as dist
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_rpo import RPO

    torch.set_num_threads(config["threads"])
    device = torch.device(config["device"], rank) if config["device"] == "cuda" else torch.device("cpu")
    result: dict[str, Any]
    try:
        if world_size > 1:
            if device.type == "cuda":
                torch.cuda.set_device(device)
            dist.init_process_group(
                "nccl" if device.type == "cuda" else "gloo",
                init_method=f"file://{folder}/rendezvous",
                rank=rank,
                world_size=world_size,
                timeout=datetime.timedelta(minutes=5),
            )

        class IterationClock(BaseCallback):
            def __init__(self) -> None:
                super().__init__()
                self.starts: list[float] = []

            def _on_rollout_start(self) -> None:
                if device.type == "cuda":
                    torch.cuda.synchronize(device)
                self.starts.append(time.perf_counter())

            def _on_step(self) -> bool:
                return True

        env_kwargs = {"graph_capture": False} if config["no_graphs"] else {}
        model = RPO(
            "MlpPolicy",
            config["env"],
            n_envs=config["num_envs"],
            device=device,
            seed=0,
            env_kwargs=env_kwargs,
            policy_kwargs={"net_arch": [400, 200, 100]},
            process_group="auto" if world_size > 1 else None,
        )
        clock = IterationClock()
        iterations = config["warmup"] + config["iterations"]
        # one more start than timed iterations closes the last one
        model.learn((iterations + 1) * model.n_steps * config["num_envs"] * world_size, callback=clock)
        seconds = [b - a for a, b in zip(clock.starts, clock.starts[1:], strict=False)][config["warmup"] :]
        result = {"seconds": seconds, "steps_per_iteration": model.n_steps * config["num_envs"]}
    except BaseException:  # noqa: BLE001 - reported by the parent
        result = {"error": traceback.format_exc()}
    torch.save(result, Path(folder) / f"rank{rank}.pt")
    os._exit(0)


def measure(config: dict[str, Any], world_size: int, timeout: float) -> dict[str, Any]:
    """Rank 0's seconds per timed iteration with ``world_size`` ranks, and one rank's env steps per iteration."""
    context = multiprocessing.get_context("spawn")
    with tempfile.TemporaryDirectory() as folder:
        processes = [context.Process(target=_rank, args=(r, world_size, folder, config)) for r in range(world_size)]
        for process in processes:
            process.start()
        deadline = time.monotonic() + timeout
        for process in processes:
            process.join(max(0.0, deadline - time.monotonic()))
        for process in processes:
            if process.is_alive():
                process.kill()
        results = [torch.load(Path(folder) / f"rank{r}.pt") if (Path(folder) / f"rank{r}.pt").exists() else None
                   for r in range(world_size)]  # fmt: skip
    for rank, result in enumerate(results):
        if result is None:
            raise RuntimeError(f"rank {rank} of {world_size} gave no result within {timeout} s")
        if "error" in result:
            raise RuntimeError(f"rank {rank} of {world_size} failed:\n{result['error']}")
    return results[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", nargs="+", default=["WarpPendulum-v0", "WarpCartPoleSwingUp-v0", "WarpHopper-v0"])
    parser.add_argument("--ranks", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--num-envs", type=int, default=64, help="envs per rank")
    parser.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    parser.add_argument("--no-graphs", action="store_true", help="the robots' control steps without captured graphs")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per rank")
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--timeout", type=float, default=600, help="seconds per configuration")
    parser.add_argument("--tag", default=None, help="default: the device")
    args = parser.parse_args()
    tag = args.tag or args.device
    if args.device == "cpu" and max(args.ranks) * args.threads > (os.cpu_count() or 1):
        parser.error(f"{max(args.ranks)} ranks x {args.threads} threads need more than this machine's {os.cpu_count()} cores")
    if args.device == "cuda" and max(args.ranks) > torch.cuda.device_count():
        parser.error(f"{max(args.ranks)} ranks need as many GPUs; this machine has {torch.cuda.device_count()}")
    rows, records = [], []
    for env_id in args.envs:
        config = {**vars(args), "env": env_id}
        baseline = None
        for world_size in args.ranks:
            measured = measure(config, world_size, args.timeout)
            seconds = statistics.median(measured["seconds"])
            steps_per_second = world_size * measured["steps_per_iteration"] / seconds
            if world_size == 1:
                baseline = {"seconds": seconds, "steps_per_second": steps_per_second}
            overhead = None if baseline is None else seconds - baseline["seconds"]
            efficiency = None if baseline is None else steps_per_second / (world_size * baseline["steps_per_second"])
            records.append({"env": env_id, "ranks": world_size, "seconds_per_iteration": seconds,
                            "steps_per_second": steps_per_second, "overhead_seconds": overhead,
                            "scaling_efficiency": efficiency})  # fmt: skip
            rows.append([env_id, world_size, f"{seconds:.3f}", f"{steps_per_second:,.0f}",
                         "" if overhead is None else f"{overhead * 1e3:+.0f} ms",
                         "" if efficiency is None else f"{efficiency:.3f}"])  # fmt: skip
            print(f"{env_id} x {world_size} ranks: {seconds:.3f} s per iteration", flush=True)
    table = print_table(["env", "ranks", "s / iteration", "env steps / s", "overhead", "efficiency"], rows)
    payload = {"machine": machine(args.device), "settings": vars(args), "results": records, "table": table,
               "measured": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}  # fmt: skip
    print(f"wrote {write_json(f'data_parallel_{tag}', payload)}")
    plot(records, RESULTS / f"data_parallel_{tag}.png", args)


def plot(records: list[dict[str, Any]], path: Path, args: argparse.Namespace) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(5, 3.5))
    for env_id in args.envs:
        mine = [r for r in records if r["env"] == env_id and r["scaling_efficiency"] is not None]
        axis.plot([r["ranks"] for r in mine], [r["scaling_efficiency"] for r in mine], "o-", label=env_id)
    axis.axhline(1.0, color="grey", lw=0.8, ls="--")
    axis.set_xlabel("ranks")
    axis.set_ylabel("scaling efficiency (1 = linear)")
    axis.set_xticks(args.ranks)
    axis.set_title(f"RPO data-parallel, {args.num_envs} envs per rank, {args.device}")
    axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
