"""The report's figures: ``study_<figure>_curves.png`` (IQM curves), ``_final.png`` (aggregate intervals),
``_profile.png`` (performance profile) and, for the stability figure, ``_diagnostics.png`` (per-update statistics)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.study.protocol import CONFIDENCE, DIAGNOSTICS, KL_LIMIT, PROFILE_TAUS, RHO_LIMIT, EnvProtocol
from benchmarks.study.runs import read_progress
from benchmarks.study.stats import rliable


def plot(
    figure_name: str,
    out: Path,
    envs: list[str],
    names: list[str],
    specs: dict[str, EnvProtocol],
    by: dict,
    curves: dict[str, Any],
    aggregate: dict[str, Any],
    profiles: dict[str, Any] | None,
    diagnostics: bool,
) -> list[Path]:
    """Every figure of a report, each variant in the same colour throughout; returns the files written."""
    rliable()  # matplotlib's Agg backend, before seaborn imports pyplot
    import seaborn as sns

    colors = dict(zip(names, sns.color_palette("colorblind", n_colors=len(names)), strict=True))
    written = [plot_curves(figure_name, out, envs, names, specs, curves, colors)]
    if aggregate:
        written.append(plot_final(figure_name, out, aggregate, colors))
    if profiles:
        written.append(plot_profile(figure_name, out, profiles, colors))
    if diagnostics:
        written.append(plot_diagnostics(figure_name, out, envs, names, by, colors))
    return written


def plot_curves(
    figure_name: str,
    out: Path,
    envs: list[str],
    names: list[str],
    specs: dict[str, EnvProtocol],
    curves: dict[str, Any],
    colors: dict,
) -> Path:
    """IQM of the return against env steps per env, and of the normalised return over the envs against the budget."""
    _, _, plot_utils = rliable()
    import matplotlib.pyplot as plt

    panels = [env for env in envs if curves["per_env"][env]["by_variant"]]
    extra = 1 if curves["normalised"] else 0
    fig, axes = plt.subplots(1, len(panels) + extra, figsize=(4.6 * (len(panels) + extra), 3.8), squeeze=False)
    for ax, env in zip(axes[0], panels, strict=False):
        data = curves["per_env"][env]
        shown = list(data["by_variant"])
        plot_utils.plot_sample_efficiency_curve(
            np.array(data["steps"]), {n: np.array(data["by_variant"][n]["iqm"]) for n in shown},
            {n: np.array(data["by_variant"][n]["ci"]) for n in shown}, algorithms=shown, colors=colors, ax=ax,
            xlabel="env steps", ylabel="evaluation return (IQM)", labelsize="medium", ticklabelsize="small", marker=".",
        )  # fmt: skip
        ax.set_title(env, fontsize="medium")
        random_return = specs[env].random_return
        if random_return is not None:
            # an untrained policy's first evaluations can be far below a random one's (CartPole: -400k, random -4.9k):
            # the axis starts a little below the random return, so that the learning is visible
            top = max(float(np.nanmax(data["by_variant"][n]["ci"])) for n in shown)
            bottom = random_return - 0.15 * abs(top - random_return)
            ax.set_ylim(bottom, top + 0.05 * abs(top - random_return))
    if extra:
        data = curves["normalised"]
        shown = list(data["by_variant"])
        plot_utils.plot_sample_efficiency_curve(
            np.array(data["budget_shares"]), {n: np.array(data["by_variant"][n]["iqm"]) for n in shown},
            {n: np.array(data["by_variant"][n]["ci"]) for n in shown}, algorithms=shown, colors=colors, ax=axes[0][-1],
            xlabel="share of the env-step budget", ylabel="normalised return (IQM)", labelsize="medium",
            ticklabelsize="small", marker=".",
        )  # fmt: skip
        axes[0][-1].set_ylim(-0.15, 1.05)  # 0 is the random policy: below it, as for the envs, is cut
        axes[0][-1].set_title("over " + ", ".join(env.removeprefix("Warp").removesuffix("-v0") for env in data["envs"]))
    handles = [plt.Line2D([], [], color=colors[n], linewidth=2) for n in names]
    fig.legend(handles, names, loc="upper center", bbox_to_anchor=(0.5, 0.94), ncol=min(len(names), 9), frameon=False)
    fig.suptitle(f"{figure_name}: IQM over seeds with {CONFIDENCE:.0%} stratified-bootstrap intervals", y=0.99, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.88))
    return _save(fig, out / f"study_{figure_name}_curves.png")


def plot_final(figure_name: str, out: Path, aggregate: dict[str, Any], colors: dict) -> Path:
    """The aggregate's IQM, median and mean of the normalised final return, with their intervals."""
    _, _, plot_utils = rliable()
    shown = list(aggregate)
    points = {n: np.array([aggregate[n]["iqm"], aggregate[n]["median"], aggregate[n]["mean"]]) for n in shown}
    cis = {n: np.array([aggregate[n]["iqm_ci"], aggregate[n]["median_ci"], aggregate[n]["mean_ci"]]).T for n in shown}
    fig, _ = plot_utils.plot_interval_estimates(
        points, cis, metric_names=["IQM", "median", "mean"], algorithms=shown, colors=colors,
        xlabel="normalised final return", subfigure_width=3.4, row_height=0.45, xlabel_y_coordinate=-0.25,
    )  # fmt: skip
    return _save(fig, out / f"study_{figure_name}_final.png")


