"""WarpHandReorient-v0: the cost of a control step, and how far autograd's dR/du is from finite differences.

    python -m benchmarks.hand_reorient [--device cpu] [--num-envs 64] [--horizons 1 2 4 8]

Prints two tables and writes ``benchmarks/results/hand_reorient_<cpu|cuda>_<num_envs>.json``:

- milliseconds per control step at ``--num-envs`` hands under random actions: forward only (no tape), and forward plus
  backward (a 16-step window on the tape, then its backward pass), graphs captured (the default);
- the derivative with respect to the window's first action of ``return + w . final_state`` (``w`` fixed random
  weights on the joint positions, a tenth of that on the velocities: in the air the reward sees only the falling
  cube), autograd against central differences (eps 1e-3 in action units, float32: at 1e-2 the
  grip's kinks show already in one step), for windows of each horizon: in
  the air (the cube 50 cm above the hand) and with the cube held (resting in the palm under the fingers). The error is
  max |AD - FD| / max |FD|;
- on the CPU, the same for windows of 4, 8 and 16 steps from ``--starts`` held starts of their own (40 random steps
  each): the median cosine, a sturdier figure than one start's;
- on the CPU, for a few contact parameters (the shipped ones first), how far the first action's |dR/du| spreads over
  16 envs in a 16-step window under random actions: the friction coefficient decides whether it explodes.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import torch

import warp_envs  # noqa: F401  (registers the envs)
from benchmarks.common import machine, print_table, write_json
from warp_envs.manipulation.hand_reorient import HAND_JOINTS, HandReorientVectorEnv

DOFS = len(HAND_JOINTS)


def start_state(cube_height: float, settle: int) -> torch.Tensor:
    """The rest pose, the cube upright ``cube_height`` above the palm, its goal a half turn away; then ``settle``
    passive steps."""
    env = HandReorientVectorEnv(num_envs=1, stochastic_init=False, max_episode_steps=None, autoreset=False)
    env.reset(seed=0)
    state = env.get_state().clone()
    state[0, DOFS + 3 : DOFS + 7] = torch.tensor([0.0, 0.0, 0.0, 1.0])
    state[0, -4:] = torch.tensor([1.0, 0.0, 0.0, 0.0])
    state[0, DOFS + 2] += cube_height
    env.set_state(state)
    with torch.no_grad():
        for _ in range(settle):
            env.step(torch.zeros(1, env.act_dim))
    return env.get_state()[0].clone()


def held_start(seed: int) -> torch.Tensor:
    """A held start of its own: the seed's random start pose and cube orientation, its goal a half turn about x, then
    40 steps of random actions (+-0.3) with the cube in the palm."""
    env = HandReorientVectorEnv(num_envs=1, max_episode_steps=None, autoreset=False)
    env.reset(seed=seed)
    state = env.get_state().clone()
    state[0, -4:] = torch.tensor([1.0, 0.0, 0.0, 0.0])
    env.set_state(state)
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for _ in range(40):
            env.step(0.3 * (2 * torch.rand(1, env.act_dim, generator=generator) - 1))
    return env.get_state()[0].clone()


def gradient_error(state0: torch.Tensor, horizon: int, eps: float, **env_options: Any) -> dict[str, float]:
    """The first action's derivative of a ``horizon``-step window's return plus weighted final state, autograd against
    central differences (one batch)."""
    act_dim = len(HandReorientVectorEnv.actuated_dofs)
    num_envs = 2 * act_dim + 1
    env = HandReorientVectorEnv(
        num_envs=num_envs, max_episode_steps=None, autoreset=False, stochastic_init=False, **env_options
    )
    env.reset(seed=0)
    env.set_state(state0.expand(num_envs, -1).contiguous())
    actions = ((torch.rand(horizon, act_dim, generator=torch.Generator().manual_seed(1)) * 2 - 1) * 0.5).requires_grad_()
    offsets = torch.zeros(num_envs, act_dim)
    offsets[1::2] = eps * torch.eye(act_dim)
    offsets[2::2] = -eps * torch.eye(act_dim)
    total = torch.zeros(num_envs)
    for t in range(horizon):
        step_actions = actions[t].expand(num_envs, -1) + (offsets if t == 0 else 0.0)
        _, reward, terminated, _, _ = env.step(step_actions.contiguous())
        if bool(terminated.any()):
            raise RuntimeError("the window ended; choose another start")
        total = total + reward
    columns = env.coord_count + env.dof_count
    weights = torch.rand(columns, generator=torch.Generator().manual_seed(2))
    weights[env.coord_count :] *= 0.1
    total = total + env.get_state()[:, :columns] @ weights
    total[0].backward()
    values = total.detach().double()
    fd = (values[1::2] - values[2::2]) / (2 * eps)
    ad = actions.grad[0].double()
    error = float((ad - fd).abs().max() / fd.abs().max().clamp_min(1e-12))
    cosine = float((ad * fd).sum() / (ad.norm() * fd.norm()).clamp_min(1e-30))
    return {
        "horizon": horizon,
        "error": error,
        "cosine": cosine,
        "max_ad": float(ad.abs().max()),
        "max_fd": float(fd.abs().max()),
    }


def window_gradient_spread(contact: dict[str, float], num_envs: int = 16, horizon: int = 16) -> dict[str, float]:
    """The spread over envs of the first action's |dR/du| in a ``horizon``-step window under random actions (after 30
    random steps, the cubes in hand), for the contact parameters ``contact``: where gradients explode through the grip."""
    env = HandReorientVectorEnv(num_envs=num_envs, **contact)
    env.reset(seed=0)
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for _ in range(30):
            env.step(0.5 * (2 * torch.rand(num_envs, env.act_dim, generator=generator) - 1))
    env.start_gradient_window()
    actions = (0.5 * (2 * torch.rand(horizon, num_envs, env.act_dim, generator=generator) - 1)).requires_grad_()
    total = 0.0
    for t in range(horizon):
        _, reward, _, _, _ = env.step(actions[t])
        total = total + reward.sum()
    total.backward()
    per_env = actions.grad[0].abs().amax(dim=1)
    return {**contact, "median": float(per_env.median()), "p90": float(per_env.quantile(0.9)), "max": float(per_env.max())}


#: the shipped contact parameters first, then stiffer friction and stiffer contact
CONTACTS = [
    {"contact_ke": 1.0e3, "contact_kd": 5.0, "contact_kf": 5.0},
    {"contact_ke": 1.0e3, "contact_kd": 5.0, "contact_kf": 50.0},
    {"contact_ke": 2.0e3, "contact_kd": 10.0, "contact_kf": 5.0},
    {"contact_ke": 2.0e3, "contact_kd": 10.0, "contact_kf": 50.0},
    {"contact_ke": 5.0e2, "contact_kd": 5.0, "contact_kf": 2.0},
]


def step_milliseconds(num_envs: int, device: str, repeats: int = 3, **env_options: Any) -> dict[str, float]:
    """Median milliseconds per control step: forward only, and over a 16-step window on the tape, the forward steps and
    the backward pass together (what a training window costs per step)."""
    env = HandReorientVectorEnv(num_envs=num_envs, device=device, **env_options)
    env.reset(seed=0)
    generator = torch.Generator(device=device).manual_seed(0)

    def sync() -> None:
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    forward, recorded = [], []
    for _ in range(repeats + 1):
        sync()
        start = time.perf_counter()
        with torch.no_grad():
            for _ in range(16):
                env.step(torch.rand(num_envs, env.act_dim, generator=generator, device=device) * 2 - 1)
        sync()
        forward.append((time.perf_counter() - start) / 16 * 1e3)
        env.start_gradient_window()
        actions = (torch.rand(16, num_envs, env.act_dim, generator=generator, device=device) * 2 - 1).requires_grad_()
        sync()
        start = time.perf_counter()
        total = 0.0
        for t in range(16):
            _, reward, _, _, _ = env.step(actions[t])
            total = total + reward.sum()
        total.backward()
        sync()
        recorded.append((time.perf_counter() - start) / 16 * 1e3)
    # the first repeat compiles and captures: left out
    return {
        "forward_ms": float(torch.tensor(forward[1:]).median()),
        "forward_backward_ms": float(torch.tensor(recorded[1:]).median()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--num-envs", type=int, default=64)
    parser.add_argument("--horizons", type=int, nargs="+", default=[1, 2, 4, 8, 16])
    parser.add_argument("--eps", type=float, default=1e-3, help="finite-difference step, in action units")
    parser.add_argument("--starts", type=int, default=6, help="held starts of the median-cosine table (CPU)")
    args = parser.parse_args()
    torch.set_num_threads(1)

    speed = step_milliseconds(args.num_envs, args.device)
    print_table(
        ["envs", "forward ms / step", "forward + backward ms / step", "env-steps / s (fwd + bwd)"],
        [[args.num_envs, f"{speed['forward_ms']:.1f}", f"{speed['forward_backward_ms']:.1f}",
          f"{args.num_envs / speed['forward_backward_ms'] * 1e3:.0f}"]],
    )  # fmt: skip
    # 50 cm up, the cube is still above the hand after 16 steps of free fall (35 cm)
    cases = {"air": start_state(0.5, 0), "held": start_state(0.0, 30)}
    gradients = {name: [gradient_error(state, h, args.eps) for h in args.horizons] for name, state in cases.items()}
    rows = [
        [name, row["horizon"], f"{row['error']:.3g}", f"{row['cosine']:.4f}", f"{row['max_ad']:.3g}", f"{row['max_fd']:.3g}"]
        for name, table in gradients.items()
        for row in table
    ]
    print_table(["case", "horizon", "max |AD - FD| / max |FD|", "cosine", "max |AD|", "max |FD|"], rows)
    starts: dict[int, list[float]] = {}
    if args.device == "cpu":
        for seed in range(args.starts):
            state0 = held_start(seed)
            if abs(float(state0[DOFS + 2]) - HandReorientVectorEnv.cube_rest[2]) > 0.02:
                continue  # the cube left the palm during the random steps
            for horizon in (4, 8, 16):
                starts.setdefault(horizon, []).append(gradient_error(state0, horizon, args.eps)["cosine"])
        print_table(
            ["horizon", "held starts", "median cosine (AD, FD)", "lowest", "highest"],
            [[h, len(c), f"{np.median(c):.3f}", f"{min(c):.3f}", f"{max(c):.3f}"] for h, c in starts.items()],
        )
    spread = [window_gradient_spread(contact) for contact in CONTACTS] if args.device == "cpu" else []
    if spread:
        print_table(
            ["contact ke", "kd", "kf", "16-step window: median first-action |dR/du|", "p90", "max"],
            [[row["contact_ke"], row["contact_kd"], row["contact_kf"], f"{row['median']:.3g}", f"{row['p90']:.3g}",
              f"{row['max']:.3g}"] for row in spread],
        )  # fmt: skip
    path = write_json(
        f"hand_reorient_{args.device.split(':')[0]}_{args.num_envs}",
        {"machine": machine(args.device), "num_envs": args.num_envs, "eps": args.eps,
         "speed": speed,
         "gradients": gradients, "held_starts_cosine": starts,
         "gradient_spread": spread},
    )  # fmt: skip
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
