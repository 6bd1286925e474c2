"""Kernels of ``WarpPendulum-v0``: Gymnasium ``Pendulum-v1`` written in Warp.

State columns: ``[theta, theta_dot]`` (theta = 0 upright). Observation: ``[cos theta, sin theta, theta_dot]``.
"""

from typing import Any

import warp as wp

from warp_envs.kernels.common import angle_normalize, clip_action


@wp.func
def write_observation(obs: wp.array2d(dtype=Any), i: int, theta: Any, theta_dot: Any):
    obs[i, 0] = wp.cos(theta)
    obs[i, 1] = wp.sin(theta)
    obs[i, 2] = theta_dot


@wp.kernel
def pendulum_step(
    state: wp.array2d(dtype=Any),
    action: wp.array2d(dtype=Any),
    gravity: Any,
    mass: Any,
    length: Any,
    dt: Any,
    max_speed: Any,
    max_torque: Any,
    next_state: wp.array2d(dtype=Any),
    obs: wp.array2d(dtype=Any),
    reward: wp.array(dtype=Any),
):
    i = wp.tid()
    theta = state[i, 0]
    theta_dot = state[i, 1]
    # clip_action is the action space's clip, which the base class leaves to the kernel. The wp.clamp after it
    # changes no value: it is the kernel's own clip from before, kept so that the gradient stays what it was
    # (0 at exactly +max_torque, where wp.clamp's derivative is 0).
    torque = wp.clamp(clip_action(action[i, 0], -max_torque, max_torque), -max_torque, max_torque)
    # The cost is that of the state before the step, as in Gymnasium.
    cost = angle_normalize(theta) * angle_normalize(theta) + type(theta)(0.1) * theta_dot * theta_dot
    cost = cost + type(theta)(0.001) * torque * torque
    three = type(theta)(3.0)
    angular_acc = three * gravity / (type(theta)(2.0) * length) * wp.sin(theta) + three / (mass * length * length) * torque
    new_theta_dot = wp.clamp(theta_dot + angular_acc * dt, -max_speed, max_speed)
    new_theta = theta + new_theta_dot * dt
    next_state[i, 0] = new_theta
    next_state[i, 1] = new_theta_dot
    write_observation(obs, i, new_theta, new_theta_dot)
    reward[i] = -cost


@wp.kernel
def pendulum_observe(state: wp.array2d(dtype=Any), obs: wp.array2d(dtype=Any)):
    i = wp.tid()
    write_observation(obs, i, state[i, 0], state[i, 1])
