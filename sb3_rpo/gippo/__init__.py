from sb3_rpo.gippo.gippo import GIPPO

__all__ = ["GIPPO"]
