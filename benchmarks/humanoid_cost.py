"""What a ``WarpHumanoid-v0`` control step costs, and what fewer substeps or a reused mass matrix would change.

    python -m benchmarks.humanoid_cost throughput --configs 48 48:fuse=0 24 48:mmi=4 --repeats 3
    python -m benchmarks.humanoid_cost substeps --substeps 48 32 24
    python -m benchmarks.humanoid_cost check --configs 48:fuse=0

A configuration is ``<substeps>[:mmi=<k>][:fuse=<0|1>]``: the substeps per control step, the mass-matrix interval
(``mass_matrix_interval``) and whether Featherstone's tile kernel fuses the Cholesky factorisation into the mass-matrix
assembly (``fuse=1``, the default here: Newton's default and the Humanoid's before it shipped unfused; ``fuse=0``
assembles with the tile kernel and factorises with Newton's scalar Cholesky, whose adjoint is empty because the
solve's adjoint carries the gradient to the mass matrix; the robot's ``fuse_cholesky``).

- ``throughput``: env-steps/s forward (no gradients) and forward+backward (a ``--horizon``-step window and its
  backward) at ``--num-envs`` envs, graphs on (the defaults), every configuration in one process and timed in turn,
  round after round (A B C A B C ...), the best round counting: the machine is shared, so only ratios within a run
  are meant to be read.
- ``substeps``: for each configuration against the first (the reference, DFlex's 48): how far trajectories move apart
  under the same random actions from the same start states (mean ``|joint_q|`` difference and the reward's, after
  a number of control steps, through ``step_from``: no resets); the agreement of dR/du over short windows from the
  same states (cosine and relative error per env against the reference; in the air from the start and on the ground
  after a passive fall); and the tail of per-step ``|dR/du_t|`` over 32-step windows of random actions with resets
  (``gradient_outliers.py``'s measure: quantiles, largest over median per window, non-finite samples).
- ``check``: for each configuration against the default (48 substeps, fused): the largest difference of next states,
  rewards, dR/du and dR/ds0 over a window, and whether they are bit-identical.

Writes ``benchmarks/results/humanoid_<command>[_<tag>].json``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import torch

from benchmarks.common import machine, print_table, write_json
from benchmarks.gradient_outliers import window_gradients

ENV_ID = "WarpHumanoid-v0"


def parse_config(text: str) -> dict[str, int]:
    """``"24:mmi=2:fuse=0"`` -> ``{"substeps": 24, "mmi": 2, "fuse": 0}``"""
    head, *options = text.split(":")
    config = {"substeps": int(head), "mmi": 1, "fuse": 1}
    for option in options:
        key, value = option.split("=")
        if key not in ("mmi", "fuse"):
            raise ValueError(f"unknown option {key!r} in {text!r}")
        config[key] = int(value)
    return config


def make_env(config: dict[str, int], num_envs: int, **kwargs: Any):
    import warp_envs  # noqa: F401  (registers the envs)
    from warp_envs.locomotion.humanoid import HumanoidVectorEnv
    from warp_envs.vector_env import make_vector_env

    # The fusion is a class attribute of the robot (not a constructor argument): set it for this env's construction.
    shipped = HumanoidVectorEnv.fuse_cholesky
    HumanoidVectorEnv.fuse_cholesky = bool(config["fuse"])
    try:
        return make_vector_env(
            ENV_ID, num_envs, device="cpu", substeps=config["substeps"], mass_matrix_interval=config["mmi"], **kwargs
        )
    finally:
        HumanoidVectorEnv.fuse_cholesky = shipped


def label(config: dict[str, int]) -> str:
    text = f"{config['substeps']} substeps"
    if config["mmi"] != 1:
        text += f", mass matrix every {config['mmi']}"
    if not config["fuse"]:
        text += ", unfused Cholesky"
    return text


# ----------------------------------------------------------------------------------------------
# throughput
# ----------------------------------------------------------------------------------------------
def throughput(args: argparse.Namespace) -> dict[str, Any]:
    from benchmarks.common import step_windows

    configs = [parse_config(text) for text in args.configs]
    runs = []
    for config in configs:
        env = make_env(config, args.num_envs, check_finite=False)
        env.reset(seed=0)
        generator = torch.Generator().manual_seed(0)
        actions = torch.rand(args.horizon, args.num_envs, env.act_dim, generator=generator) * 2 - 1
        forward, forward_backward = step_windows(env, actions)
        forward_backward()  # the first forward and backward run uncaptured (module loads), then capture
        forward_backward()
        runs.append({"config": config, "env": env, "fwd": forward, "fwdbwd": forward_backward, "seconds": {}})
    for round_index in range(args.repeats):
        for run in runs:
            for key in ("fwd", "fwdbwd"):
                began = time.perf_counter()
                run[key]()
                run["seconds"].setdefault(key, []).append(time.perf_counter() - began)
        print(f"round {round_index + 1}/{args.repeats} done", flush=True)
    base = min(runs[0]["seconds"]["fwdbwd"])
    rows, results = [], []
    for run in runs:
        best = {key: min(values) for key, values in run["seconds"].items()}
        rate = {key: args.num_envs * args.horizon / value for key, value in best.items()}
        results.append(
            {
                **run["config"],
                "label": label(run["config"]),
                "seconds_per_window": run["seconds"],
                "env_steps_per_s": {"forward": rate["fwd"], "forward+backward": rate["fwdbwd"]},
                "ms_per_step": {
                    "forward": 1e3 * best["fwd"] / args.horizon,
                    "forward+backward": 1e3 * best["fwdbwd"] / args.horizon,
                },
                "fwdbwd_speedup_vs_first": base / best["fwdbwd"],
            }
        )
        rows.append(
            [
                label(run["config"]),
                f"{rate['fwd']:,.0f}",
                f"{rate['fwdbwd']:,.0f}",
                f"{best['fwdbwd'] / best['fwd']:.1f}",
                f"{base / best['fwdbwd']:.2f}",
            ]
        )
    print(
        f"\n{ENV_ID}, {args.num_envs} envs, windows of {args.horizon} steps, graphs on, "
        f"best of {args.repeats} interleaved rounds"
    )
    print_table(["configuration", "fwd env-steps/s", "fwd+bwd env-steps/s", "fwd+bwd / fwd", "fwd+bwd speed-up"], rows)
    return {"num_envs": args.num_envs, "horizon": args.horizon, "repeats": args.repeats, "results": results}


# ----------------------------------------------------------------------------------------------
# substeps
# ----------------------------------------------------------------------------------------------
def start_states(num_envs: int, seed: int) -> torch.Tensor:
    env = make_env(parse_config("48"), num_envs, check_finite=False)
    env.reset(seed=seed)
    return env.get_state().detach().clone()


def rollout(env, state: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:return: the states ``(T + 1, N, S)`` and rewards ``(T, N)`` of ``step_from`` under ``actions``"""
    states, rewards = [state], []
    with torch.no_grad():
        for t in range(actions.shape[0]):
            state, _, reward, _ = env.step_from(state, actions[t])
            states.append(state)
            rewards.append(reward)
    return torch.stack(states), torch.stack(rewards)


