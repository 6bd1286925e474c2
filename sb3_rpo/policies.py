"""Where :class:`~sb3_rpo.common.policies.RPOPolicy` lived before the package took its sub-packages' layout: a saved
model names its policy's class by module, so that the checkpoints written before still load."""

from sb3_rpo.common.policies import RPOPolicy

__all__ = ["RPOPolicy"]
