"""benchmarks.pack_progress moves finished runs' per-update logs into one archive, and the readers find them there
(common.progress_texts): the columns they read, with the values of the loose files, none of an unfinished run (it is
still writing its log)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def modules(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    if str(ROOT) not in sys.path:  # a bare ``pytest`` puts ``tests/`` on ``sys.path``, not the root
        sys.path.insert(0, str(ROOT))
    from benchmarks import common, pack_progress

    results = tmp_path / "results"
    for module in (common, pack_progress):
        monkeypatch.setattr(module, "RESULTS", results)
        monkeypatch.setattr(module, "PROGRESS_ARCHIVE", results / "progress.tar.xz")
    monkeypatch.setattr(common, "_packed", None)
    return common, pack_progress, results


def _run(results: Path, name: str, finished: bool, logs: dict[str, str]) -> Path:
    run = results / "study" / "fig" / name / "WarpHopper-v0" / "rpo_seed0"
    run.mkdir(parents=True)
    (run / "curve.json").write_text(json.dumps({"finished": finished, "curve": []}))
    for file_name, text in logs.items():
        (run / file_name).write_text(text)
    return run


#: a per-update log as SB3 writes it: the archive keeps the columns its readers use, every row, every value as written
FULL = "time/total_timesteps,train/loss,train/kl,rollout/ep_rew_mean\n64,0.5,0.0125,-300\n128,0.25,,-250.5\n"
KEPT = "time/total_timesteps,train/kl\n64,0.0125\n128,\n"


def test_finished_runs_logs_are_packed_and_read_back_unfinished_ones_left_alone(modules, monkeypatch) -> None:
    common, pack_progress, results = modules
    done = _run(results, "a", True, {"progress.csv": FULL, "progress_to64.csv": "time/total_timesteps,x\n0,1\n"})
    running = _run(results, "b", False, {"progress.csv": FULL})
    assert common.progress_texts(done) == [FULL, "time/total_timesteps,x\n0,1\n"]
    monkeypatch.setattr(sys, "argv", ["pack_progress.py"])
    pack_progress.main()
    assert not list(done.glob("progress*.csv"))  # moved into the archive
    assert (running / "progress.csv").exists()  # still being written
    monkeypatch.setattr(common, "_packed", None)
    assert common.progress_texts(done) == [KEPT, "time/total_timesteps\n0\n"]
    assert common.progress_texts(running) == [FULL]
    # packing again without changes writes the same bytes
    first = (results / "progress.tar.xz").read_bytes()
    monkeypatch.setattr(common, "_packed", None)
    pack_progress.main()
    assert (results / "progress.tar.xz").read_bytes() == first


def test_archive_only_trims_the_archive_and_leaves_loose_logs_alone(modules, monkeypatch) -> None:
    common, pack_progress, results = modules
    pack_progress.write_archive({"study/fig/a/WarpHopper-v0/rpo_seed0/progress.csv": FULL}, results / "progress.tar.xz")
    loose = _run(results, "c", True, {"progress.csv": FULL})
    monkeypatch.setattr(sys, "argv", ["pack_progress.py", "--archive-only"])
    pack_progress.main()
    monkeypatch.setattr(common, "_packed", None)
    assert common.packed_progress() == {"study/fig/a/WarpHopper-v0/rpo_seed0/progress.csv": KEPT}
    assert (loose / "progress.csv").read_text() == FULL


def test_the_reports_read_the_same_numbers_from_a_packed_log(modules, monkeypatch) -> None:
    """Every column the study's report reads is kept, and its values come back as they were."""
    common, pack_progress, results = modules
    from benchmarks.study.protocol import DIAGNOSTICS
    from benchmarks.study.runs import read_progress

    assert set(DIAGNOSTICS) | {"time/total_timesteps", "train/skipped_nonfinite"} <= set(common.PACKED_COLUMNS)
    header = ["time/total_timesteps", "train/loss", *DIAGNOSTICS, "train/skipped_nonfinite", "train/excluded_envs"]
    rows = [[str(64 * (k + 1)), "0.5", "0.01", "1.5", "0.75", "3e-05", "0", "" if k else "2"] for k in range(3)]
    run = _run(results, "d", True, {"progress.csv": "\n".join(",".join(r) for r in [header, *rows]) + "\n"})
    before = read_progress(run)
    monkeypatch.setattr(sys, "argv", ["pack_progress.py"])
    pack_progress.main()
    monkeypatch.setattr(common, "_packed", None)
    after = read_progress(run)
    assert set(after) == set(before) - {"train/loss"}
    for key, values in after.items():
        assert np.array_equal(values, before[key], equal_nan=True), key