def window_dR_du(env, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """:return: ``(N, T * A)`` the gradient of the window's summed reward with respect to its actions, per env"""
    window = actions.clone().requires_grad_(True)
    total = torch.zeros(())
    with torch.enable_grad():
        for t in range(actions.shape[0]):
            state, _, reward, _ = env.step_from(state, window[t])
            total = total + reward.sum()
        (grad,) = torch.autograd.grad(total, window)
    return grad.permute(1, 0, 2).reshape(actions.shape[1], -1)


def agreement(grad: torch.Tensor, reference: torch.Tensor) -> dict[str, float]:
    grad, reference = grad.double(), reference.double()
    cosine = torch.nn.functional.cosine_similarity(grad, reference, dim=1)
    relative = (grad - reference).norm(dim=1) / reference.norm(dim=1)
    return {
        "cosine_median": float(cosine.median()),
        "cosine_min": float(cosine.min()),
        "relative_error_median": float(relative.median()),
        "relative_error_max": float(relative.max()),
        "finite": bool(torch.isfinite(grad).all()),
    }


def substeps(args: argparse.Namespace) -> dict[str, Any]:
    counts = args.substeps
    n = args.num_envs
    states0 = start_states(n, args.seed)
    generator = torch.Generator().manual_seed(args.seed)
    actions = torch.rand(max(args.divergence_steps), n, 21, generator=generator) * 2 - 1
    passive = torch.zeros(args.settle, n, 21)
    envs = {count: make_env(parse_config(count), n, check_finite=False) for count in counts}
    reference = counts[0]
    out: dict[str, Any] = {"reference": reference, "num_envs": n, "seed": args.seed, "per_substeps": {}}

    # trajectories
    trajectories = {count: rollout(envs[count], states0, actions) for count in counts}
    coords = envs[reference].coord_count
    ref_states, ref_rewards = trajectories[reference]
    divergence_rows = []
    for count in counts:
        states, rewards = trajectories[count]
        entry = {}
        for steps in args.divergence_steps:
            dq = (states[steps, :, :coords] - ref_states[steps, :, :coords]).abs().mean()
            dr = (rewards[:steps] - ref_rewards[:steps]).abs().mean()
            height = (states[steps, :, 2] - ref_states[steps, :, 2]).abs().mean()
            entry[str(steps)] = {
                "joint_q_mean_abs_diff": float(dq),
                "reward_mean_abs_diff": float(dr),
                "height_mean_abs_diff": float(height),
            }
        entry["finite"] = bool(torch.isfinite(states).all())
        entry["mean_reward"] = float(rewards.mean())
        out["per_substeps"][count] = {"divergence": entry}
        divergence_rows.append(
            [count]
            + [
                f"{entry[str(s)]['joint_q_mean_abs_diff']:.3g} / {entry[str(s)]['reward_mean_abs_diff']:.3g}"
                for s in args.divergence_steps
            ]
            + [f"{entry['mean_reward']:.3f}", entry["finite"]]
        )
    print(f"\n{ENV_ID}, {n} envs, random actions from the same start states, against {reference} substeps:")
    print("mean |joint_q| difference / mean |reward| difference (over the steps so far) after t control steps")
    print_table(["substeps"] + [f"t = {s}" for s in args.divergence_steps] + ["mean reward", "finite"], divergence_rows)

    if args.divergence_only:
        return out
    # gradient agreement over short windows: in the air from the start, and on the ground after a passive fall
    settled = rollout(envs[reference], states0, passive)[0][-1]
    agreement_rows = []
    for where, state in (("air", states0), (f"ground (after {args.settle} passive steps)", settled)):
        for window in args.windows:
            window_actions = actions[:window]
            grads = {count: window_dR_du(envs[count], state, window_actions) for count in counts}
            for count in counts:
                result = agreement(grads[count], grads[reference])
                result["norm_median"] = float(grads[count].double().norm(dim=1).median())
                out["per_substeps"][count].setdefault("gradient_agreement", {}).setdefault(where, {})[str(window)] = result
                if count != reference:
                    agreement_rows.append(
                        [
                            count,
                            where,
                            window,
                            f"{result['cosine_median']:.4f}",
                            f"{result['cosine_min']:.3f}",
                            f"{result['relative_error_median']:.3g}",
                            f"{result['relative_error_max']:.3g}",
                            result["finite"],
                        ]
                    )
    print(f"\ndR/du of a window's summed reward, per env, against {reference} substeps (same states and actions):")
    print_table(
        ["substeps", "start", "steps", "cosine median", "cosine min", "rel. error median", "rel. error max", "finite"],
        agreement_rows,
    )

    # the tail of per-step |dR/du_t| over 32-step windows with resets (gradient_outliers.py's measure)
    tail_rows = []
    for count in counts:
        env = envs[count]
        env.reset(seed=args.seed)
        torch.manual_seed(args.seed)
        parts = [window_gradients(env, None, 32, 0.99, args.random_std) for _ in range(args.tail_windows)]
        norms = torch.cat([p["norms"] for p in parts], dim=1).numpy()
        finite = np.isfinite(norms)
        flat = norms[finite]
        quantiles = {str(q): float(np.quantile(flat, q)) for q in (0.5, 0.99, 0.999, 1.0)}
        per_window = [float(np.nanmax(p["norms"].numpy()) / np.nanmedian(p["norms"].numpy())) for p in parts]
        out["per_substeps"][count]["dR_du_tail"] = {
            "windows": args.tail_windows,
            "horizon": 32,
            "random_std": args.random_std,
            "quantiles": quantiles,
            "max_over_median_per_window": per_window,
            "non_finite": int((~finite).sum()),
            "samples": int(norms.size),
        }
        tail_rows.append(
            [count] + [f"{quantiles[q]:.3g}" for q in quantiles] + [f"{max(per_window):.3g}", int((~finite).sum())]
        )
    print(
        f"\nper-step |dR/du_t| over {args.tail_windows} windows of 32 steps x {n} envs "
        f"(random actions, std {args.random_std}):"
    )
    print_table(["substeps", "median", "q0.99", "q0.999", "max", "max / median per window (largest)", "non-finite"], tail_rows)
    return out


# ----------------------------------------------------------------------------------------------
# check
# ----------------------------------------------------------------------------------------------
def window_outputs(env, state0: torch.Tensor, actions: torch.Tensor) -> dict[str, torch.Tensor]:
    state0 = state0.clone().requires_grad_(True)
    window = actions.clone().requires_grad_(True)
    state, states, rewards = state0, [], []
    with torch.enable_grad():
        for t in range(actions.shape[0]):
            state, _, reward, _ = env.step_from(state, window[t])
            states.append(state)
            rewards.append(reward)
        total = torch.stack(rewards).sum()
        grad_u, grad_s = torch.autograd.grad(total, (window, state0))
    return {
        "states": torch.stack(states).detach(),
        "rewards": torch.stack(rewards).detach(),
        "dR_du": grad_u,
        "dR_ds0": grad_s,
    }


def check(args: argparse.Namespace) -> dict[str, Any]:
    states0 = start_states(args.num_envs, args.seed)
    generator = torch.Generator().manual_seed(args.seed)
    actions = torch.rand(args.horizon, args.num_envs, 21, generator=generator) * 2 - 1
    reference = window_outputs(make_env(parse_config("48"), args.num_envs, check_finite=False), states0, actions)
    rows, results = [], []
    for text in args.configs:
        outputs = window_outputs(make_env(parse_config(text), args.num_envs, check_finite=False), states0, actions)
        entry = {"config": text}
        for key, value in outputs.items():
            diff = (value - reference[key]).abs()
            entry[key] = {
                "max_abs_diff": float(diff.max()),
                "max_rel_diff": float(diff.max() / reference[key].abs().max()),
                "identical": bool(torch.equal(value, reference[key])),
            }
        results.append(entry)
        rows.append([text] + [f"{entry[k]['max_rel_diff']:.2e}{' (=)' if entry[k]['identical'] else ''}" for k in outputs])
    print(
        f"\nagainst 48 substeps (fused), {args.num_envs} envs, {args.horizon} steps; "
        "max |diff| / max |reference|, (=): bit-identical"
    )
    print_table(["configuration", "next states", "rewards", "dR/du", "dR/ds0"], rows)
    return {"num_envs": args.num_envs, "horizon": args.horizon, "results": results}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    for name in ("throughput", "substeps", "check"):
        sub = commands.add_parser(name)
        sub.add_argument("--num-envs", type=int, default=64)
        sub.add_argument("--seed", type=int, default=0)
        sub.add_argument("--threads", type=int, default=1, help="torch threads")
        sub.add_argument("--tag", default=None)
        if name in ("throughput", "check"):
            sub.add_argument("--configs", nargs="+", default=["48", "48:fuse=0", "32", "24", "48:mmi=4"])
            sub.add_argument("--horizon", type=int, default=8 if name == "throughput" else 4)
        if name == "throughput":
            sub.add_argument("--repeats", type=int, default=3, help="interleaved rounds (the best counts)")
        if name == "substeps":
            sub.add_argument(
                "--substeps", nargs="+", default=["48", "32", "24"], help="configurations, the first the reference"
            )
            sub.add_argument("--divergence-only", action="store_true", help="only the trajectories")
            sub.add_argument("--divergence-steps", type=int, nargs="+", default=[5, 15, 30, 60])
            sub.add_argument("--windows", type=int, nargs="+", default=[1, 4, 16], help="steps of the agreement windows")
            sub.add_argument("--settle", type=int, default=40, help="passive steps before the ground windows")
            sub.add_argument("--tail-windows", type=int, default=3)
            sub.add_argument("--random-std", type=float, default=1.0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    payload = {"command": args.command, "args": vars(args), "machine": machine("cpu")}
    payload.update({"throughput": throughput, "substeps": substeps, "check": check}[args.command](args))
    name = f"humanoid_{args.command}" + (f"_{args.tag}" if args.tag else "")
    print(f"\nwrote {write_json(name, payload)}")


if __name__ == "__main__":
    main()
