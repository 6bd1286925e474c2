"""A figure's runs as the report reads them: each run's curve, and the diagnostics of its per-update log."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import progress_texts
from benchmarks.locomotion_learning import final_return
from benchmarks.study.files import figure_folder, is_finished, log_error, read_curve
from benchmarks.study.protocol import DIAGNOSTICS, FIGURES, KL_LIMIT, RHO_LIMIT, Variant


@dataclass
class Run:
    """One run's curve (rows: env steps, training seconds, mean return, mean length) and what the report derives."""

    variant: str
    env_id: str
    seed: int
    folder: Path
    saved: dict[str, Any]
    curve: np.ndarray
    finished: bool
    error: str | None = None
    diagnostics: dict[str, Any] = field(default_factory=dict)

    @property
    def final(self) -> float:
        """The run's final return: the mean of its last evaluations (``locomotion_learning.final_return``)."""
        return final_return(self.curve)


def read_progress(folder: Path) -> dict[str, np.ndarray]:
    """SB3's per-update ``progress*.csv`` of a run (earlier sittings' files too), by column, in env-step order."""
    rows = []
    for text in progress_texts(folder):
        rows += list(csv.DictReader(io.StringIO(text)))
    columns: dict[str, np.ndarray] = {}
    if not rows:
        return columns
    keys = {key for row in rows for key in row}

    def number(text: str | None) -> float:
        try:
            return float(text) if text not in (None, "") else np.nan
        except ValueError:
            return np.nan

    for key in keys:
        columns[key] = np.array([number(row.get(key)) for row in rows])
    order = np.argsort(columns.get("time/total_timesteps", np.arange(len(rows))), kind="stable")
    return {key: value[order] for key, value in columns.items()}


def diagnose(progress: dict[str, np.ndarray]) -> dict[str, Any]:
    """Median, max and min over a run's updates of each :data:`DIAGNOSTICS` key; non-finite skips; blow-ups."""
    out: dict[str, Any] = {"updates": int(len(progress.get("time/total_timesteps", [])))}
    for key in DIAGNOSTICS:
        values = progress.get(key)
        finite = values[np.isfinite(values)] if values is not None else np.array([])
        out[key] = (
            {"median": float(np.median(finite)), "max": float(finite.max()), "min": float(finite.min()), "n": len(finite)}
            if finite.size
            else None
        )
    skipped = progress.get("train/skipped_nonfinite")
    out["skipped_nonfinite"] = int(np.nansum(skipped)) if skipped is not None else None
    excluded = progress.get("train/excluded_envs")
    out["excluded_envs"] = int(np.nansum(excluded)) if excluded is not None else None
    reasons = []
    if out["train/kl"] and out["train/kl"]["max"] > KL_LIMIT:
        reasons.append(f"KL {out['train/kl']['max']:.3g} > {KL_LIMIT:g}")
    if out["train/rho_max"] and out["train/rho_max"]["max"] > RHO_LIMIT:
        reasons.append(f"rho_max {out['train/rho_max']['max']:.3g} > {RHO_LIMIT:g}")
    if out["skipped_nonfinite"]:
        reasons.append(f"{out['skipped_nonfinite']} non-finite updates skipped")
    out["blow_up"] = reasons
    return out


def load_runs(
    figure_name: str, results: Path, envs: list[str], variants: list[Variant], seeds: Sequence[int] | None
) -> list[Run]:
    """Every run of the figure found under ``results`` (sorted by env, variant, seed), of ``seeds`` or else of the
    figure's seeds of each env (a folder shared with another figure may hold more)."""
    root = figure_folder(results, figure_name)
    runs: list[Run] = []
    for env_id in envs:
        env_seeds = seeds if seeds is not None else FIGURES[figure_name].envs.get(env_id)
        for variant in variants:
            for path in sorted((root / variant.name / env_id).glob(f"{variant.algo}_seed*/curve.json")):
                saved = read_curve(path.parent)
                if saved is None or not saved.get("curve"):
                    print(f"warning: cannot read {path}")
                    continue
                if env_seeds is not None and saved["seed"] not in env_seeds:
                    continue
                curve = np.asarray(saved["curve"], dtype=float)
                run = Run(variant.name, env_id, int(saved["seed"]), path.parent, saved, curve, False)
                run.finished = is_finished(saved, int(saved.get("budget", 0)))
                run.error = log_error(path.parent.with_name(path.parent.name + ".log"))
                run.diagnostics = diagnose(read_progress(path.parent))
                if run.error and "NonFinite" in run.error:
                    run.diagnostics["blow_up"].append("NonFiniteTrainingError")
                runs.append(run)
    runs.sort(key=lambda r: (envs.index(r.env_id), [v.name for v in variants].index(r.variant), r.seed))
    return runs