def test_finished_runs_logs_are_packed_whole_and_their_errors_still_read(modules, monkeypatch) -> None:
    """A run log (beside its folder) of a finished run goes into the archive as it is, of every figure (classic's
    too, whose per-update logs are not kept); the report's error column reads it from there."""
    common, pack_progress, results = modules
    from benchmarks.study.files import log_error

    log_text = "# sitting 1\nTraceback (most recent call last):\n  File x\nOutlierTrainingError: every env\n"
    done = results / "study" / "classic" / "rpo" / "WarpPendulum-v0" / "rpo_seed0"
    done.mkdir(parents=True)
    (done / "curve.json").write_text(json.dumps({"finished": True, "curve": []}))
    done.with_name("rpo_seed0.log").write_text(log_text)
    running = _run(results, "b", False, {})
    running.with_name("rpo_seed0.log").write_text("# sitting 1\n")
    monkeypatch.setattr(sys, "argv", ["pack_progress.py"])
    pack_progress.main()
    assert not done.with_name("rpo_seed0.log").exists() and running.with_name("rpo_seed0.log").exists()
    monkeypatch.setattr(common, "_packed", None)
    assert common.packed_progress()["study/classic/rpo/WarpPendulum-v0/rpo_seed0.log"] == log_text
    assert log_error(done.with_name("rpo_seed0.log")) == "OutlierTrainingError: every env"
    # rewriting the archive alone keeps the packed run logs
    monkeypatch.setattr(sys, "argv", ["pack_progress.py", "--archive-only"])
    monkeypatch.setattr(common, "_packed", None)
    pack_progress.main()
    monkeypatch.setattr(common, "_packed", None)
    assert log_error(done.with_name("rpo_seed0.log")) == "OutlierTrainingError: every env"


def test_move_takes_a_folder_and_its_packed_logs_and_refuses_a_taken_place(modules, monkeypatch) -> None:
    common, pack_progress, results = modules
    packed_run = _run(results, "a", True, {"progress.csv": FULL})
    monkeypatch.setattr(sys, "argv", ["pack_progress.py"])
    pack_progress.main()
    monkeypatch.setattr(common, "_packed", None)
    other = "study/fig/b/WarpHopper-v0/rpo_seed0/progress.csv"  # outside the moved folder: stays where it is
    pack_progress.write_archive({**common.packed_progress(), other: KEPT}, results / "progress.tar.xz")
    monkeypatch.setattr(common, "_packed", None)
    assert pack_progress.move("study/fig/a/WarpHopper-v0", "study/fig2/c/WarpHopper-v0") == 1
    moved = results / "study" / "fig2" / "c" / "WarpHopper-v0" / "rpo_seed0"
    assert not packed_run.exists() and (moved / "curve.json").is_file()
    assert common.progress_texts(moved) == [KEPT]
    monkeypatch.setattr(common, "_packed", None)  # read from the archive on disk, not the cache move updated
    assert common.packed_progress() == {"study/fig2/c/WarpHopper-v0/rpo_seed0/progress.csv": KEPT, other: KEPT}
    with pytest.raises(SystemExit, match="is taken"):
        pack_progress.move("study/fig2/c/WarpHopper-v0", "study/fig/b/WarpHopper-v0")
    with pytest.raises(SystemExit, match="nothing at"):
        pack_progress.move("study/fig/a/WarpHopper-v0", "study/fig3/a/WarpHopper-v0")
