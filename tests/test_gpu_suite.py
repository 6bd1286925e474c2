"""benchmarks.gpu_suite carries a study's runs across machines that last one call: stopped on one machine, packed,
unpacked on a fresh one, they go on from their checkpoints to the end. Two "machines" here are two empty folders on
the CPU, the figure a small part of the classic one (RPO on Pendulum, a quarter of its budget)."""

from __future__ import annotations

import importlib
import json
import signal
import subprocess
import sys
import tarfile
import time
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUN = Path("classic", "rpo", "WarpPendulum-v0", "rpo_seed0")
STUDY_ARGS = ["--envs", "WarpPendulum-v0", "--variants", "rpo", "--seeds", "0", "--jobs", "1", "--budget-scale", "0.25"]


def _call(work: Path, state_in: Path | None, state_out: Path) -> subprocess.Popen:
    command = [sys.executable, "-m", "benchmarks.gpu_suite", "--figure", "classic", "--work", str(work), "--state-out"]
    command += [str(state_out), "--limit-s", "600", "--grace-s", "60", *STUDY_ARGS]
    if state_in is not None:
        command += ["--state-in", str(state_in)]
    # from the repository root, where -m finds the benchmarks package
    return subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _benchmark(name: str) -> ModuleType:
    """``benchmarks.<name>``, imported from this checkout (a bare ``pytest`` puts ``tests/`` on ``sys.path``, not the root)."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    return importlib.import_module(f"benchmarks.{name}")


def _curve(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _members(archive: Path) -> set[str]:
    with tarfile.open(archive) as tar:
        return {member.name for member in tar.getmembers() if member.isfile()}


@pytest.mark.timeout(600)
def test_runs_stopped_on_one_machine_finish_on_another(tmp_path: Path) -> None:
    machine_a, machine_b = tmp_path / "a", tmp_path / "b"
    state_a, state_b = tmp_path / "out_a" / "state.tgz", tmp_path / "out_b" / "state.tgz"

    # machine A: stopped (as by the time limit's signal) once the run has checkpointed two evaluations past the first
    call = _call(machine_a, None, state_a)
    began = time.monotonic()
    while True:
        saved = _curve(machine_a / RUN / "curve.json")
        if saved is not None and len(saved["curve"]) >= 3:
            break
        assert call.poll() is None, f"the first call ended before it was stopped:\n{call.stdout.read()}"
        assert time.monotonic() - began < 300, "no checkpoint within 300 s"
        time.sleep(0.1)
    call.send_signal(signal.SIGINT)
    output_a, _ = call.communicate(timeout=120)
    assert call.returncode == 0, output_a
    assert "stopped at the time limit" in output_a
    packed = _members(state_a)
    assert {str(RUN / "curve.json"), str(RUN / "model.zip")} <= packed, packed
    with tarfile.open(state_a) as tar:
        stopped = json.load(tar.extractfile(str(RUN / "curve.json")))
    assert not stopped.get("finished")
    assert stopped["curve"][-1][0] < stopped["budget"]

    # machine B starts empty: with A's archive it resumes the run instead of starting it again, and finishes it
    call = _call(machine_b, state_a, state_b)
    output_b, _ = call.communicate(timeout=540)
    assert call.returncode == 0, output_b
    finished = _curve(machine_b / RUN / "curve.json")
    assert finished is not None and finished.get("finished"), output_b
    assert finished["curve"][-1][0] >= finished["budget"]
    # the resumed curve goes on from A's: A's evaluations kept as they were, none repeated
    assert finished["curve"][: len(stopped["curve"])] == stopped["curve"]
    steps = [point[0] for point in finished["curve"]]
    assert steps == sorted(set(steps))
    assert len(steps) > len(stopped["curve"])
    # its log, carried along, shows one sitting per machine
    log = (machine_b / RUN.parent / "rpo_seed0.log").read_text().splitlines()
    assert sum(line.startswith("# ") and "benchmarks.locomotion_learning" in line for line in log) == 2

    # a finished run travels without its model files
    packed = _members(state_b)
    assert str(RUN / "curve.json") in packed
    assert str(RUN / "model.zip") not in packed


def test_an_archive_over_its_limit_is_split_with_each_run_whole_and_unpacked_whole(tmp_path: Path) -> None:
    gpu_suite = _benchmark("gpu_suite")
    work, elsewhere = tmp_path / "work", tmp_path / "elsewhere"
    generator = __import__("numpy").random.default_rng(0)
    written = {}
    # one env's runs alone exceed the limit (as four 4096-env checkpoints of one robot do): 0.4 + 0.4 + 0.7 MB on EnvA
    sizes = {("rpo", "EnvA-v0"): 400_000, ("shac", "EnvA-v0"): 400_000, ("sapo", "EnvA-v0"): 700_000}
    sizes[("rpo", "EnvB-v0")] = 300_000
    for (algo, env_id), size in sizes.items():
        run = work / "fig" / algo / env_id / f"{algo}_seed0"
        run.mkdir(parents=True)
        (run / "curve.json").write_text(json.dumps({"finished": False, "budget": 10, "curve": [[0, 0.0, 0.0, 1.0]]}))
        (run / "model.zip").write_bytes(generator.bytes(size))  # incompressible
        (run.parent / f"{algo}_seed0.log").write_text("log\n")
        written.update({p.relative_to(work): p.read_bytes() for p in [*run.iterdir(), run.parent / f"{algo}_seed0.log"]})
    (work / "fig" / "sittings.jsonl").write_text("{}\n")
    written[Path("fig", "sittings.jsonl")] = b"{}\n"
    archive = tmp_path / "out" / "state.tgz"
    packed = gpu_suite.pack(work, "fig", archive, max_mb=1.0)
    parts = gpu_suite.archives_of(archive)
    assert not archive.exists() and packed["archives"] == len(parts) == 2  # 1.8 MB: two archives, largest run first
    assert [p.name for p in parts] == ["state_1.tgz", "state_2.tgz"]
    assert all(p.stat().st_size < 2**20 for p in parts)
    for part in parts:
        # a run's checkpoint, curve and log travel together
        names = _members(part)
        for algo, env_id in sizes:
            folder = f"fig/{algo}/{env_id}/{algo}_seed0"
            assert len({f"{folder}/model.zip" in names, f"{folder}/curve.json" in names, f"{folder}.log" in names}) == 1
        gpu_suite.unpack(part, elsewhere)
    assert {p.relative_to(elsewhere): p.read_bytes() for p in elsewhere.rglob("*") if p.is_file()} == written
    # a run over the limit alone is refused, naming its largest files
    (work / "fig" / "sapo" / "EnvA-v0" / "sapo_seed0" / "model.zip").write_bytes(generator.bytes(1_200_000))
    with pytest.raises(ValueError, match="sapo_seed0/model.zip"):
        gpu_suite.pack(work, "fig", archive, max_mb=1.0)
    # one archive again once it fits: the split ones of the earlier call are removed, not unpacked with it
    for algo, env_id in sizes:
        (work / "fig" / algo / env_id / f"{algo}_seed0" / "model.zip").unlink()
    assert gpu_suite.pack(work, "fig", archive, max_mb=1.0)["archives"] == 1
    assert gpu_suite.archives_of(archive) == [archive]
