"""Kernels of ``WarpCartPoleSwingUp-v0``: Gymnasium ``CartPole-v1``'s dynamics in Warp, with a continuous force.

State columns: ``[x, x_dot, theta, theta_dot]`` (theta = 0 upright).
Observation: ``[x, x_dot, sin theta, cos theta, theta_dot]``.
"""

from typing import Any

import warp as wp

from warp_envs.kernels.common import angle_normalize, clip_action


@wp.func
def cartpole_write_observation(obs: wp.array2d(dtype=Any), i: int, x: Any, x_dot: Any, theta: Any, theta_dot: Any):
    obs[i, 0] = x
    obs[i, 1] = x_dot
    obs[i, 2] = wp.sin(theta)
    obs[i, 3] = wp.cos(theta)
    obs[i, 4] = theta_dot


@wp.kernel
def cartpole_step(
    state: wp.array2d(dtype=Any),
    action: wp.array2d(dtype=Any),
    gravity: Any,
    masspole: Any,
    total_mass: Any,
    length: Any,
    polemass_length: Any,
    max_action: Any,
    force_mag: Any,
    tau: Any,
    semi_implicit: int,
    angle_cost: Any,
    angular_velocity_cost: Any,
    position_cost: Any,
    velocity_cost: Any,
    next_state: wp.array2d(dtype=Any),
    obs: wp.array2d(dtype=Any),
    reward: wp.array(dtype=Any),
):
    i = wp.tid()
    x = state[i, 0]
    x_dot = state[i, 1]
    theta = state[i, 2]
    theta_dot = state[i, 3]
    # Clipped here rather than by the base class: one torch op and autograd node less per step.
    force = clip_action(action[i, 0], -max_action, max_action) * force_mag
    costheta = wp.cos(theta)
    sintheta = wp.sin(theta)
    # Gymnasium's expressions, term for term and in its order, so that float64 results agree to rounding.
    temp = (force + polemass_length * (theta_dot * theta_dot) * sintheta) / total_mass
    four_thirds = type(x)(4.0) / type(x)(3.0)
    thetaacc = (gravity * sintheta - costheta * temp) / (
        length * (four_thirds - masspole * (costheta * costheta) / total_mass)
    )
    xacc = temp - polemass_length * thetaacc * costheta / total_mass
    # Euler (CartPole-v1's default) updates positions with the old velocities; semi-implicit Euler with the new ones.
    new_x_dot = x_dot + tau * xacc
    new_theta_dot = theta_dot + tau * thetaacc
    new_x = x + tau * x_dot
    new_theta = theta + tau * theta_dot
    if semi_implicit != 0:
        new_x = x + tau * new_x_dot
        new_theta = theta + tau * new_theta_dot
    next_state[i, 0] = new_x
    next_state[i, 1] = new_x_dot
    next_state[i, 2] = new_theta
    next_state[i, 3] = new_theta_dot
    cartpole_write_observation(obs, i, new_x, new_x_dot, new_theta, new_theta_dot)
    # The cost is that of the state after the step: the one the action led to.
    angle = angle_normalize(new_theta)
    cost = angle_cost * angle * angle + angular_velocity_cost * new_theta_dot * new_theta_dot
    cost = cost + position_cost * new_x * new_x + velocity_cost * new_x_dot * new_x_dot
    reward[i] = -cost


@wp.kernel
def cartpole_observe(state: wp.array2d(dtype=Any), obs: wp.array2d(dtype=Any)):
    i = wp.tid()
    cartpole_write_observation(obs, i, state[i, 0], state[i, 1], state[i, 2], state[i, 3])
