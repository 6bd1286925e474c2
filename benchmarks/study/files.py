"""Where the study keeps its runs, and the records it reads and writes beside them (curves, logs, sittings, JSON)."""

from __future__ import annotations

import json
import math
import subprocess
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks import common
from benchmarks.common import RESULTS

ROOT = Path(__file__).resolve().parents[2]
#: where ``run`` puts the runs (``--results``)
STUDY = RESULTS / "study"
HYPERPARAMS = ROOT / "hyperparams"


def figure_folder(results: Path, figure: str) -> Path:
    """The folder of one figure's runs under ``--results``."""
    return results / figure


def relative(text: str) -> str:
    """A path under the repository root as one would type it there; anything else as it is."""
    path = Path(text)
    return str(path.relative_to(ROOT)) if path.is_absolute() and path.is_relative_to(ROOT) else text


def read_curve(folder: Path) -> dict[str, Any] | None:
    """A run's ``curve.json``, or None where there is none (or it cannot be read: a run killed while writing it)."""
    try:
        return json.loads((folder / "curve.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None


def is_finished(saved: dict[str, Any] | None, budget: int) -> bool:
    """Whether a run's saved curve says it is finished and reaches ``budget`` env steps."""
    return bool(saved and saved.get("finished") and saved["curve"] and saved["curve"][-1][0] >= budget)


def log_error(log: Path) -> str | None:
    """The exception a run's last sitting ended with, from its log, loose or packed (None if it ended without one)."""
    try:
        lines = log.read_text(errors="replace").splitlines()
    except OSError:
        lines = packed_log(log)
        if lines is None:
            return None
    starts = [i for i, line in enumerate(lines) if line.startswith("# ")]
    last = lines[starts[-1] :] if starts else lines
    if not any(line.startswith("Traceback") for line in last):
        return None
    errors = [line for line in last if line and not line.startswith(" ") and ("Error" in line or "Exception" in line)]
    return errors[-1] if errors else "a traceback (see the log)"


def packed_log(log: Path) -> list[str] | None:
    """The lines of a run log that ``benchmarks.pack_progress`` moved into the archive (None if it is not there)."""
    try:
        key = log.resolve().relative_to(common.RESULTS.resolve()).as_posix()
    except ValueError:  # a run outside results/ (a smoke test's folder) has nothing packed
        return None
    text = common.packed_progress().get(key)
    return None if text is None else text.splitlines()


def now() -> str:
    """The time in UTC, to the second, as the sittings and the report record it."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def git_state() -> dict[str, Any]:
    """The checkout's commit and its modified files (empty where git is not there)."""

    def git(*arguments: str) -> str:
        return subprocess.run(["git", *arguments], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()

    try:
        return {"commit": git("rev-parse", "HEAD"), "modified_files": git("status", "--porcelain").splitlines()}
    except (OSError, subprocess.CalledProcessError):
        return {}


def versions() -> dict[str, str | None]:
    """The versions of the packages the numbers depend on (None: not installed)."""
    from importlib import metadata

    found: dict[str, str | None] = {}
    for package in ("sb3-rpo", "stable-baselines3", "torch", "warp-lang", "newton", "gymnasium", "numpy", "rliable", "arch"):
        try:
            found[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            found[package] = None
    return found


def sittings(root: Path) -> list[dict[str, Any]]:
    """The figure's ``sittings.jsonl``, one dict per sitting, without the machine (the report records its own)."""
    try:
        lines = (root / "sittings.jsonl").read_text().splitlines()
    except OSError:
        return []
    return [{k: v for k, v in json.loads(line).items() if k != "machine"} for line in lines if line.strip()]


def clean(value: Any) -> Any:
    """JSON without NaN/Infinity literals: numpy to Python, inf to "inf", NaN to null."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    if isinstance(value, (np.integer, np.bool_)):
        return value.item()
    if isinstance(value, (float, np.floating)):
        value = float(value)
        if math.isnan(value):
            return None
        return value if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, Path):
        return str(value)
    return value
