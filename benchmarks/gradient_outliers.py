"""Where dR/du gets huge on a robot: the distribution of per-step |dR/du| over BPTT windows, and what the outliers share.

    python -m benchmarks.gradient_outliers --env WarpHopper-v0 \
        --model benchmarks/results/locomotion/WarpHopper-v0/rpo_seed0/model.zip
    python -m benchmarks.gradient_outliers --env WarpAnt-v0 --device cuda:0 --num-envs 4096 --tag ant_gpu

Runs ``--windows`` windows of ``--horizon`` steps with the policy's stochastic actions (a saved RPO/SHAC model, or
Gaussian noise of std ``--random-std`` in the pre-tanh space without one), takes ``dR/du_t`` of the discounted window
return (rewards only: the part of RPO's dR/du that the simulation contributes; with ``--bootstrap``, closed by the
model's target critic at the window's end as in RPO's window return) and reports

- quantiles of the per-step norm ``|dR/du_t|``, and the largest over the median per window (what RPO's
  ``dR_du_outlier_ratio`` compares);
- the median norm by step index ``t`` (growing towards ``t = 0`` means growth through the dynamics over the horizon);
- for the top 0.1% of samples against all samples: the share with a termination (a fall) later in the same window,
  the share right after an episode start in the window, and the median number of steps to the window's end.

Writes ``benchmarks/results/gradient_outliers[_<tag>].json``.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
import torch

from benchmarks.common import machine, print_table, write_json
from sb3_rpo.common.utils import window_returns


def window_gradients(
    env, policy, horizon: int, gamma: float, random_std: float, bootstrap: bool = False
) -> dict[str, torch.Tensor]:
    """One window: per-step norms of dR/du, terminations, episode starts, all ``(horizon, num_envs)``.

    :param bootstrap: close the window return with the policy's target critic at the window's end (and at time-limit
        truncations), as RPO does; otherwise rewards only
    """
    env.start_gradient_window()
    obs = env.observe(env.get_state())
    actions_u, rewards, next_values, terminated_t, done_t = [], [], [], [], []
    with torch.enable_grad():
        for _ in range(horizon):
            if policy is None:
                mean = torch.zeros(env.num_envs, env.act_dim, device=env.device)
                std = torch.full_like(mean, random_std)
            else:
                mean, std = policy.distribution(policy.normalize(obs.detach()))
                mean, std = mean.detach(), std.detach()
            u = (mean + std * torch.randn_like(mean)).requires_grad_(True)
            obs, reward, terminated, truncated, info = env.step(torch.tanh(u))
            value = torch.zeros_like(reward)
            if bootstrap:
                value = policy.target_values(policy.normalize(info["final_obs"].to(torch.float32)))
            actions_u.append(u)
            rewards.append(reward)
            next_values.append(torch.where(terminated, torch.zeros_like(value), value))
            terminated_t.append(terminated)
            done_t.append(terminated | truncated)
        # RPO's own window return: the discount restarts at episode starts, segments closed by their bootstrap
        total = window_returns(torch.stack(rewards), torch.stack(next_values), torch.stack(done_t), gamma)
        dR_du = torch.autograd.grad(total.sum(), actions_u)
    env.start_gradient_window()
    norms = torch.stack(dR_du).double().norm(dim=-1)
    terminated = torch.stack(terminated_t)
    done = torch.stack(done_t)
    # a termination at step s >= t, before any other episode end in between: the gradient of step t flows into it
    fall_ahead = torch.zeros_like(terminated)
    pending = torch.zeros_like(terminated[0])
    for t in reversed(range(horizon)):
        pending = torch.where(done[t], terminated[t], pending)
        fall_ahead[t] = pending
    starts = torch.zeros_like(done)
    starts[1:] = done[:-1]
    return {"norms": norms.cpu(), "fall_ahead": fall_ahead.cpu(), "episode_start": starts.cpu()}


def analyse(env_id: str, model_path: str | None, num_envs: int, horizon: int, windows: int, device: str,
            random_std: float, seed: int, bootstrap: bool = False) -> dict[str, Any]:  # fmt: skip
    import warp_envs  # noqa: F401  (registers the envs)
    from sb3_rpo import RPO
    from warp_envs.vector_env import make_vector_env

    env = make_vector_env(env_id, num_envs, device=device, check_finite=False)
    env.reset(seed=seed)
    torch.manual_seed(seed)
    policy, gamma = None, 0.99
    if model_path:
        model = RPO.load(model_path, device=device)
        policy, gamma = model.policy, model.gamma
        policy.set_training_mode(False)
    if bootstrap and policy is None:
        raise ValueError("--bootstrap needs --model (its target critic closes the window)")
    parts = [window_gradients(env, policy, horizon, gamma, random_std, bootstrap) for _ in range(windows)]
    norms = torch.cat([p["norms"] for p in parts], dim=1).numpy()
    fall_ahead = torch.cat([p["fall_ahead"] for p in parts], dim=1).numpy()
    starts = torch.cat([p["episode_start"] for p in parts], dim=1).numpy()
    finite = np.isfinite(norms)
    flat = norms[finite]
    quantiles = {q: float(np.quantile(flat, q)) for q in (0.5, 0.9, 0.99, 0.999, 1.0)}
    per_window = [float(np.nanmax(p["norms"].numpy()) / np.nanmedian(p["norms"].numpy())) for p in parts]
    cutoff = quantiles[0.999]
    top = finite & (norms >= cutoff)
    steps_to_end = np.broadcast_to((horizon - np.arange(horizon))[:, None], norms.shape)
    shares = {
        "fall_ahead": (float(fall_ahead[finite].mean()), float(fall_ahead[top].mean())),
        "episode_start": (float(starts[finite].mean()), float(starts[top].mean())),
        "median_steps_to_window_end": (float(np.median(steps_to_end[finite])), float(np.median(steps_to_end[top]))),
    }
    by_step = [float(np.median(norms[t][finite[t]])) for t in range(horizon)]
    policy_name = model_path or f"random std {random_std}"
    closing = "target critic at the window's end" if bootstrap else "rewards only"
    print(f"\n{env_id}, {num_envs} envs x {windows} windows of {horizon} steps, policy {policy_name}, {closing}")
    print_table(["quantile", "|dR/du_t|"], [[f"{q:g}", f"{v:.3g}"] for q, v in quantiles.items()])
    rows = [
        [name, f"{shares['fall_ahead'][k]:.1%}", f"{shares['episode_start'][k]:.1%}"]
        + [f"{shares['median_steps_to_window_end'][k]:.0f}"]
        for k, name in enumerate(("all", "top 0.1%"))
    ]
    print_table(["samples", "fall later in window", "first step of an episode", "median steps to window end"], rows)
    print("median |dR/du_t| by t:", " ".join(f"{v:.3g}" for v in by_step))
    print(f"largest / median per window: median {np.median(per_window):.3g}, max {np.max(per_window):.3g}; "
          f"non-finite samples: {int((~finite).sum())}")  # fmt: skip
    return {
        "env": env_id,
        "model": model_path,
        "num_envs": num_envs,
        "horizon": horizon,
        "windows": windows,
        "bootstrap": bootstrap,
        "quantiles": quantiles,
        "max_over_median_per_window": per_window,
        "shares_all_vs_top": shares,
        "median_by_step": by_step,
        "non_finite": int((~finite).sum()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="WarpHopper-v0")
    parser.add_argument("--model", default=None, help="a saved RPO/SHAC model (zip); none: random actions")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--horizon", type=int, default=32)
    parser.add_argument("--windows", type=int, default=20)
    parser.add_argument("--random-std", type=float, default=0.5)
    parser.add_argument("--bootstrap", action="store_true", help="close windows with the model's target critic")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--tag", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    result = analyse(
        args.env,
        args.model,
        args.num_envs,
        args.horizon,
        args.windows,
        args.device,
        args.random_std,
        args.seed,
        args.bootstrap,
    )
    name = "gradient_outliers" + (f"_{args.tag}" if args.tag else "")
    print("wrote", write_json(name, {"machine": machine(args.device), **result}))


if __name__ == "__main__":
    main()
