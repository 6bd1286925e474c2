"""The unfinished runs' checkpoints go to a folder of their own and come back from it (benchmarks.checkpoints)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.checkpoints import archives, restore, save  # noqa: E402


def _run(work: Path, figure: str, name: str, finished: bool) -> Path:
    run = work / figure / "rpo" / "WarpAnt-v0" / name
    run.mkdir(parents=True)
    curve = [[0, 0.0, 1.0, 1.0], [64, 1.0, 2.0, 1.0]] + ([[128, 2.0, 3.0, 1.0]] if finished else [])
    (run / "curve.json").write_text(json.dumps({"finished": finished, "budget": 128, "curve": curve}))
    (run / "model.zip").write_bytes(name.encode() * 1000)
    (run / "progress.csv").write_text("time/total_timesteps\n64\n")
    return run


def _empty(work: Path) -> None:
    for path in sorted(work.rglob("*"), reverse=True):
        path.unlink() if path.is_file() else path.rmdir()


def test_a_save_keeps_the_unfinished_runs_alone_and_a_restore_brings_them_back(tmp_path):
    store, work = tmp_path / "checkpoints", tmp_path / "study"
    going, done = _run(work, "fig", "rpo_seed0", finished=False), _run(work, "fig", "rpo_seed1", finished=True)
    _run(work, "other", "rpo_seed0", finished=True)
    model = (going / "model.zip").read_bytes()
    save(["fig", "other"], work, store)
    assert [path.name for path in archives(store)] == ["fig.tgz"]  # a figure with nothing unfinished leaves no archive
    _empty(work)
    assert restore(work, store) == {"fig.tgz": 2}  # the unfinished run's checkpoint and per-update log
    assert (going / "model.zip").read_bytes() == model and (going / "progress.csv").is_file()
    assert not (done / "model.zip").exists()


def test_a_save_replaces_the_last_one_and_leaves_no_folder_when_every_run_finished(tmp_path):
    store, work = tmp_path / "checkpoints", tmp_path / "study"
    _run(work, "fig", "rpo_seed0", finished=False)
    save(["fig"], work, store)
    _empty(work)
    _run(work, "fig", "rpo_seed0", finished=True)
    save(["fig"], work, store)  # the run finished since: its old checkpoint must not come back
    assert archives(store) == [] and not store.exists()
    assert restore(work, store) == {}


def test_a_save_leaves_no_archive_of_an_earlier_save_of_other_figures(tmp_path):
    store, work = tmp_path / "checkpoints", tmp_path / "study"
    going = _run(work, "fig", "rpo_seed0", finished=False)
    _run(work, "other", "rpo_seed0", finished=False)
    save(["fig", "other"], work, store)
    _empty(work / "other")
    save(["fig"], work, store)  # the folder holds this save's archives alone
    assert [path.name for path in archives(store)] == ["fig.tgz"]
    _empty(work)
    assert restore(work, store) == {"fig.tgz": 2} and (going / "model.zip").is_file()