def plot_profile(figure_name: str, out: Path, profiles: dict[str, Any], colors: dict) -> Path:
    """The performance profile: the share of runs above each normalised final return, with its bands."""
    _, _, plot_utils = rliable()
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    shown = list(profiles)
    plot_utils.plot_performance_profiles(
        {n: np.array(profiles[n]["profile"]) for n in shown}, PROFILE_TAUS,
        performance_profile_cis={n: np.array(profiles[n]["ci"]) for n in shown}, colors=colors, ax=ax,
        xlabel=r"normalised final return $\tau$", ylabel=r"share of runs above $\tau$", labelsize="medium",
        ticklabelsize="small", legend=True, legendsize="small",
    )  # fmt: skip
    fig.tight_layout()
    return _save(fig, out / f"study_{figure_name}_profile.png")


def plot_diagnostics(figure_name: str, out: Path, envs: list[str], names: list[str], by: dict, colors: dict) -> Path:
    """Each :data:`DIAGNOSTICS` key against env steps: the median over seeds, with the band between their quartiles."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(envs), len(DIAGNOSTICS), figsize=(4 * len(DIAGNOSTICS), 3.2 * len(envs)), squeeze=False)
    for row, env in enumerate(envs):
        for column, (key, label) in enumerate(DIAGNOSTICS.items()):
            ax = axes[row][column]
            for name in names:
                series = [read_progress(r.folder) for r in by[(env, name)]]
                series = [s for s in series if key in s and "time/total_timesteps" in s]
                if not series:
                    continue
                steps = np.unique(np.concatenate([s["time/total_timesteps"] for s in series]))
                table = np.full((len(series), len(steps)), np.nan)
                for k, s in enumerate(series):
                    table[k, np.searchsorted(steps, s["time/total_timesteps"])] = s[key]
                has = np.isfinite(table).any(axis=0)
                steps, table = steps[has], table[:, has]
                median = np.nanmedian(table, axis=0)
                ax.plot(steps, median, color=colors[name], linewidth=1, label=name, marker="." if len(steps) < 30 else None)
                if len(series) > 1:
                    low, high = np.nanpercentile(table, [25, 75], axis=0)
                    ax.fill_between(steps, low, high, color=colors[name], alpha=0.2, linewidth=0)
            if key == "train/kl":
                ax.axhline(KL_LIMIT, color="k", linestyle=":", linewidth=0.8)
            if key == "train/rho_max":
                ax.axhline(RHO_LIMIT, color="k", linestyle=":", linewidth=0.8)
            if key != "train/effective_sample_fraction":
                ax.set_yscale("log")
            ax.set_title(f"{env}: {label}", fontsize="small")
            ax.set_xlabel("env steps", fontsize="small")
            ax.grid(alpha=0.3)
            ax.tick_params(which="both", labelsize="x-small")
    axes[0][0].legend(fontsize="x-small")
    fig.suptitle(f"{figure_name}: per update, median over seeds and their quartiles (dotted: the blow-up limits)", fontsize=9)
    fig.tight_layout()
    return _save(fig, out / f"study_{figure_name}_diagnostics.png")


def _save(fig: Any, path: Path) -> Path:
    """Write ``fig`` to ``path`` and close it."""
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
