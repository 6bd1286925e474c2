"""The refactor's check: seeded runs of this tree give the weights of the commit before the package took its
sub-packages' layout, bit for bit on one machine (RPO with dR/du divided by its RMS, SHAC and SAPO on Pendulum and
Hopper; :mod:`benchmarks.seeded_fingerprints`)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the last commit before sb3_rpo/rpo|shac|sapo|gippo|common (the layout of issue "one shape a maintainer can read")
REFERENCE = "0f4bcab"


@pytest.mark.slow
def test_seeded_runs_give_the_weights_of_the_commit_before_the_layout() -> None:
    known = subprocess.run(["git", "-C", str(ROOT), "cat-file", "-e", f"{REFERENCE}^{{commit}}"], capture_output=True)
    if known.returncode != 0:
        pytest.skip(f"{REFERENCE} is not in this clone (a shallow one?)")
    sys.path.insert(0, str(ROOT))
    from benchmarks.seeded_fingerprints import at_commit

    command = [sys.executable, "-m", "benchmarks.seeded_fingerprints", "--json"]
    environment = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{ROOT / 'envs'}", "OMP_NUM_THREADS": "1"}
    mine = json.loads(
        subprocess.run(command, cwd=ROOT, env=environment, capture_output=True, text=True, check=True).stdout.splitlines()[-1]
    )
    theirs = at_commit(REFERENCE)
    assert mine.keys() == theirs.keys() and len(mine) == 6
    assert mine == theirs
