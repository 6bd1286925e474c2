"""Warp functions shared by several environments' kernels."""

from typing import Any

import warp as wp


@wp.func
def angle_normalize(x: Any):
    """Wrap an angle into [-pi, pi), as Gymnasium's ``angle_normalize``; its derivative is 1."""
    two_pi = type(x)(6.283185307179586)
    pi = type(x)(3.141592653589793)
    return x - two_pi * wp.floor((x + pi) / two_pi)


@wp.func
def clip_action(x: Any, low: Any, high: Any):
    """Clip an action into ``[low, high]`` as ``torch.clamp`` does, derivative included.

    The derivative is 1 on the closed interval, ends included, and 0 beyond it: the base class used to clip with
    ``torch.clamp`` before the kernels. ``wp.clamp`` differs at the upper end, where its derivative is 0.
    """
    return wp.where(x > high, high, wp.where(x < low, low, x))
