"""Where a locomotion control step spends its time: per-kernel times of one step, forward and forward+backward.

    python -m benchmarks.profile_step --device cpu --envs WarpAnt-v0 WarpHopper-v0 --num-envs 64
    python -m benchmarks.profile_step --device cuda:0 --envs WarpAnt-v0 --num-envs 4096 --tag h100

The step runs from the persistent buffers of :class:`~warp_envs.locomotion.graphs.GraphedStep` without capture (the
same kernels, in the same order, as a graph replays), so that each launch can be timed:

- on CUDA by Warp's CUDA activity timing (``wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)``), i.e. GPU time per
  kernel, without the host's launch overhead;
- on the CPU, where a launch runs synchronously in the calling thread, by the wall time of each ``wp.launch`` call
  (kernel time plus the Python launch overhead, which graph replays do not pay; the share of the graphed step's
  time that the kernels account for is printed as well).

Each measurement is a window of ``--horizon`` steps after a warm-up window; ``forward`` is a window without
gradients, ``forward+backward`` a window with gradients and its backward pass (which re-runs every step on a tape,
then its adjoint kernels: recompute). Kernels are grouped by name, adjoints separately (``(adj)``). The graphed rate
of the same window (captured graphs, replayed) is measured beside it. Writes ``benchmarks/results/profile_step[_<tag>].json``.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from typing import Any

import torch
import warp as wp

from benchmarks.common import machine, print_table, step_windows, write_json


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)
        wp.synchronize_device(str(device))


class LaunchTimer:
    """Wall time of every ``wp.launch`` / ``wp.launch_tiled`` call on the CPU (synchronous there), grouped by kernel."""

    def __init__(self) -> None:
        self.seconds: Counter[str] = Counter()
        self.calls: Counter[str] = Counter()
        self._originals: dict[str, Any] = {}

    def __enter__(self) -> LaunchTimer:
        for name in ("launch", "launch_tiled"):
            original = getattr(wp, name)
            self._originals[name] = original

            def timed(*args, _original=original, **kwargs):
                kernel = kwargs.get("kernel", args[0] if args else None)
                key = getattr(kernel, "key", str(kernel)) + (" (adj)" if kwargs.get("adjoint") else "")
                began = time.perf_counter()
                try:
                    return _original(*args, **kwargs)
                finally:
                    self.seconds[key] += time.perf_counter() - began
                    self.calls[key] += 1

            setattr(wp, name, timed)
        return self

    def __exit__(self, *exc: Any) -> None:
        for name, original in self._originals.items():
            setattr(wp, name, original)


def kernel_times(device: torch.device, run) -> tuple[Counter[str], Counter[str], float]:
    """:return: seconds and launches per kernel name of ``run()``, and its wall time"""
    _sync(device)
    if device.type == "cuda":
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
        began = time.perf_counter()
        run()
        _sync(device)
        wall = time.perf_counter() - began
        seconds: Counter[str] = Counter()
        calls: Counter[str] = Counter()
        for result in wp.timing_end():
            seconds[result.name] += result.elapsed / 1e3
            calls[result.name] += 1
        return seconds, calls, wall
    with LaunchTimer() as timer:
        began = time.perf_counter()
        run()
        wall = time.perf_counter() - began
    return timer.seconds, timer.calls, wall


def graphed_seconds(env, forward, forward_backward, repeats: int) -> tuple[float, float]:
    """:return: best wall seconds of the forward and forward+backward windows replayed from captured graphs"""
    from warp_envs.locomotion.graphs import GraphedStep

    env.graph_step = GraphedStep(env, capture=True)
    forward_backward()  # the first forward and backward run uncaptured, then capture
    forward_backward()
    best = {"fwd": float("inf"), "fwdbwd": float("inf")}
    for _ in range(repeats):
        for key, run in (("fwd", forward), ("fwdbwd", forward_backward)):
            _sync(env.device)
            began = time.perf_counter()
            run()
            _sync(env.device)
            best[key] = min(best[key], time.perf_counter() - began)
    return best["fwd"], best["fwdbwd"]


def profile(env_id: str, num_envs: int, device: str, horizon: int, gemm: str, top: int, repeats: int) -> dict[str, Any]:
    import warp_envs  # noqa: F401  (registers the envs)
    from warp_envs.locomotion.graphs import GraphedStep
    from warp_envs.vector_env import make_vector_env

    env = make_vector_env(
        env_id,
        num_envs,
        device=device,
        recompute=True,
        graph_capture=False,
        check_finite=False,
        use_tile_gemm=gemm == "tile",
    )
    env.graph_step = GraphedStep(env, capture=False)
    env.reset(seed=0)
    generator = torch.Generator(device=env.device).manual_seed(0)
    actions = torch.rand(horizon, num_envs, env.act_dim, generator=generator, device=env.device) * 2 - 1
    forward, forward_backward = step_windows(env, actions)
    forward_backward()  # warm-up: module loads, Newton's lazy allocations
    result: dict[str, Any] = {"env_id": env_id, "num_envs": num_envs, "horizon": horizon, "gemm": gemm, "passes": {}}
    for name, run in (("forward", forward), ("forward+backward", forward_backward)):
        seconds, calls, wall = kernel_times(env.device, run)
        total = sum(seconds.values())
        rows = [
            {
                "kernel": key,
                "ms_per_step": 1e3 * value / horizon,
                "launches_per_step": calls[key] / horizon,
                "share": value / total,
            }
            for key, value in seconds.most_common()
        ]
        result["passes"][name] = {
            "kernel_ms_per_step": 1e3 * total / horizon,
            "wall_ms_per_step": 1e3 * wall / horizon,
            "launches_per_step": sum(calls.values()) / horizon,
            "kernels": rows,
        }
        print(
            f"\n{env_id}, {num_envs} envs, {device}, {gemm} GEMM, {name}: kernels {1e3 * total / horizon:.2f} ms per step "
            f"({sum(calls.values()) / horizon:.0f} launches), wall without graphs {1e3 * wall / horizon:.2f} ms per step"
        )
        print_table(
            ["kernel", "ms / step", "launches / step", "share"],
            [
                [r["kernel"][:90], f"{r['ms_per_step']:.3f}", f"{r['launches_per_step']:.0f}", f"{100 * r['share']:.1f}%"]
                for r in rows[:top]
            ],
        )
    fwd, fwdbwd = graphed_seconds(env, forward, forward_backward, repeats)
    result["graphed_ms_per_step"] = {"forward": 1e3 * fwd / horizon, "forward+backward": 1e3 * fwdbwd / horizon}
    result["graphed_env_steps_per_s"] = {"forward": num_envs * horizon / fwd, "forward+backward": num_envs * horizon / fwdbwd}
    print(
        f"graphed: forward {1e3 * fwd / horizon:.2f} ms per step ({num_envs * horizon / fwd:,.0f} env-steps/s), "
        f"forward+backward {1e3 * fwdbwd / horizon:.2f} ms per step ({num_envs * horizon / fwdbwd:,.0f} env-steps/s)"
    )
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=["WarpAnt-v0", "WarpHopper-v0"])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[64])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--horizon", type=int, default=8)
    parser.add_argument("--gemm", choices=["tile", "dense"], nargs="+", default=["tile"])
    parser.add_argument("--top", type=int, default=15, help="kernels per table")
    parser.add_argument("--repeats", type=int, default=3, help="graphed windows timed (the best counts)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--tag", default=None)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    results = [
        profile(env_id, num_envs, args.device, args.horizon, gemm, args.top, args.repeats)
        for env_id in args.envs
        for num_envs in args.num_envs
        for gemm in args.gemm
    ]
    name = "profile_step" + (f"_{args.tag}" if args.tag else "")
    path = write_json(name, {"machine": machine(args.device), "device": args.device, "results": results})
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
