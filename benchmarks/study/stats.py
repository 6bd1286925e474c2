"""The report's statistics: rliable's stratified-bootstrap intervals and IQM, curves on the evaluation grid, the steps
to a threshold, and the bootstrap of a ratio of medians."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks.locomotion_learning import steps_to_target
from benchmarks.study.protocol import BOOTSTRAP_SEED, CONFIDENCE


def rliable() -> tuple[Any, Any, Any]:
    """rliable's modules (imported only by ``report``; the benchmarks extra declares it, with pandas < 3 for its arch)."""
    import matplotlib

    matplotlib.use("Agg")
    from rliable import library, metrics, plot_utils

    return library, metrics, plot_utils


def intervals(
    scores: dict[str, np.ndarray | list[np.ndarray]], func: Callable[..., np.ndarray], reps: int
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's stratified-bootstrap point estimates and :data:`CONFIDENCE` intervals, reproducibly.

    rliable draws its resampling indices from NumPy's global generator (``np.random.choice``), so that is what is seeded.
    """
    library, _, _ = rliable()
    np.random.seed(BOOTSTRAP_SEED)
    return library.get_interval_estimates(scores, func, reps=reps, confidence_interval_size=CONFIDENCE)


def stack_tasks(columns: list[np.ndarray]) -> np.ndarray | None:
    """``(runs, tasks)`` from one score vector per task, cut to the smallest count (rliable's bootstrap needs a matrix)."""
    n = min((len(column) for column in columns), default=0)
    return np.stack([column[:n] for column in columns], axis=1) if n else None


def iqm_per_point(scores: np.ndarray) -> np.ndarray:
    """``rliable.metrics.aggregate_iqm`` of every ``[..., t]`` slice of ``(runs, tasks, points)`` scores at once.

    The same 25% trimmed mean as ``scipy.stats.trim_mean`` (``int(0.25 n)`` values cut from each end), without its
    per-call overhead, which made the curves' bootstrap take a minute.
    """
    flat = np.sort(scores.reshape(-1, scores.shape[-1]), axis=0)
    cut = int(0.25 * flat.shape[0])
    return flat[cut : flat.shape[0] - cut].mean(axis=0)


def iqm_curve(columns: list[np.ndarray], reps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IQM over runs and tasks at each grid point, with intervals; ``columns`` are ``(runs, points)`` per task, NaN where
    a run has not reached a point. Points with the same runs available are bootstrapped together."""
    _, metrics, _ = rliable()
    points = columns[0].shape[1]
    point, low, high = (np.full(points, np.nan) for _ in range(3))
    selections = []
    for t in range(points):
        valid = [np.nonzero(np.isfinite(column[:, t]))[0] for column in columns]
        n = min(len(v) for v in valid)
        selections.append(tuple(tuple(v[:n]) for v in valid))
    t = 0
    while t < points:
        end = t
        while end + 1 < points and selections[end + 1] == selections[t]:
            end += 1
        chosen = selections[t]
        if chosen[0]:
            span = slice(t, end + 1)
            array = np.stack([column[list(rows), span] for column, rows in zip(columns, chosen, strict=True)], axis=1)

            estimate, interval = intervals({"x": array}, iqm_per_point, reps)
            # the fast IQM must be rliable's, point by point
            expected = [metrics.aggregate_iqm(array[..., k]) for k in range(array.shape[-1])]
            if not np.allclose(estimate["x"], expected):
                raise RuntimeError("iqm_per_point differs from rliable.metrics.aggregate_iqm")
            point[span], low[span], high[span] = estimate["x"], interval["x"][0], interval["x"][1]
        t = end + 1
    return point, low, high


def score_distribution(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """The share of all runs and tasks above each tau: rliable's default profile (``score_distributions``), vectorised."""
    return (scores.reshape(-1, 1) > np.asarray(taus)[None, :]).mean(axis=0)


def curve_on_grid(curve: np.ndarray, grid: np.ndarray, tolerance: float) -> np.ndarray:
    """The curve's return at each grid step: its first evaluation at or after it, within ``tolerance`` steps (else NaN)."""
    values = np.full(len(grid), np.nan)
    for k, step in enumerate(grid):
        at = np.nonzero((curve[:, 0] >= step) & (curve[:, 0] < step + tolerance))[0]
        if at.size:
            values[k] = curve[at[0], 2]
    return values


def crossing(curve: np.ndarray, threshold: float, criterion: str) -> tuple[float, float] | None:
    """``(env steps, training seconds)`` at which a run reaches ``threshold`` by ``criterion`` (:data:`CRITERIA`)."""
    if criterion == "first":
        above = np.nonzero(curve[:, 2] >= threshold)[0]
        return (float(curve[above[0], 0]), float(curve[above[0], 1])) if above.size else None
    steps = steps_to_target(curve, threshold, "stays")
    if steps is None:
        return None
    row = int(np.nonzero(curve[:, 0] == steps)[0][0])
    return float(curve[row, 0]), float(curve[row, 1])


def median_never(values: list[float | None]) -> float:
    """Median where None ("never") counts as infinitely many (exact while fewer than half never got there)."""
    return float(np.median([np.inf if v is None else v for v in values])) if values else np.nan


def ratio_interval(numerator: list[float | None], denominator: list[float | None], reps: int) -> dict[str, Any]:
    """Ratio of the median steps of two methods with a percentile bootstrap interval, each method's runs resampled
    on their own. "Never" is infinite; a resample whose denominator median is infinite (or 0) has no ratio, and the
    share of those is returned. The quantiles do not interpolate, so an infinite bound reads "at least one side never"."""
    x = np.array([np.inf if v is None else v for v in numerator])
    y = np.array([np.inf if v is None else v for v in denominator])
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    mx = np.median(x[rng.integers(0, len(x), (reps, len(x)))], axis=1)
    my = np.median(y[rng.integers(0, len(y), (reps, len(y)))], axis=1)
    defined = np.isfinite(my) & (my > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratios = np.where(defined, mx / np.where(defined, my, 1.0), np.nan)
    estimate_x, estimate_y = np.median(x), np.median(y)
    point = estimate_x / estimate_y if np.isfinite(estimate_y) and estimate_y > 0 else np.nan
    alpha = (1 - CONFIDENCE) / 2
    kept = ratios[defined]
    # no interval for a ratio that is itself undefined: the resamples that define one would only say "if it were"
    usable = kept.size > 0 and not np.isnan(point)
    bounds = np.quantile(kept, [alpha, 1 - alpha], method="inverted_cdf") if usable else [np.nan, np.nan]
    return {"ratio": float(point), "ci": [float(b) for b in bounds], "undefined_share": float(1 - defined.mean())}
