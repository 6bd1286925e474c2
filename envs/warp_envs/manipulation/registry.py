"""Ids of the manipulation envs, for :mod:`warp_envs.registration`. Importing this module must not import Newton.

id -> (module, vector env class, numpy env class, time limit), as :data:`warp_envs.locomotion.registry.LOCOMOTION_ENVS`.
"""

MANIPULATION_ENVS: dict[str, tuple[str, str, str, int]] = {
    "WarpHandReorient-v0": ("warp_envs.manipulation.hand_reorient", "HandReorientVectorEnv", "HandReorientEnv", 600),
}
