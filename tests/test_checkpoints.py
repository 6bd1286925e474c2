"""The unfinished runs' checkpoints go to a branch of their own and come back from it (benchmarks.checkpoints)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.checkpoints import archives, restore, save  # noqa: E402


def _run(work: Path, name: str, finished: bool) -> Path:
    run = work / "fig" / "rpo" / "WarpAnt-v0" / name
    run.mkdir(parents=True)
    curve = [[0, 0.0, 1.0, 1.0], [64, 1.0, 2.0, 1.0]] + ([[128, 2.0, 3.0, 1.0]] if finished else [])
    (run / "curve.json").write_text(json.dumps({"finished": finished, "budget": 128, "curve": curve}))
    (run / "model.zip").write_bytes(name.encode() * 1000)
    (run / "progress.csv").write_text("time/total_timesteps\n64\n")
    return run


def test_a_save_keeps_the_unfinished_runs_alone_and_a_restore_brings_them_back(tmp_path, monkeypatch):
    for variable in ("GIT_AUTHOR_NAME", "GIT_COMMITTER_NAME", "GIT_AUTHOR_EMAIL", "GIT_COMMITTER_EMAIL"):
        monkeypatch.setenv(variable, "test@example.invalid" if "EMAIL" in variable else "test")  # a CI machine has none
    repo, work = tmp_path / "repo", tmp_path / "study"
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    going, done = _run(work, "rpo_seed0", finished=False), _run(work, "rpo_seed1", finished=True)
    model = (going / "model.zip").read_bytes()
    save(["fig"], work, repo, "checkpoints")
    assert archives(repo, "checkpoints") == ["fig.tgz"]
    for path in sorted(work.rglob("*"), reverse=True):
        path.unlink() if path.is_file() else path.rmdir()
    extracted = restore(work, repo, "checkpoints")
    assert extracted == {"fig.tgz": 2}  # the unfinished run's checkpoint and per-update log
    assert (going / "model.zip").read_bytes() == model and (going / "progress.csv").is_file()
    assert not (done / "model.zip").exists()
    # a second save replaces the first: the branch is one commit without a parent, whatever came before
    save(["fig"], work, repo, "checkpoints")
    count = subprocess.run(["git", "-C", str(repo), "rev-list", "--count", "checkpoints"], capture_output=True, text=True)
    assert count.stdout.strip() == "1"


def test_a_restore_without_the_branch_unpacks_nothing(tmp_path):
    repo = tmp_path / "repo"
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    assert archives(repo, "checkpoints") == [] and restore(tmp_path / "study", repo, "checkpoints") == {}
