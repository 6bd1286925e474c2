"""benchmarks.pack_progress moves finished runs' per-update logs into one archive, and the readers find them there
(common.progress_texts): the same texts as the loose files, none of an unfinished run (it is still writing its log)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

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


def test_finished_runs_logs_are_packed_and_read_back_unfinished_ones_left_alone(modules, monkeypatch) -> None:
    common, pack_progress, results = modules
    done = _run(results, "a", True, {"progress.csv": "x,y\n1,2\n", "progress_to64.csv": "x,y\n0,1\n"})
    running = _run(results, "b", False, {"progress.csv": "x,y\n5,6\n"})
    expected = common.progress_texts(done)
    assert expected == ["x,y\n1,2\n", "x,y\n0,1\n"]
    monkeypatch.setattr(sys, "argv", ["pack_progress.py"])
    pack_progress.main()
    assert not list(done.glob("progress*.csv"))  # moved into the archive
    assert (running / "progress.csv").exists()  # still being written
    monkeypatch.setattr(common, "_packed", None)
    assert common.progress_texts(done) == expected
    assert common.progress_texts(running) == ["x,y\n5,6\n"]
    # packing again without changes writes the same bytes
    first = (results / "progress.tar.xz").read_bytes()
    monkeypatch.setattr(common, "_packed", None)
    pack_progress.main()
    assert (results / "progress.tar.xz").read_bytes() == first
