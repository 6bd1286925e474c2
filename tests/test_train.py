"""``python -m sb3_rpo.train``: one process, and data-parallel under torchrun (2 CPU processes over gloo)."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch.distributed as dist

from sb3_rpo import RPO
from sb3_rpo.train import main

ROOT = Path(__file__).resolve().parents[1]


def progress(run: Path) -> list[dict[str, str]]:
    with open(run / "progress.csv") as handle:
        return list(csv.DictReader(handle))


def test_trains_from_the_yaml_entry_with_overrides(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["--algo", "rpo", "--env", "WarpPendulum-v0", "-n", "2048", "--hyperparams", "n_epochs=2", "kl_coef=0.5",
                 "--log-folder", str(tmp_path), "-v", "0"]) == 0  # fmt: skip
    run = tmp_path / "rpo" / "WarpPendulum-v0_0"
    model = RPO.load(run / "model.zip")
    assert (model.n_epochs, model.kl_coef, model.num_timesteps) == (2, 0.5, 2048)
    rows = progress(run)
    assert int(rows[-1]["time/total_timesteps"]) == 2048
    assert np.isfinite(float(rows[-1]["train/kl"]))
    assert "1 rank(s) x 8 envs on cpu" in capsys.readouterr().out


def test_a_bad_entry_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["--algo", "rpo", "--env", "NoSuchEnv-v0", "--log-folder", str(tmp_path)]) == 2
    assert "has no entry for NoSuchEnv-v0" in capsys.readouterr().err
    assert main(["--algo", "rpo", "--env", "WarpPendulum-v0", "--hyperparams", "n_epochs", "--log-folder", str(tmp_path)]) == 2
    assert "key=value" in capsys.readouterr().err


@pytest.mark.skipif(not dist.is_available() or not dist.is_gloo_available(), reason="needs torch.distributed")
def test_torchrun_trains_data_parallel_and_only_rank_0_writes(tmp_path: Path) -> None:
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
               "-m", "sb3_rpo.train", "--algo", "shac", "--env", "WarpPendulum-v0", "-n", "4096", "--save-freq", "2048",
               "--log-folder", str(tmp_path)]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    finished = subprocess.run(command, capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert finished.returncode == 0, finished.stdout[-3000:] + finished.stderr[-3000:]
    assert finished.stdout.count("2 rank(s) x") == 1  # rank 0 speaks for both
    run = tmp_path / "shac" / "WarpPendulum-v0_0"
    rows = progress(run)
    model = RPO.load(run / "model.zip")
    assert model.num_timesteps == 4096
    # the steps of both ranks, each iteration logged once
    per_iteration = 2 * model.n_envs * model.n_steps
    assert [int(row["time/total_timesteps"]) for row in rows] == list(range(per_iteration, 4097, per_iteration))
    assert sorted(path.name for path in (run / "checkpoints").iterdir()) == ["model_2048_steps.zip", "model_4096_steps.zip"]
    assert float(rows[-1]["rollout/ep_rew_mean"]) < 0
