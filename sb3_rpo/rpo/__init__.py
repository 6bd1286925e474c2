from sb3_rpo.common.policies import RPOPolicy as MlpPolicy
from sb3_rpo.rpo.rpo import RPO, RPO_LEARNING_RATE

__all__ = ["RPO", "RPO_LEARNING_RATE", "MlpPolicy"]
