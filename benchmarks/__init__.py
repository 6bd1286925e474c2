"""The benchmarks of sb3-rpo: speed, sample efficiency and the comparison study, each a module run from the repository
root as ``python -m benchmarks.<name>`` (``benchmarks/README.md`` lists them).

A package rather than a folder of scripts, so that the modules import each other by one name
(``from benchmarks.common import ...``) whichever of them is started, and the study can be a package of its own
(:mod:`benchmarks.study`). It is not installed with sb3-rpo (``pyproject.toml`` packages ``sb3_rpo`` and ``warp_envs``):
it runs from a checkout, where ``python -m`` puts the repository root on ``sys.path``.
"""
