from sb3_rpo.shac.shac import SHAC, SHAC_LEARNING_RATE

__all__ = ["SHAC", "SHAC_LEARNING_RATE"]
