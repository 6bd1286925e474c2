"""Kernels of the in-hand reorientation task (:mod:`warp_envs.manipulation.hand_reorient`).

The flat state row of an env is ``[hand joint_q (hand_dofs), cube position (3), cube quaternion xyzw (4),
hand joint_qd (hand_dofs), cube velocity (6), previous action (act_dim), goal quaternion xyzw (4)]``: Newton's
coordinates of the hand articulation then of the cube's free joint, their velocities, and the carried columns.
Quaternions are Warp's ``(x, y, z, w)``.
"""

import warp as wp

from warp_envs.kernels.locomotion import squared_action, write_reward

#: observation layout offsets past the hand's joints: cube position (3), quaternion (4), linear and angular velocity (6),
#: goal quaternion (4), rotation from the goal to the cube (4)
CUBE_OBS = 21


@wp.kernel
def write_joint_targets(
    action: wp.array2d(dtype=float),
    action_of_dof: wp.array(dtype=int),
    target_low: wp.array(dtype=float),
    target_high: wp.array(dtype=float),
    coord_count: int,
    joint_target: wp.array(dtype=float),
):
    """Joint position targets of the hand: ``low + (a + 1) / 2 (high - low)`` from the action that drives each dof.

    Gymnasium-Robotics' absolute position control (the actuator's control range, centred at 0 action); a dof driven
    by no action (``action_of_dof < 0``, the cube's coordinates) keeps a zero target, which no drive reads.
    """
    i, k = wp.tid()
    j = action_of_dof[k]
    value = wp.float32(0.0)
    if j >= 0:
        value = target_low[k] + 0.5 * (action[i, j] + 1.0) * (target_high[k] - target_low[k])
    joint_target[i * coord_count + k] = value


@wp.func
def rotation_angle(q: wp.quat):
    """The angle of the rotation ``q`` in ``[0, pi]``: ``2 atan2(|q.xyz|, |q.w|)`` (equal to Isaac Gym's
    ``2 asin(|q.xyz|)`` for a unit quaternion, with a finite gradient at the half turn); smoothed at 0."""
    v = wp.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + 1.0e-12)
    return 2.0 * wp.atan2(v, wp.abs(q[3]))


@wp.kernel
def hand_observe(
    state: wp.array2d(dtype=float),
    hand_dofs: int,
    coord_count: int,
    dof_count: int,
    act_dim: int,
    joint_low: wp.array(dtype=float),
    joint_high: wp.array(dtype=float),
    cube_rest: wp.vec3,
    joint_vel_scale: float,
    angular_vel_scale: float,
    obs: wp.array2d(dtype=float),
):
    """The observation (see :class:`~warp_envs.manipulation.hand_reorient.HandReorientVectorEnv`).

    ``[hand joints scaled to [-1, 1] (hand_dofs), joint_vel_scale * hand joint velocities (hand_dofs),
    cube position minus its rest position (3), cube quaternion (4), cube linear velocity (3),
    angular_vel_scale * cube angular velocity (3), goal quaternion (4), cube * conj(goal) (4), previous action]``
    """
    i = wp.tid()
    for k in range(hand_dofs):
        span = joint_high[k] - joint_low[k]
        obs[i, k] = 2.0 * (state[i, k] - joint_low[k]) / span - 1.0
        obs[i, hand_dofs + k] = joint_vel_scale * state[i, coord_count + k]
    base = 2 * hand_dofs
    for k in range(3):
        obs[i, base + k] = state[i, hand_dofs + k] - cube_rest[k]
    for k in range(4):
        obs[i, base + 3 + k] = state[i, hand_dofs + 3 + k]
    for k in range(3):
        obs[i, base + 7 + k] = state[i, coord_count + hand_dofs + k]
        obs[i, base + 10 + k] = angular_vel_scale * state[i, coord_count + hand_dofs + 3 + k]
    goal_column = coord_count + dof_count + act_dim
    for k in range(4):
        obs[i, base + 13 + k] = state[i, goal_column + k]
    cube = wp.quat(state[i, hand_dofs + 3], state[i, hand_dofs + 4], state[i, hand_dofs + 5], state[i, hand_dofs + 6])
    goal = wp.quat(state[i, goal_column], state[i, goal_column + 1], state[i, goal_column + 2], state[i, goal_column + 3])
    difference = cube * wp.quat_inverse(goal)
    for k in range(4):
        obs[i, base + 17 + k] = difference[k]
    for j in range(act_dim):
        obs[i, base + CUBE_OBS + j] = state[i, coord_count + dof_count + j]


@wp.kernel
def hand_reorient_reward(
    obs: wp.array2d(dtype=float),
    action: wp.array2d(dtype=float),
    bad: wp.array(dtype=int),
    hand_dofs: int,
    act_dim: int,
    distance_weight: float,
    rotation_eps: float,
    success_tolerance: float,
    success_bonus: float,
    action_penalty: float,
    drop_height: float,
    reward: wp.array(dtype=float),
    terminated: wp.array(dtype=wp.bool),
):
    """Isaac Gym's hand reorientation reward, from the observation and the action.

    ``-distance_weight |p - p_rest| + 1 / (angle + rotation_eps) - action_penalty |a|^2``, plus ``success_bonus`` when
    ``angle <= success_tolerance`` (the episode then ends); ``angle`` is the rotation angle of ``cube * conj(goal)``.
    The episode also ends when the cube drops ``drop_height`` below its rest position. A blown-up env gets 0.
    """
    i = wp.tid()
    base = 2 * hand_dofs
    offset = wp.vec3(obs[i, base], obs[i, base + 1], obs[i, base + 2])
    difference = wp.quat(obs[i, base + 17], obs[i, base + 18], obs[i, base + 19], obs[i, base + 20])
    angle = rotation_angle(difference)
    effort = squared_action(action, i, act_dim)
    value = (
        -distance_weight * wp.sqrt(wp.dot(offset, offset) + 1.0e-12) + 1.0 / (angle + rotation_eps) - action_penalty * effort
    )
    success = angle <= success_tolerance
    if success:
        value += success_bonus
    write_reward(reward, terminated, i, value, success or offset[2] < -drop_height, bad[i])
