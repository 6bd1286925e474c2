"""Env throughput: env-steps/s of the classic Warp envs, forward and forward+backward (a 32-step BPTT window).

Also the time of one batched step (ms/step), which at small batches is the host's overhead per step.

    python -m benchmarks.throughput --device cpu --num-envs 1 64 1024 4096
    python -m benchmarks.throughput --device cuda:0 --num-envs 4096 65536 --tag gpu

Writes ``benchmarks/results/throughput_<tag>.json`` and ``.png``.
"""

from __future__ import annotations

import argparse
import time

import gymnasium
import torch

import warp_envs  # noqa: F401  (registers the envs)
from benchmarks.common import RESULTS, machine, print_table, step_windows, write_json

CLASSIC = ("WarpPendulum-v0", "WarpCartPoleSwingUp-v0", "WarpAcrobotSwingUp-v0")


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def measure(env_id: str, num_envs: int, device: str, horizon: int, repeats: int, min_seconds: float) -> dict[str, float]:
    """Steps per second of ``num_envs`` envs: forward only (no grad) and a ``horizon``-step window forward+backward."""
    env = gymnasium.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", device=device)
    env.reset(seed=0)
    torch_device = env.device
    act_dim = env.single_action_space.shape[0]
    generator = torch.Generator(device=torch_device).manual_seed(0)
    actions = torch.rand(horizon, num_envs, act_dim, device=torch_device, generator=generator) * 2 - 1

    forward_window, backward_window = step_windows(env, actions)

    results = {}
    for name, run in (("forward", forward_window), ("forward_backward", backward_window)):
        run()  # warm-up: kernel compilation, allocator
        _sync(torch_device)
        best = float("inf")
        for _ in range(repeats):
            windows = 0
            began = time.perf_counter()
            while True:
                run()
                windows += 1
                _sync(torch_device)
                elapsed = time.perf_counter() - began
                if elapsed >= min_seconds:
                    break
            best = min(best, elapsed / windows)
        results[name] = num_envs * horizon / best
    env.close()
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--envs", nargs="+", default=list(CLASSIC))
    parser.add_argument("--horizon", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--min-seconds", type=float, default=1.0, help="time each repeat at least this long")
    parser.add_argument("--tag", default=None, help="name of the result files (default: the device type)")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    tag = args.tag or torch.device(args.device).type

    rows, records = [], []
    for env_id in args.envs:
        for num_envs in args.num_envs:
            result = measure(env_id, num_envs, args.device, args.horizon, args.repeats, args.min_seconds)
            ratio = result["forward"] / result["forward_backward"]
            # Time of one batched step, the host overhead where the batch is small.
            ms = {f"{key}_ms_per_step": 1e3 * num_envs / rate for key, rate in result.items()}
            records.append({"env": env_id, "num_envs": num_envs, **result, **ms})
            rows.append(
                [
                    env_id,
                    num_envs,
                    f"{result['forward']:,.0f}",
                    f"{result['forward_backward']:,.0f}",
                    f"{ratio:.1f}",
                    f"{ms['forward_ms_per_step']:.3f}",
                    f"{ms['forward_backward_ms_per_step']:.3f}",
                ]
            )
            print(f"{env_id} N={num_envs}: {result}", flush=True)
    headers = ["env", "num_envs", "fwd steps/s", "fwd+bwd steps/s", "fwd / fwd+bwd", "fwd ms/step", "fwd+bwd ms/step"]
    table = print_table(headers, rows)
    payload = {"machine": machine(args.device), "device": args.device, "horizon": args.horizon, "results": records,
               "table": table}  # fmt: skip
    print("wrote", write_json(f"throughput_{tag}", payload))
    plot(records, tag, payload["machine"])


def plot(records: list[dict], tag: str, machine_info: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, key in zip(axes, ("forward", "forward_backward"), strict=True):
        for env_id in sorted({r["env"] for r in records}):
            points = [(r["num_envs"], r[key]) for r in records if r["env"] == env_id]
            ax.plot(*zip(*points, strict=True), marker="o", label=env_id)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("num_envs")
        ax.set_title(key.replace("_", "+"))
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("env-steps/s")
    axes[0].legend()
    fig.suptitle(f"Warp env throughput ({machine_info.get('gpu', machine_info['cpu'])})", fontsize=9)
    fig.tight_layout()
    RESULTS.mkdir(parents=True, exist_ok=True)
    fig.savefig(RESULTS / f"throughput_{tag}.png", dpi=120)


if __name__ == "__main__":
    main()
