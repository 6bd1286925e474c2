"""Kernels of ``WarpAcrobotSwingUp-v0``: Gymnasium ``Acrobot-v1``'s "book" dynamics in Warp, with a continuous torque.

State columns: ``[theta1, theta2, dtheta1, dtheta2]`` (theta1 = 0 hanging down, theta2 relative to link 1).
Observation: ``[cos theta1, sin theta1, cos theta2, sin theta2, dtheta1, dtheta2]``.
"""

from typing import Any

import warp as wp

from warp_envs.kernels.common import clip_action


@wp.func
def acrobot_wrap(x: Any):
    """Gymnasium's ``wrap(x, -pi, pi)``: subtract (add) 2 pi until ``x <= pi`` (``x >= -pi``); derivative 1.

    Unlike :func:`~warp_envs.kernels.common.angle_normalize` ([-pi, pi)), ``pi`` itself stays ``pi``, and a value
    above ``pi`` lands in ``(-pi, pi]``, as with Gymnasium's loop.
    """
    pi = type(x)(3.141592653589793)
    two_pi = type(x)(6.283185307179586)
    zero = type(x)(0.0)
    # The number of loop turns, in closed form: a Warp loop that reassigns x would not be differentiable.
    turns_down = wp.max(wp.ceil((x - pi) / two_pi), zero)
    turns_up = wp.max(wp.ceil((-pi - x) / two_pi), zero)
    return x - two_pi * turns_down + two_pi * turns_up


@wp.func
def acrobot_dsdt(
    theta1: Any,
    theta2: Any,
    dtheta1: Any,
    dtheta2: Any,
    torque: Any,
    m1: Any,
    m2: Any,
    l1: Any,
    lc1: Any,
    lc2: Any,
    inertia: Any,
    gravity: Any,
):
    """``AcrobotEnv._dsdt`` with ``book_or_nips = "book"``, term for term and in its order (both links share ``inertia``)."""
    two = type(theta1)(2.0)
    half_pi = type(theta1)(3.141592653589793) / two
    d1 = m1 * (lc1 * lc1) + m2 * (l1 * l1 + lc2 * lc2 + two * l1 * lc2 * wp.cos(theta2)) + inertia + inertia
    d2 = m2 * (lc2 * lc2 + l1 * lc2 * wp.cos(theta2)) + inertia
    phi2 = m2 * lc2 * gravity * wp.cos(theta1 + theta2 - half_pi)
    phi1 = (
        -m2 * l1 * lc2 * (dtheta2 * dtheta2) * wp.sin(theta2)
        - two * m2 * l1 * lc2 * dtheta2 * dtheta1 * wp.sin(theta2)
        + (m1 * lc1 + m2 * l1) * gravity * wp.cos(theta1 - half_pi)
        + phi2
    )
    ddtheta2 = (torque + d2 / d1 * phi1 - m2 * l1 * lc2 * (dtheta1 * dtheta1) * wp.sin(theta2) - phi2) / (
        m2 * (lc2 * lc2) + inertia - d2 * d2 / d1
    )
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    return dtheta1, dtheta2, ddtheta1, ddtheta2


@wp.func
def acrobot_write_observation(obs: wp.array2d(dtype=Any), i: int, theta1: Any, theta2: Any, dtheta1: Any, dtheta2: Any):
    obs[i, 0] = wp.cos(theta1)
    obs[i, 1] = wp.sin(theta1)
    obs[i, 2] = wp.cos(theta2)
    obs[i, 3] = wp.sin(theta2)
    obs[i, 4] = dtheta1
    obs[i, 5] = dtheta2


@wp.kernel
def acrobot_step(
    state: wp.array2d(dtype=Any),
    action: wp.array2d(dtype=Any),
    m1: Any,
    m2: Any,
    l1: Any,
    l2: Any,
    lc1: Any,
    lc2: Any,
    inertia: Any,
    gravity: Any,
    dt: Any,
    max_vel_1: Any,
    max_vel_2: Any,
    torque_cost: Any,
    max_torque: Any,
    next_state: wp.array2d(dtype=Any),
    obs: wp.array2d(dtype=Any),
    reward: wp.array(dtype=Any),
):
    i = wp.tid()
    s0 = state[i, 0]
    s1 = state[i, 1]
    s2 = state[i, 2]
    s3 = state[i, 3]
    # Clipped here rather than by the base class (one torch op and autograd node less per step); the torque is
    # held constant over dt, as in Gymnasium.
    torque = clip_action(action[i, 0], -max_torque, max_torque)
    two = type(dt)(2.0)
    # Gymnasium's rk4 over the single interval [0, dt].
    dt2 = dt / two
    a0, a1, a2, a3 = acrobot_dsdt(s0, s1, s2, s3, torque, m1, m2, l1, lc1, lc2, inertia, gravity)
    b0, b1, b2, b3 = acrobot_dsdt(
        s0 + dt2 * a0, s1 + dt2 * a1, s2 + dt2 * a2, s3 + dt2 * a3, torque, m1, m2, l1, lc1, lc2, inertia, gravity
    )
    c0, c1, c2, c3 = acrobot_dsdt(
        s0 + dt2 * b0, s1 + dt2 * b1, s2 + dt2 * b2, s3 + dt2 * b3, torque, m1, m2, l1, lc1, lc2, inertia, gravity
    )
    e0, e1, e2, e3 = acrobot_dsdt(
        s0 + dt * c0, s1 + dt * c1, s2 + dt * c2, s3 + dt * c3, torque, m1, m2, l1, lc1, lc2, inertia, gravity
    )
    sixth = dt / type(dt)(6.0)
    theta1 = acrobot_wrap(s0 + sixth * (a0 + two * b0 + two * c0 + e0))
    theta2 = acrobot_wrap(s1 + sixth * (a1 + two * b1 + two * c1 + e1))
    # Gymnasium's bound(): the clip's derivative is 0 where it is active, as the clipped dynamics say.
    dtheta1 = wp.clamp(s2 + sixth * (a2 + two * b2 + two * c2 + e2), -max_vel_1, max_vel_1)
    dtheta2 = wp.clamp(s3 + sixth * (a3 + two * b3 + two * c3 + e3), -max_vel_2, max_vel_2)
    next_state[i, 0] = theta1
    next_state[i, 1] = theta2
    next_state[i, 2] = dtheta1
    next_state[i, 3] = dtheta2
    acrobot_write_observation(obs, i, theta1, theta2, dtheta1, dtheta2)
    # Height of the tip above the pivot after the step (Acrobot-v1's termination test is "> 1"), minus a torque cost.
    height = -l1 * wp.cos(theta1) - l2 * wp.cos(theta1 + theta2)
    reward[i] = height - torque_cost * torque * torque


@wp.kernel
def acrobot_observe(state: wp.array2d(dtype=Any), obs: wp.array2d(dtype=Any)):
    i = wp.tid()
    acrobot_write_observation(obs, i, state[i, 0], state[i, 1], state[i, 2], state[i, 3])
