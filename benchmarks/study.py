"""The comparison study: RPO against SHAC, SAPO and PPO, its stability and its ablations, one command per figure.

    python -m benchmarks.study run classic [--seeds 0 1 ...] [--jobs 2] [--dry-run]   # train what is not finished
    python -m benchmarks.study report classic                                           # tables, JSON, plots
    python -m benchmarks.study run stability && python -m benchmarks.study report stability
    python -m benchmarks.study run ablation && python -m benchmarks.study report ablation
    python -m benchmarks.study random classic          # random-policy returns under the evaluation protocol

Figures (:data:`FIGURES`; a figure is a set of envs, each with its default seeds, and of variants, each an algorithm
with its ``hyperparams/<algo>.yml`` entry and optional ``--set`` overrides):

- ``classic``: RPO, SHAC, SAPO and PPO with their shipped entries on ``WarpPendulum-v0``, ``WarpCartPoleSwingUp-v0`` and
  ``WarpAcrobotSwingUp-v0``, seeds 0-9. The report: final return per env and method (IQM with a 95% stratified-bootstrap
  interval, median, mean), the min-max normalised aggregate over the envs (IQM, median and mean with intervals, the
  performance profile, the IQM curve against env steps), the env steps and the training seconds to each env's
  threshold by two criteria, and the ratios SHAC/RPO, SAPO/RPO and PPO/RPO of the median steps ("RPO needs X times
  fewer env steps than ...") with bootstrap intervals.
- ``stability``: on ``WarpCartPoleSwingUp-v0`` (seeds 0-9) and ``WarpHopper-v0`` (seeds 0-4), the shipped RPO against
  ``shac_reuse`` (SHAC's gradient reused for 5 epochs with neither the KL penalty nor the ratio clip), ``rpo_rms``
  (dR/du divided by its RMS per window) and ``rpo_adaptive_kl`` (PPO's adaptive KL coefficient, target 0.05).
  Besides the above: per update (SB3's ``progress.csv``) ``train/kl``, ``train/rho_max``,
  ``train/effective_sample_fraction`` and ``train/grad_norm_dR_du``, their median and maximum (for the share in clip:
  minimum) over a run's updates and a plot of each against env steps, and whether any run blows up (:data:`KL_LIMIT`,
  :data:`RHO_LIMIT`, a skipped non-finite update or a ``NonFiniteTrainingError``).
- ``ablation``: RPO's parts on ``WarpCartPoleSwingUp-v0`` (seeds 0-9) and ``WarpHopper-v0`` (seeds 0-2): no KL penalty,
  no clip, K = 1, 3, 10 epochs, a narrow clip (0.2 both ways), no entropy bonus, a tuned entropy temperature. The
  report is the classic one, every variant against the shipped RPO; the diagnostics go to the JSON.

Protocol (:data:`ENVS`): every method of an env gets the same env-step budget, rounded up to a multiple of every
variant's rollout (n_envs x n_steps) so that they all stop at the same step, and the same evaluation cadence (the
divisor of the budget closest to budget / :data:`EVALUATIONS` that is a multiple of :data:`EVAL_GRAIN`, or the env's
fixed ``eval_every``), so the curves of an env share one grid of evaluation steps. Each evaluation is
``locomotion_learning.py``'s: the deterministic policy plays ``eval_episodes`` full episodes from start states fixed
per seed (the same for every method). A run's final return is the mean of its last 3 evaluations.

``run`` starts ``benchmarks/locomotion_learning.py`` (resumable: a partial run goes on from its checkpoint, a finished
one is skipped) ``--jobs`` at a time with one torch thread each, into
``benchmarks/results/study/<figure>/<variant>/<env>/<algo>_seed<seed>/`` (``curve.json``, ``progress.csv``, the model),
its log beside that folder (``<algo>_seed<seed>.log``), and appends each sitting to ``<figure>/sittings.jsonl``.
``report`` reads every curve of the figure, finished or not (it says how many are not), prints Markdown tables and
writes ``benchmarks/results/study_<figure>.json`` (the machine, the versions, every run's settings and curve, the
criteria, the numbers of every table) and ``study_<figure>_*.png``. For a smoke test, ``--budget-scale 0.02`` shrinks
every budget and cadence; such runs must go to their own ``--results`` folder (and ``report --out`` elsewhere).
Changing a budget in :data:`ENVS` after runs have started resumes them with their linear schedules stretched over the
new total: start such runs afresh (delete their folders).
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from benchmarks.common import RESULTS, machine, print_table, progress_texts, zoo_entry
from benchmarks.locomotion_learning import ALGOS, FINAL_EVALUATIONS, final_return, steps_to_target

ROOT = Path(__file__).resolve().parents[1]
#: where ``run`` puts the runs (``--results``)
STUDY = RESULTS / "study"
HYPERPARAMS = ROOT / "hyperparams"

# --------------------------------------------------------------------------------------------------
# Protocol, figures and constants of the analysis
# --------------------------------------------------------------------------------------------------
#: evaluations per run (besides the one before training) where an env has no fixed ``eval_every``
EVALUATIONS = 25
#: evaluation cadences are multiples of this, so that they fall on a step of every variant (its n_envs divides it)
EVAL_GRAIN = 64
#: stratified-bootstrap replications of every interval, and the seed that makes them reproducible
BOOTSTRAP_REPS = 2000
BOOTSTRAP_SEED = 0
CONFIDENCE = 0.95
#: a run "blows up" if an update's KL(pi_old || pi) after the epochs or its largest ratio exceeds these
KL_LIMIT = 1.0
RHO_LIMIT = 100.0
#: the per-update keys of the stability report (``progress.csv``), with a short label
DIAGNOSTICS = {
    "train/kl": "KL after the epochs",
    "train/rho_max": "rho_max",
    "train/effective_sample_fraction": "share in clip",
    "train/grad_norm_dR_du": "norm of dR/du",
}
#: the direction in which a key goes bad: its table shows the median and this extreme (the share in clip is 1 at best)
WORST = {"train/effective_sample_fraction": "min"}
#: thresholds of the normalised-score performance profile
PROFILE_TAUS = np.linspace(0.0, 1.0, 101)


@dataclass(frozen=True)
class EnvProtocol:
    """How every run of one env is trained and evaluated, and the constants of its analysis.

    :param budget: env steps of all envs together, before rounding up to ``step_multiple``
    :param eval_episodes: deterministic episodes per evaluation
    :param threshold: the return of the steps-to-threshold tables
    :param random_return: the random policy's return under the same evaluation (None: not normalised)
    :param step_multiple: budgets are rounded up to a multiple of this, which every variant's rollout must divide
    :param eval_every: a fixed evaluation cadence (None: about ``budget / EVALUATIONS``)
    """

    budget: int
    eval_episodes: int
    threshold: float
    random_return: float | None
    step_multiple: int
    eval_every: int | None = None


#: Random returns: ``study.py random`` (uniform actions, the evaluation's start states of seeds 0-9), 2-core CPU; the
#: YAML headers' round numbers (-1180, -4830, -920) are the same within the spread over seeds (68, 437, 10; Hopper 43).
#: 4096 is a multiple of every classic rollout (PPO: n_envs x n_steps = 4 x 1024 or 16 x 256; RPO/SHAC/SAPO: 128-512).
ENVS: dict[str, EnvProtocol] = {
    "WarpPendulum-v0": EnvProtocol(50_000, 16, threshold=-200.0, random_return=-1218.0, step_multiple=4096),
    "WarpCartPoleSwingUp-v0": EnvProtocol(100_000, 16, threshold=-700.0, random_return=-4875.0, step_multiple=4096),
    "WarpAcrobotSwingUp-v0": EnvProtocol(100_000, 16, threshold=-200.0, random_return=-928.0, step_multiple=4096),
    # benchmarks/run_proximal_study.sh's protocol; a threshold above PPO's standing gait (~1200 at 2M steps) is far,
    # 1000 is the level RPO passes on its way up in that study
    "WarpHopper-v0": EnvProtocol(400_000, 8, threshold=1000.0, random_return=-101.0, step_multiple=2048, eval_every=131_072),
    # a first look on the 2-core CPU (a 16-step RPO window of 64 hands takes ~6 s there), far from the entries' 4M steps;
    # random return 107 +- 32 over seeds 0-9 (`study.py random hand`), the threshold about twice that
    "WarpHandReorient-v0": EnvProtocol(65_536, 8, threshold=200.0, random_return=107.0, step_multiple=4096, eval_every=16_384),
    # the paper's suite on the CPU: 2^20 env steps, a multiple of every rollout (PPO 2048 x 32, RPO/SHAC/SAPO 64 or 128 x
    # 32), 16 episodes every 65,536 steps. Random returns: `study.py random suite --seeds 0 1 2 3 4` (97.5 +- 11.1 and
    # 42.1 +- 2.4). Thresholds fixed before the runs: standing still upright and facing +x earns about 1.4 a step, so
    # 3000 over 1000 steps asks for a gait that moves forward at about 1.6 m/s on average
    "WarpAnt-v0": EnvProtocol(1_048_576, 16, threshold=3000.0, random_return=97.5, step_multiple=65_536, eval_every=65_536),
    "WarpQuadruped-v0": EnvProtocol(
        1_048_576, 16, threshold=3000.0, random_return=42.1, step_multiple=65_536, eval_every=65_536
    ),
}


@dataclass(frozen=True)
class Variant:
    """One method of a figure: an algorithm, its YAML entry and ``--set`` overrides of it (YAML values)."""

    name: str
    algo: str
    overrides: dict[str, Any] = field(default_factory=dict)
    description: str = ""


@dataclass(frozen=True)
class Figure:
    """One figure of the study: envs (each with its default seeds) and variants, the first variant the baseline."""

    description: str
    envs: dict[str, tuple[int, ...]]
    variants: tuple[Variant, ...]
    diagnostics: bool = False
    #: this figure's protocol of an env where it is not the study's (:data:`ENVS`)
    protocols: dict[str, EnvProtocol] = field(default_factory=dict)

    @property
    def baseline(self) -> Variant:
        return self.variants[0]

    def spec(self, env_id: str) -> EnvProtocol:
        """How this figure trains, evaluates and scores ``env_id``."""
        return self.protocols[env_id] if env_id in self.protocols else ENVS[env_id]


RPO_SHIPPED = Variant("rpo", "rpo", description="hyperparams/rpo.yml as shipped")
#: the ratio clip of the paper, [0.2, 2.0]: the robots' entries' before they took the narrow one (the classic envs'
#: still). The figures whose runs were made before that (stability, ablation, hopper) name it, so that their variants
#: stay what their runs were
WIDE_CLIP = {"clip_range_low": 0.8, "clip_range_high": 1.0}
#: RPO with dR/du as it is: the classic envs' entries as shipped, and the robots' before they took dR_du_normalization=rms
RPO_RAW = Variant(
    "rpo", "rpo", {"dR_du_normalization": None, **WIDE_CLIP}, "hyperparams/rpo.yml with dR/du as it is, the clip [0.2, 2.0]"
)
RPO_RMS = Variant(
    "rpo_rms", "rpo", {"dR_du_normalization": "rms", **WIDE_CLIP}, "dR/du divided by its RMS per window, the clip [0.2, 2.0]"
)
NO_PROXIMAL = {"kl_coef": 0.0, "clip_range_low": None, "clip_range_high": None}
RPO_CLIP_NARROW = Variant("rpo_clip_narrow", "rpo", {"clip_range_low": 0.2, "clip_range_high": 0.2}, "clip to [0.8, 1.2]")
#: the robots' entry before the narrow clip (hopper_2m's runs of it are the proximal study's 2M-step runs)
RPO_WIDE_CLIP = Variant("rpo_wide_clip", "rpo", WIDE_CLIP, "hyperparams/rpo.yml with the paper's clip [0.2, 2.0]")


def with_wide_clip(variant: Variant) -> Variant:
    """``variant`` on the entry as it was before the robots' narrow clip: the clip [0.2, 2.0] unless it sets its own."""
    if "clip_range_low" in variant.overrides or "clip_range_high" in variant.overrides:
        return variant
    return Variant(variant.name, variant.algo, {**variant.overrides, **WIDE_CLIP}, variant.description)


#: the protocol of the 2M-step Hopper runs (benchmarks/results/proximal_2m): 16 episodes every 65,536 steps
HOPPER_2M = EnvProtocol(2_000_000, 16, threshold=4000.0, random_return=-101.0, step_multiple=2048, eval_every=65_536)
SEEDS_10 = tuple(range(10))
#: the GPU suite (benchmarks/run_gpu_suite.sh): every run at 4096 envs, 2^23 env steps (a multiple of the 4096 x 32
#: rollout), 16 episodes every 2^19 steps from the CPU study's start states; the CPU suite's thresholds and random returns
GPU_ENVS = 4096
SUITE_GPU = {
    env: EnvProtocol(2**23, 16, threshold=3000.0, random_return=ENVS[env].random_return if env in ENVS else None,
                     step_multiple=GPU_ENVS * 32, eval_every=2**19)
    for env in ("WarpAnt-v0", "WarpQuadruped-v0", "WarpHumanoid-v0")
}  # fmt: skip
#: the baselines as shipped
SHAC_SHIPPED = Variant("shac", "shac", description="hyperparams/shac.yml as shipped")
SAPO_SHIPPED = Variant("sapo", "sapo", description="hyperparams/sapo.yml as shipped")
PPO_SHIPPED = Variant("ppo", "ppo", description="hyperparams/ppo.yml as shipped (SB3's PPO)")
GIPPO_SHIPPED = Variant("gippo", "gippo", description="hyperparams/gippo.yml as shipped (GI-PPO)")
FIGURES: dict[str, Figure] = {
    "classic": Figure(
        "RPO against SHAC, SAPO and PPO on the classic envs, every method with its shipped YAML entry",
        envs={env: SEEDS_10 for env in ("WarpPendulum-v0", "WarpCartPoleSwingUp-v0", "WarpAcrobotSwingUp-v0")},
        variants=(
            RPO_SHIPPED,
            SHAC_SHIPPED,
            SAPO_SHIPPED,
            PPO_SHIPPED,
            GIPPO_SHIPPED,
        ),
    ),
    "hopper": Figure(
        "RPO against SHAC, SAPO and PPO on WarpHopper-v0 at 400k env steps (the proximal study's protocol and runs)",
        envs={"WarpHopper-v0": tuple(range(4))},
        # the shipped RPO first (the ratios' baseline): the robots' entries divide dR/du by its RMS
        variants=(
            RPO_RMS,
            RPO_RAW,
            SHAC_SHIPPED,
            SAPO_SHIPPED,
            PPO_SHIPPED,
            GIPPO_SHIPPED,
        ),
    ),
    "hand": Figure(
        "RPO against SHAC and PPO on WarpHandReorient-v0, a first look at 65k env steps on the CPU (seeds 0-2)",
        envs={"WarpHandReorient-v0": (0, 1, 2)},
        variants=(RPO_SHIPPED, SHAC_SHIPPED, PPO_SHIPPED),
    ),
    "hopper_2m": Figure(
        "The robots' RPO entry on WarpHopper-v0 at 2M env steps: the narrow ratio clip [0.8, 1.2] against the paper's",
        envs={"WarpHopper-v0": (0, 1, 2)},
        # the wide clip's runs are the 2M-step runs of the proximal study (results/proximal_2m/rms, linked)
        # the narrow clip, shipped since, first (the ratios' baseline)
        variants=(RPO_CLIP_NARROW, RPO_WIDE_CLIP),
        protocols={"WarpHopper-v0": HOPPER_2M},
    ),
    "suite": Figure(
        "The paper's suite on the CPU: RPO against SHAC, SAPO and PPO on WarpAnt-v0 and WarpQuadruped-v0, 1M env steps",
        envs={"WarpAnt-v0": (0, 1, 2), "WarpQuadruped-v0": (0, 1, 2)},
        variants=(RPO_SHIPPED, SHAC_SHIPPED, SAPO_SHIPPED, PPO_SHIPPED),
    ),
    "suite_gpu": Figure(
        "The paper's suite on one GPU: RPO, SHAC, SAPO and PPO at 4096 envs on Ant, the quadruped and the Humanoid",
        envs={env: (0, 1, 2) for env in SUITE_GPU},
        variants=tuple(
            Variant(v.name, v.algo, {"n_envs": GPU_ENVS}, f"{v.description}, {GPU_ENVS} envs")
            for v in (RPO_SHIPPED, SHAC_SHIPPED, SAPO_SHIPPED, PPO_SHIPPED)
        ),
        protocols=SUITE_GPU,
    ),
    "stability": Figure(
        "Is RPO's reuse of dR/du stable? The shipped RPO, SHAC's gradient reused without proximal terms, RMS-normalised",
        envs={"WarpCartPoleSwingUp-v0": SEEDS_10, "WarpHopper-v0": tuple(range(5))},
        variants=(
            RPO_RAW,
            Variant(
                "shac_reuse",
                "rpo",
                {"n_epochs": 5, "dR_du_normalization": None, **NO_PROXIMAL},
                "5 epochs, no KL penalty, no ratio clip, dR/du as it is",
            ),
            RPO_RMS,
            Variant(
                "rpo_adaptive_kl",
                "rpo",
                {"dR_du_normalization": None, "adaptive_kl_target": 0.05, **WIDE_CLIP},
                "dR/du as it is, PPO's adaptive KL coefficient aiming at KL 0.05 (kl_coef starts at the entry's)",
            ),
        ),
        diagnostics=True,
    ),
    "ablation": Figure(
        "RPO's parts, one at a time",
        envs={"WarpCartPoleSwingUp-v0": SEEDS_10, "WarpHopper-v0": tuple(range(3))},
        # the parts of the entry as it was when these runs were made (the robots' clip then was the paper's)
        variants=tuple(
            with_wide_clip(v)
            for v in (
                RPO_SHIPPED,
                Variant("rpo_nokl", "rpo", {"kl_coef": 0.0}, "no KL penalty"),
                Variant("rpo_noclip", "rpo", {"clip_range_low": None, "clip_range_high": None}, "no ratio clip"),
                Variant("rpo_k1", "rpo", {"n_epochs": 1}, "K = 1 epoch"),
                Variant("rpo_k3", "rpo", {"n_epochs": 3}, "K = 3 epochs"),
                Variant("rpo_k10", "rpo", {"n_epochs": 10}, "K = 10 epochs"),
                RPO_CLIP_NARROW,
                Variant("rpo_ent0", "rpo", {"ent_coef": 0.0}, "no entropy bonus"),
                Variant("rpo_ent_auto", "rpo", {"ent_coef": "auto"}, "entropy temperature tuned (ent_coef=auto)"),
            )
        ),  # fmt: skip
    ),
}

#: the two steps-to-threshold criteria
CRITERIA = {
    "first": "the first evaluation at or above the threshold, whatever comes after it (locomotion_learning's 'first' "
    "also asks the final return to be at or above it)",
    "sustained": "the first evaluation at or above the threshold after which no later one is below it "
    f"(locomotion_learning.steps_to_target(..., 'stays'), which also asks the final return, the mean of the last "
    f"{FINAL_EVALUATIONS} evaluations, to be at or above it)",
}


@dataclass(frozen=True)
class Protocol:
    """The settings one run is started with."""

    budget: int
    eval_every: int
    eval_episodes: int


def protocol(env: EnvProtocol, scale: float = 1.0) -> Protocol:
    """The budget and evaluation cadence of an env's runs, ``scale`` times the figure's (smoke tests)."""
    budget = max(1, math.ceil(env.budget * scale / env.step_multiple)) * env.step_multiple
    if env.eval_every is not None:
        every = max(1, round(env.eval_every * scale / EVAL_GRAIN)) * EVAL_GRAIN
    else:
        # a divisor of the budget, so that the last evaluation (at the budget) is on the grid too
        candidates = [m * EVAL_GRAIN for m in range(1, budget // EVAL_GRAIN + 1) if budget % (m * EVAL_GRAIN) == 0]
        every = min(candidates, key=lambda c: abs(math.log(c * EVALUATIONS / budget)))
    return Protocol(budget, every, env.eval_episodes)


def eval_grid(proto: Protocol) -> np.ndarray:
    """The env steps of a run's evaluations: 0, every, 2 every, ... and the budget."""
    return np.array(sorted({*range(0, proto.budget, proto.eval_every), proto.budget}), dtype=float)


def set_arguments(overrides: dict[str, Any]) -> list[str]:
    """``KEY=VALUE`` items for ``locomotion_learning.py --set``, which reads each value with ``yaml.safe_load``."""
    items = []
    for key, value in overrides.items():
        text = "null" if value is None else str(value).lower() if isinstance(value, bool) else str(value)
        if isinstance(value, float) and "e" in text and "." not in text.split("e")[0]:
            text = text.replace("e", ".0e")  # YAML 1.1 floats need a dot: 1e-05 would be read as a string
        # refuse whatever else would not come back as given (the string "null", "yes", a tuple...)
        if yaml.safe_load(text) != value or type(yaml.safe_load(text)) is not type(value):
            raise ValueError(f"--set {key}={text} would reach the constructor as {yaml.safe_load(text)!r}, not {value!r}")
        items.append(f"{key}={text}")
    return items


def _rollout(variant: Variant, env_id: str) -> tuple[int, int]:
    """``(n_envs, n_envs x n_steps)`` of a variant's runs on ``env_id``."""
    settings = zoo_entry(variant.algo, env_id, variant.overrides)
    n_steps = settings.get("n_steps", inspect.signature(ALGOS[variant.algo].__init__).parameters["n_steps"].default)
    return int(settings["n_envs"]), int(settings["n_envs"]) * int(n_steps)


def unavailable(variant: Variant, env_id: str) -> str | None:
    """Why a variant cannot run on ``env_id`` yet (an algorithm or YAML entry that has not landed), else None."""
    if variant.algo not in ALGOS:
        return f"sb3_rpo has no {variant.algo.upper()} yet (locomotion_learning.ALGOS)"
    if not (HYPERPARAMS / f"{variant.algo}.yml").exists():
        return f"no hyperparams/{variant.algo}.yml"
    try:
        zoo_entry(variant.algo, env_id, variant.overrides)
    except KeyError as error:
        return str(error.args[0])
    return None


def grid_problems(variant: Variant, env_id: str, proto: Protocol) -> list[str]:
    """Where a variant would leave the common grid (steps past the budget, evaluations between grid points)."""
    n_envs, rollout = _rollout(variant, env_id)
    problems = []
    if proto.budget % rollout:
        stop = math.ceil(proto.budget / rollout) * rollout
        problems.append(f"its rollout ({rollout} steps) does not divide the budget {proto.budget}: it stops at {stop}")
    if proto.eval_every % n_envs:
        problems.append(f"its {n_envs} envs do not divide the cadence {proto.eval_every}: evaluations fall off the grid")
    return problems


# --------------------------------------------------------------------------------------------------
# run
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    """One ``locomotion_learning.py`` run of a figure: a variant on an env with a seed."""

    variant: Variant
    env_id: str
    seed: int
    proto: Protocol
    results: Path
    device: str = "cpu"

    @property
    def folder(self) -> Path:
        """``locomotion_learning.run_dir`` under ``--results <figure>/<variant>``."""
        return self.results / self.env_id / f"{self.variant.algo}_seed{self.seed}"

    @property
    def log(self) -> Path:
        return self.folder.with_name(self.folder.name + ".log")

    def command(self) -> list[str]:
        """The run's command line; it runs in the repository root (:func:`_execute`), where ``-m`` finds the package."""
        command = [
            sys.executable, "-m", "benchmarks.locomotion_learning", "--env", self.env_id,
            "--algo", self.variant.algo, "--seed", str(self.seed), "--budget", str(self.proto.budget),
            "--eval-every", str(self.proto.eval_every), "--eval-episodes", str(self.proto.eval_episodes),
            "--threads", "1", "--results", str(self.results),
        ]  # fmt: skip
        if self.device != "cpu":
            command += ["--device", self.device]
        if self.variant.overrides:
            command += ["--set", *set_arguments(self.variant.overrides)]
        return command

    def shown(self) -> str:
        """The command as one would type it in the repository root."""
        command = ["python", *(_relative(part) for part in self.command()[1:])]
        return shlex.join(command) + " >> " + shlex.quote(_relative(str(self.log))) + " 2>&1"


def _relative(text: str) -> str:
    path = Path(text)
    return str(path.relative_to(ROOT)) if path.is_absolute() and path.is_relative_to(ROOT) else text


def read_curve(folder: Path) -> dict[str, Any] | None:
    """A run's ``curve.json``, or None where there is none (or it cannot be read: a run killed while writing it)."""
    try:
        return json.loads((folder / "curve.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None


def is_finished(saved: dict[str, Any] | None, budget: int) -> bool:
    return bool(saved and saved.get("finished") and saved["curve"] and saved["curve"][-1][0] >= budget)


def figure_folder(results: Path, figure: str) -> Path:
    return results / figure


def selected(figure: Figure, envs: Sequence[str] | None, variants: Sequence[str] | None) -> tuple[list[str], list[Variant]]:
    """The figure's envs and variants, less those left out by ``--envs`` / ``--variants``."""
    for name, known in (("env", figure.envs), ("variant", [v.name for v in figure.variants])):
        chosen = envs if name == "env" else variants
        unknown = sorted(set(chosen or ()) - set(known))
        if unknown:
            raise SystemExit(f"unknown {name}(s) {unknown}; this figure has {list(known)}")
    return (
        [env for env in figure.envs if envs is None or env in envs],
        [v for v in figure.variants if variants is None or v.name in variants],
    )


def run_figure(args: argparse.Namespace) -> None:
    figure = FIGURES[args.figure]
    envs, variants = selected(figure, args.envs, args.variants)
    root = figure_folder(args.results, args.figure)
    jobs, finished, skipped = [], 0, []
    # seeds outermost: a study stopped half-way has every method at its first seeds rather than some methods complete
    seeds_of = {env: tuple(args.seeds) if args.seeds is not None else figure.envs[env] for env in envs}
    for seed in sorted({seed for seeds in seeds_of.values() for seed in seeds}):
        for env_id in envs:
            if seed not in seeds_of[env_id]:
                continue
            proto = protocol(figure.spec(env_id), args.budget_scale)
            for variant in variants:
                reason = unavailable(variant, env_id)
                if reason is not None:
                    if (variant.name, env_id, reason) not in skipped:
                        skipped.append((variant.name, env_id, reason))
                    continue
                job = Job(variant, env_id, seed, proto, root / variant.name, args.device)
                if is_finished(read_curve(job.folder), proto.budget):
                    finished += 1
                else:
                    jobs.append(job)
    for name, env_id, reason in skipped:
        print(f"skipped {name} on {env_id}: {reason}")
    checked = {(job.variant.name, job.env_id): job for job in jobs}
    for (name, env_id), job in checked.items():
        for problem in grid_problems(job.variant, env_id, job.proto):
            print(f"warning: {name} on {env_id}: {problem}")
    print(f"{args.figure}: {finished} runs finished, {len(jobs)} to run ({args.jobs} at a time) under {_relative(str(root))}")
    for env_id in envs:
        proto = protocol(figure.spec(env_id), args.budget_scale)
        print(f"  {env_id}: budget {proto.budget:,}, evaluation every {proto.eval_every:,} ({proto.eval_episodes} episodes)")
    if args.dry_run:
        for job in jobs:
            state = "resume" if read_curve(job.folder) is not None else "new"
            error = _log_error(job.log)
            print(f"[{state}{f'; its last sitting ended with {error}' if error else ''}] {job.shown()}")
        return
    if not jobs:
        return
    root.mkdir(parents=True, exist_ok=True)
    sitting = {
        "started": _now(),
        "jobs": args.jobs,
        "budget_scale": args.budget_scale,
        "device": args.device,
        "runs": [f"{job.variant.name}/{job.env_id}/{job.folder.name}" for job in jobs],
        "machine": machine(args.device),
        "git": _git(),
    }
    with open(root / "sittings.jsonl", "a") as handle:
        handle.write(json.dumps(sitting) + "\n")
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    began = time.perf_counter()
    pool = ThreadPoolExecutor(max_workers=args.jobs)
    try:
        futures = {pool.submit(_execute, job, environment): job for job in jobs}
        for done, future in enumerate(as_completed(futures), start=1):
            job = futures[future]
            code, seconds = future.result()
            saved = read_curve(job.folder)
            if is_finished(saved, job.proto.budget):
                state = f"finished, final return {final_return(np.asarray(saved['curve'], dtype=float)):.1f}"
            elif saved:
                state = f"STOPPED at {saved['curve'][-1][0]:,} steps (exit code {code}; see {_relative(str(job.log))})"
            else:
                state = f"FAILED (exit code {code}; see {_relative(str(job.log))})"
            elapsed = (time.perf_counter() - began) / 60
            print(
                f"[{done}/{len(jobs)}, {elapsed:.1f} min] {job.variant.name} {job.env_id} seed {job.seed}: {state} "
                f"({seconds:.0f} s)",
                flush=True,
            )
    except KeyboardInterrupt:
        # Ctrl-C reaches the runs too (one process group); without cancelling, the queued runs would start afterwards
        print("interrupted: no further runs start; the stopped ones resume from their last evaluation next time")
        pool.shutdown(wait=True, cancel_futures=True)
        raise SystemExit(130) from None
    pool.shutdown()


def _execute(job: Job, environment: dict[str, str]) -> tuple[int, float]:
    job.log.parent.mkdir(parents=True, exist_ok=True)
    began = time.perf_counter()
    with open(job.log, "a") as log:
        log.write(f"# {_now()}: {shlex.join(job.command())}\n")
        log.flush()
        code = subprocess.run(job.command(), cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, env=environment).returncode
    return code, time.perf_counter() - began


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _git() -> dict[str, Any]:
    def git(*arguments: str) -> str:
        return subprocess.run(["git", *arguments], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()

    try:
        return {"commit": git("rev-parse", "HEAD"), "modified_files": git("status", "--porcelain").splitlines()}
    except (OSError, subprocess.CalledProcessError):
        return {}


# --------------------------------------------------------------------------------------------------
# random
# --------------------------------------------------------------------------------------------------
class RandomPolicy:
    """Uniform actions in the action space, behind ``predict`` as ``locomotion_learning.evaluate`` calls it."""

    def __init__(self, action_space: Any, seed: int) -> None:
        self.space = action_space
        self.rng = np.random.default_rng(seed)

    def predict(self, observation: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        shape = (observation.shape[0], *self.space.shape)
        return self.rng.uniform(self.space.low, self.space.high, size=shape).astype(np.float32), None


def random_returns(args: argparse.Namespace) -> None:
    """Print each env's random-policy return under the study's evaluation (its episodes, the start states of each seed)."""
    import gymnasium

    from benchmarks.locomotion_learning import evaluate

    figure = FIGURES[args.figure]
    envs, _ = selected(figure, args.envs, None)
    seeds = list(args.seeds) if args.seeds is not None else list(range(10))
    rows = []
    for env_id in envs:
        space = gymnasium.make(env_id).action_space
        episodes = figure.spec(env_id).eval_episodes
        means = [evaluate(RandomPolicy(space, seed), env_id, episodes, seed, None)[0] for seed in seeds]
        used = figure.spec(env_id).random_return
        rows.append([env_id, episodes, len(seeds), f"{np.mean(means):.1f}", f"{np.std(means):.1f}", used])
    print_table(["env", "episodes", "seeds", "random return (mean over seeds)", "std over seeds", "ENVS constant"], rows)


# --------------------------------------------------------------------------------------------------
# report: loading
# --------------------------------------------------------------------------------------------------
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
        return final_return(self.curve)


def _log_error(log: Path) -> str | None:
    """The exception a run's last sitting ended with, from its log (None if it ended without one)."""
    try:
        lines = log.read_text(errors="replace").splitlines()
    except OSError:
        return None
    starts = [i for i, line in enumerate(lines) if line.startswith("# ")]
    last = lines[starts[-1] :] if starts else lines
    if not any(line.startswith("Traceback") for line in last):
        return None
    errors = [line for line in last if line and not line.startswith(" ") and ("Error" in line or "Exception" in line)]
    return errors[-1] if errors else "a traceback (see the log)"


def read_progress(folder: Path) -> dict[str, np.ndarray]:
    """SB3's per-update ``progress*.csv`` of a run (earlier sittings' files too), by column, in env-step order."""
    import csv
    import io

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


def load_runs(figure_name: str, results: Path, envs: list[str], variants: list[Variant], seeds: Sequence[int] | None):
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
                run.error = _log_error(path.parent.with_name(path.parent.name + ".log"))
                run.diagnostics = diagnose(read_progress(path.parent))
                if run.error and "NonFinite" in run.error:
                    run.diagnostics["blow_up"].append("NonFiniteTrainingError")
                runs.append(run)
    runs.sort(key=lambda r: (envs.index(r.env_id), [v.name for v in variants].index(r.variant), r.seed))
    return runs


# --------------------------------------------------------------------------------------------------
# report: statistics
# --------------------------------------------------------------------------------------------------
def _rliable():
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
    library, _, _ = _rliable()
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
    _, metrics, _ = _rliable()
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


def _median_never(values: list[float | None]) -> float:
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


# --------------------------------------------------------------------------------------------------
# report: tables
# --------------------------------------------------------------------------------------------------
def _steps(value: float | None) -> str:
    if value is None or (isinstance(value, float) and np.isinf(value)):
        return "never"
    return "n/a" if np.isnan(value) else f"{value:,.0f}"


def _number(value: float, digits: int = 1) -> str:
    if np.isnan(value):
        return "n/a"
    return "inf" if np.isinf(value) else f"{value:.{digits}f}"


def _estimates(points: Sequence[float], cis: np.ndarray) -> dict[str, Any]:
    """IQM, median and mean (``points``) with their intervals (the columns of ``cis``), as the JSON keeps them."""
    return {
        key: value
        for index, name in enumerate(("iqm", "median", "mean"))
        for key, value in ((name, points[index]), (f"{name}_ci", cis[:, index].tolist()))
    }


def _with_ci(point: float, ci: Sequence[float], digits: int = 1) -> str:
    return f"{_number(point, digits)} [{_number(ci[0], digits)}, {_number(ci[1], digits)}]"


def report(args: argparse.Namespace) -> None:
    figure = FIGURES[args.figure]
    envs, variants = selected(figure, args.envs, args.variants)
    names = [v.name for v in variants]
    baseline = figure.baseline.name
    runs = load_runs(args.figure, args.results, envs, variants, args.seeds)
    if not runs:
        raise SystemExit(f"no runs of {args.figure} under {figure_folder(args.results, args.figure)}")
    reps = args.reps
    _, metrics, _ = _rliable()
    specs = {env: figure.spec(env) for env in envs}
    protos = {env: protocol(specs[env], args.budget_scale) for env in envs}
    by = {(env, name): [r for r in runs if r.env_id == env and r.variant == name] for env in envs for name in names}
    out: dict[str, Any] = {}
    tables: dict[str, str] = {}

    # what was found
    unfinished = [r for r in runs if not r.finished]
    planned = {
        (v.name, env, seed)
        for env in envs
        for v in variants
        for seed in (args.seeds if args.seeds is not None else figure.envs[env])
        if unavailable(v, env) is None
    }
    found = {(r.variant, r.env_id, r.seed) for r in runs}
    missing = sorted(planned - found)
    mismatched = []
    for r in runs:
        proto = protos[r.env_id]
        got = (r.saved.get("budget"), r.saved.get("eval_every"), r.saved.get("eval_episodes"))
        if got != (proto.budget, proto.eval_every, proto.eval_episodes):
            mismatched.append(f"{r.variant}/{r.env_id}/seed {r.seed}: budget, eval_every, episodes {got}")
    no_runs = [name for name in names if not any(by[(env, name)] for env in envs)]
    print(f"## {args.figure}: {figure.description}\n")
    print(
        f"{len(runs)} runs found, {len(unfinished)} of them unfinished (their numbers are where they stand), "
        f"{len(missing)} planned runs missing; no runs at all: {', '.join(no_runs) or 'none'}"
    )
    for r in unfinished:
        state = f"at {r.curve[-1, 0]:,.0f} of {int(r.saved.get('budget', 0)):,} steps"
        print(f"  unfinished: {r.variant} {r.env_id} seed {r.seed} {state}" + (f" ({r.error})" if r.error else ""))
    for line in mismatched:
        print(f"  protocol differs from the study's: {line}")

    # final return per env and method
    rows = []
    per_env: dict[str, dict[str, Any]] = {}
    references = {env: max((r.final for r in runs if r.env_id == env), default=np.nan) for env in envs}
    normalised: dict[tuple[str, str], np.ndarray] = {}
    for env in envs:
        random = specs[env].random_return
        scores = {name: np.array([r.final for r in by[(env, name)]])[:, None] for name in names if by[(env, name)]}
        if random is not None and references[env] > random:
            for name, s in scores.items():
                normalised[(env, name)] = (s[:, 0] - random) / (references[env] - random)
        if not scores:
            continue

        def summaries(s: np.ndarray) -> np.ndarray:
            return np.array([metrics.aggregate_iqm(s), np.median(s), np.mean(s)])

        points, cis = intervals(scores, summaries, reps)
        per_env[env] = {}
        for name in names:
            mine = by[(env, name)]
            if not mine:
                rows.append([env, name, 0, "", "no runs", "", "", ""])
                continue
            p, ci = points[name], cis[name]
            normalised_iqm: dict[str, Any] | None = None
            if (env, name) in normalised:
                # the IQM and its percentile interval move with a positive affine map of the scores
                scale = references[env] - specs[env].random_return
                normalised_iqm = {
                    "iqm": (p[0] - specs[env].random_return) / scale,
                    "iqm_ci": ((ci[:, 0] - specs[env].random_return) / scale).tolist(),
                }
            per_env[env][name] = {
                "runs": len(mine),
                "unfinished": sum(not r.finished for r in mine),
                "seeds": [r.seed for r in mine],
                "final_returns": [r.final for r in mine],
                **_estimates(p, ci),
                "normalised_iqm": normalised_iqm,
            }
            rows.append([
                env, name, len(mine), sum(not r.finished for r in mine), _with_ci(p[0], ci[:, 0]), _number(p[1]),
                _number(p[2]), _with_ci(normalised_iqm["iqm"], normalised_iqm["iqm_ci"], 3) if normalised_iqm else "n/a",
            ])  # fmt: skip
    print(
        f"\n### Final return (mean of a run's last {FINAL_EVALUATIONS} evaluations): IQM with its {CONFIDENCE:.0%} "
        f"stratified-bootstrap interval ({reps} replications, seed {BOOTSTRAP_SEED}), median, mean\n"
    )
    tables["final"] = print_table(
        ["env", "variant", "runs", "unfinished", "IQM [95% CI]", "median", "mean", "normalised IQM [95% CI]"], rows
    )
    out["final_return"] = per_env

    # aggregate over envs, normalised
    normalised_envs = [env for env in envs if any((env, name) in normalised for name in names)]
    reference_rows = [
        [env, specs[env].random_return, _number(references[env]), specs[env].threshold, protos[env].budget] for env in envs
    ]
    print("\n### Normalisation: (score - random) / (reference - random), reference = the best final return of the env\n")
    tables["normalisation"] = print_table(["env", "random", "reference (best run)", "threshold", "budget"], reference_rows)
    aggregate: dict[str, Any] = {}
    matrices: dict[str, np.ndarray] = {}
    if normalised_envs:
        for name in names:
            if all((env, name) in normalised for env in normalised_envs):
                matrix = stack_tasks([normalised[(env, name)] for env in normalised_envs])
                if matrix is not None:
                    matrices[name] = matrix
        left_out = [name for name in names if name not in matrices]

        def aggregates(s: np.ndarray) -> np.ndarray:
            return np.array([metrics.aggregate_iqm(s), np.median(s), metrics.aggregate_mean(s)])

        rows = []
        if matrices:
            points, cis = intervals(matrices, aggregates, reps)
            for name, matrix in matrices.items():
                p, ci = points[name], cis[name]
                aggregate[name] = {
                    "runs_per_env": matrix.shape[0],
                    **_estimates(p, ci),
                }
                rows.append([name, matrix.shape[0], _with_ci(p[0], ci[:, 0], 3), _with_ci(p[1], ci[:, 1], 3),
                             _with_ci(p[2], ci[:, 2], 3)])  # fmt: skip
        print(
            f"\n### Aggregate over {', '.join(normalised_envs)}: normalised final return, IQM / median over all runs "
            "and envs, mean of the per-env means"
            + (f" (left out, not run on every env: {', '.join(left_out)})" if left_out else "")
            + "; each env's runs cut to the smallest count\n"
        )
        tables["aggregate"] = print_table(
            ["variant", "runs per env", "IQM [95% CI]", "median [95% CI]", "mean [95% CI]"], rows
        )
        out["aggregate"] = {"envs": normalised_envs, "left_out": left_out, "by_variant": aggregate}

    # steps and seconds to threshold
    threshold_rows, ratio_rows, wall_rows = [], [], []
    thresholds: dict[str, Any] = {}
    for env in envs:
        threshold = specs[env].threshold
        thresholds[env] = {"threshold": threshold, "by_variant": {}, "ratios": {}}
        crossings: dict[str, dict[str, list]] = {}
        for name in names:
            mine = by[(env, name)]
            if not mine:
                continue
            crossings[name] = {c: [crossing(r.curve, threshold, c) for r in mine] for c in CRITERIA}
            entry: dict[str, Any] = {"seeds": [r.seed for r in mine]}
            row = [env, _number(threshold, 0), name, len(mine)]
            wall_row = [env, name, len(mine), _steps(float(np.median([r.curve[-1, 0] for r in mine])))]
            seconds = [float(r.saved["wall_seconds"]) for r in mine]
            rates = [r.curve[-1, 0] / s for r, s in zip(mine, seconds, strict=True) if s > 0]
            wall_row += [f"{np.median(seconds):,.0f}", f"{np.median(rates):,.0f}" if rates else "n/a"]
            for criterion, hits in crossings[name].items():
                steps = [None if h is None else h[0] for h in hits]
                walls = [None if h is None else h[1] for h in hits]
                entry[criterion] = {
                    "steps": steps,
                    "seconds": walls,
                    "reached": sum(s is not None for s in steps),
                    "median_steps": _median_never(steps),
                    "median_seconds": _median_never(walls),
                }
                row += [f"{entry[criterion]['reached']}/{len(mine)}", _steps(entry[criterion]["median_steps"])]
                wall_row.append(_number(entry[criterion]["median_seconds"], 0).replace("inf", "never"))
            entry["train_seconds_median"] = float(np.median(seconds))
            entry["env_steps_per_second_median"] = float(np.median(rates)) if rates else None
            thresholds[env]["by_variant"][name] = entry
            threshold_rows.append(row)
            wall_rows.append(wall_row)
        if baseline not in crossings:
            continue
        for name in crossings:
            if name == baseline:
                continue
            for criterion in CRITERIA:
                steps_x = [None if h is None else h[0] for h in crossings[name][criterion]]
                steps_b = [None if h is None else h[0] for h in crossings[baseline][criterion]]
                result = ratio_interval(steps_x, steps_b, reps)
                thresholds[env]["ratios"][f"{name}/{baseline}, {criterion}"] = result
                if np.isnan(result["ratio"]):
                    shown = f"undefined ({baseline}'s median is never)"
                else:
                    shown = _with_ci(result["ratio"], result["ci"], 2)
                    if result["undefined_share"]:
                        shown += f" ({result['undefined_share']:.0%} of resamples undefined)"
                ratio_rows.append([
                    env, criterion, f"{name} / {baseline}", _steps(_median_never(steps_x)),
                    _steps(_median_never(steps_b)), shown,
                ])  # fmt: skip
    print(
        "\n### Env steps to each env's threshold, median over runs ('never' counts as infinitely many); criteria: "
        + "; ".join(f"**{k}**: {v}" for k, v in CRITERIA.items())
        + "\n"
    )
    tables["steps_to_threshold"] = print_table(
        ["env", "threshold", "variant", "runs", "first: reached", "first: median steps", "sustained: reached",
         "sustained: median steps"], threshold_rows,
    )  # fmt: skip
    if ratio_rows:
        print(
            f"\n### Ratio of median env steps to the threshold, against {baseline} (above 1: {baseline} needs that many "
            f"times fewer steps), {CONFIDENCE:.0%} percentile-bootstrap interval, runs resampled per method\n"
        )
        tables["ratios"] = print_table(
            ["env", "criterion", "ratio", "median steps", f"{baseline} median steps", "ratio [95% CI]"], ratio_rows
        )
    print(
        "\n### Wall clock: training seconds (evaluations excluded), medians over runs; runs shared the machine "
        "(see sittings for --jobs)\n"
    )
    tables["wall_clock"] = print_table(
        [
            "env",
            "variant",
            "runs",
            "env steps",
            "train s",
            "env steps/s",
            "s to threshold, first",
            "s to threshold, sustained",
        ],
        wall_rows,
    )
    out["steps_to_threshold"] = thresholds

    # stability diagnostics
    diagnostics_out = diagnostics_table(envs, names, by, tables, show=figure.diagnostics)
    out["diagnostics"] = diagnostics_out

    # curves on the grid
    curves = aggregate_curves(envs, names, by, protos, specs, normalised_envs, matrices, references, reps)
    profiles = None
    if matrices:
        library, _, _ = _rliable()
        np.random.seed(BOOTSTRAP_SEED)
        profile, profile_cis = library.create_performance_profile(
            matrices, PROFILE_TAUS, custom_profile_func=score_distribution, reps=reps
        )
        profiles = {name: {"profile": profile[name].tolist(), "ci": profile_cis[name].tolist()} for name in profile}

    payload = {
        "figure": args.figure,
        "description": figure.description,
        "written": _now(),
        "machine": machine(),
        "versions": _versions(),
        "git": _git(),
        "results": _relative(str(figure_folder(args.results, args.figure))),
        "budget_scale": args.budget_scale,
        "protocol": {
            env: {
                **protos[env].__dict__,
                "nominal_budget": specs[env].budget,
                "grid": eval_grid(protos[env]).tolist(),
                "threshold": specs[env].threshold,
                "random_return": specs[env].random_return,
                "reference_return": references[env],
            }
            for env in envs
        },  # fmt: skip
        "variants": {
            v.name: {"algo": v.algo, "overrides": v.overrides, "set": set_arguments(v.overrides), "description": v.description}
            for v in variants
        },
        "baseline": baseline,
        "criteria": CRITERIA,
        "analysis": {
            "final_return": f"mean of a run's last {FINAL_EVALUATIONS} evaluations",
            "normalised_score": "(final return - random_return) / (reference_return - random_return), reference = the best "
            "final return over all runs of the env in this figure",
            "iqm": "rliable.metrics.aggregate_iqm (25% trimmed mean over runs and envs)",
            "intervals": f"rliable.library.get_interval_estimates, stratified bootstrap, percentile, {reps} replications, "
            f"np.random.seed({BOOTSTRAP_SEED}), {CONFIDENCE:.0%}",
            "ratio_intervals": f"percentile bootstrap of the ratio of medians, each method's runs resampled on their own, "
            f"{reps} replications, numpy default_rng({BOOTSTRAP_SEED})",
            "performance_profile": f"rliable.library.create_performance_profile on the normalised final returns, "
            f"tau = {PROFILE_TAUS[0]:g}..{PROFILE_TAUS[-1]:g} in {len(PROFILE_TAUS)} steps",
            "blow_up": f"KL after the epochs > {KL_LIMIT:g}, rho_max > {RHO_LIMIT:g}, a skipped non-finite update, or a "
            "NonFiniteTrainingError in the log",
            "json": "floats: 'inf' = never (or a ratio whose numerator never got there), null = undefined",
        },
        "found": {
            "runs": len(runs),
            "unfinished": [f"{r.variant}/{r.env_id}/seed {r.seed}" for r in unfinished],
            "missing": [f"{v}/{e}/seed {s}" for v, e, s in missing],
            "no_runs": no_runs,
            "protocol_mismatches": mismatched,
        },
        "sittings": _sittings(figure_folder(args.results, args.figure)),
        **out,
        "curves": curves,
        "performance_profiles": {"taus": PROFILE_TAUS.tolist(), "by_variant": profiles},
        "tables": tables,
        "runs": [
            {
                "variant": r.variant,
                "env": r.env_id,
                "seed": r.seed,
                "folder": _relative(str(r.folder)),
                "finished": r.finished,
                "error": r.error,
                "final_return": r.final,
                "command": _command_of(r, variants),
                "settings": r.saved.get("settings"),
                "n_envs": r.saved.get("n_envs"),
                "budget": r.saved.get("budget"),
                "eval_every": r.saved.get("eval_every"),
                "eval_episodes": r.saved.get("eval_episodes"),
                "machine": r.saved.get("machine"),
                "wall_seconds": r.saved.get("wall_seconds"),
                "diagnostics": r.diagnostics,
                "curve": r.curve.tolist(),
            }
            for r in runs
        ],  # fmt: skip
    }
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"study_{args.figure}.json"
    path.write_text(json.dumps(_clean(payload), indent=1))
    print("\nwrote", _relative(str(path)))
    shown = (curves, matrices, aggregate, profiles, figure.diagnostics)
    for written in plot(args.figure, args.out, envs, names, specs, by, *shown):
        print("wrote", _relative(str(written)))


def _command_of(run: Run, variants: list[Variant]) -> str:
    variant = next(v for v in variants if v.name == run.variant)
    saved = run.saved
    proto = Protocol(int(saved.get("budget", 0)), int(saved.get("eval_every", 0)), int(saved.get("eval_episodes", 0)))
    return Job(variant, run.env_id, run.seed, proto, run.folder.parents[1]).shown()


def diagnostics_table(envs: list[str], names: list[str], by: dict, tables: dict[str, str], show: bool) -> dict[str, Any]:
    """Per env and variant: the median over runs of each key's per-run median, the max over runs of its per-run max."""
    rows, result, blow_ups = [], {}, []
    for env in envs:
        result[env] = {}
        for name in names:
            mine = by[(env, name)]
            if not mine:
                continue
            entry: dict[str, Any] = {}
            row = [env, name, len(mine)]
            for key in DIAGNOSTICS:
                stats = [r.diagnostics.get(key) for r in mine if r.diagnostics.get(key)]
                if stats:
                    entry[key] = {
                        "median_of_medians": float(np.median([s["median"] for s in stats])),
                        "max": float(max(s["max"] for s in stats)),
                        "min": float(min(s["min"] for s in stats)),
                    }
                    worst = WORST.get(key, "max")
                    row.append(f"{entry[key]['median_of_medians']:.3g} / {entry[key][worst]:.3g}")
                else:
                    entry[key] = None
                    row.append("n/a")
            skipped = [r.diagnostics.get("skipped_nonfinite") for r in mine]
            entry["skipped_nonfinite"] = sum(s or 0 for s in skipped) if any(s is not None for s in skipped) else None
            exploded = {r.seed: r.diagnostics.get("blow_up", []) for r in mine if r.diagnostics.get("blow_up")}
            entry["blow_ups"] = {str(seed): reasons for seed, reasons in exploded.items()}
            row += [
                "n/a" if entry["skipped_nonfinite"] is None else entry["skipped_nonfinite"],
                f"{len(exploded)}/{len(mine)}",
            ]
            for seed, reasons in exploded.items():
                blow_ups.append(f"{name} on {env}, seed {seed}: {', '.join(reasons)}")
            result[env][name] = entry
            rows.append(row)
    if show:
        print(
            "\n### Per update (progress.csv): median over runs of each run's median over its updates, and the largest "
            f"(for the share in clip: the smallest) value of any update; a run blows up with KL > {KL_LIMIT:g}, "
            f"rho_max > {RHO_LIMIT:g}, a skipped non-finite update or a NonFiniteTrainingError\n"
        )
        headers = ["env", "variant", "runs"]
        for key, label in DIAGNOSTICS.items():
            headers.append(f"{label}: median / {WORST.get(key, 'max')}")
        tables["diagnostics"] = print_table([*headers, "skipped non-finite", "runs blown up"], rows)
        print("\nblow-ups: " + ("none" if not blow_ups else "\n- " + "\n- ".join(blow_ups)))
    return {"by_env": result, "blow_ups": blow_ups}


def aggregate_curves(
    envs: list[str],
    names: list[str],
    by: dict,
    protos: dict[str, Protocol],
    specs: dict[str, EnvProtocol],
    normalised_envs: list[str],
    matrices: dict[str, np.ndarray],
    references: dict[str, float],
    reps: int,
) -> dict[str, Any]:
    """IQM of the return at each evaluation step per env, and of the normalised return over the envs against the
    share of the budget (the envs' grids differ in length, so each run's normalised curve is interpolated onto
    ``EVALUATIONS + 1`` shares)."""
    result: dict[str, Any] = {"per_env": {}, "normalised": None}
    for env in envs:
        grid = eval_grid(protos[env])
        result["per_env"][env] = {"steps": grid.tolist(), "by_variant": {}}
        for name in names:
            mine = by[(env, name)]
            if not mine:
                continue
            values = np.stack([curve_on_grid(r.curve, grid, protos[env].eval_every) for r in mine])
            point, low, high = iqm_curve([values], reps)
            result["per_env"][env]["by_variant"][name] = {"iqm": point.tolist(), "ci": [low.tolist(), high.tolist()]}
    if matrices:
        shares = np.linspace(0.0, 1.0, EVALUATIONS + 1)
        result["normalised"] = {"envs": normalised_envs, "budget_shares": shares.tolist(), "by_variant": {}}
        for name in matrices:
            columns = []
            for env in normalised_envs:
                random, budget = specs[env].random_return, protos[env].budget
                rows = []
                for r in by[(env, name)]:
                    score = (r.curve[:, 2] - random) / (references[env] - random)
                    row = np.interp(shares, r.curve[:, 0] / budget, score)
                    # no extrapolation past where an unfinished run stands
                    row[shares > r.curve[-1, 0] / budget + 1e-9] = np.nan
                    rows.append(row)
                columns.append(np.stack(rows))
            point, low, high = iqm_curve(columns, reps)
            result["normalised"]["by_variant"][name] = {"iqm": point.tolist(), "ci": [low.tolist(), high.tolist()]}
    return result


# --------------------------------------------------------------------------------------------------
# report: plots
# --------------------------------------------------------------------------------------------------
def plot(
    figure_name: str,
    out: Path,
    envs: list[str],
    names: list[str],
    specs: dict[str, EnvProtocol],
    by: dict,
    curves: dict[str, Any],
    matrices: dict[str, np.ndarray],
    aggregate: dict[str, Any],
    profiles: dict[str, Any] | None,
    diagnostics: bool,
) -> list[Path]:
    _, _, plot_utils = _rliable()
    import matplotlib.pyplot as plt
    import seaborn as sns

    colors = dict(zip(names, sns.color_palette("colorblind", n_colors=len(names)), strict=True))
    written = []

    # curves: IQM of the return per env, and of the normalised return over the envs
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
    written.append(_save(fig, out / f"study_{figure_name}_curves.png"))

    if aggregate:
        shown = list(aggregate)
        points = {n: np.array([aggregate[n]["iqm"], aggregate[n]["median"], aggregate[n]["mean"]]) for n in shown}
        cis = {n: np.array([aggregate[n]["iqm_ci"], aggregate[n]["median_ci"], aggregate[n]["mean_ci"]]).T for n in shown}
        fig, _ = plot_utils.plot_interval_estimates(
            points, cis, metric_names=["IQM", "median", "mean"], algorithms=shown, colors=colors,
            xlabel="normalised final return", subfigure_width=3.4, row_height=0.45, xlabel_y_coordinate=-0.25,
        )  # fmt: skip
        written.append(_save(fig, out / f"study_{figure_name}_final.png"))
    if profiles:
        fig, ax = plt.subplots(figsize=(6, 4))
        shown = list(profiles)
        plot_utils.plot_performance_profiles(
            {n: np.array(profiles[n]["profile"]) for n in shown}, PROFILE_TAUS,
            performance_profile_cis={n: np.array(profiles[n]["ci"]) for n in shown}, colors=colors, ax=ax,
            xlabel=r"normalised final return $\tau$", ylabel=r"share of runs above $\tau$", labelsize="medium",
            ticklabelsize="small", legend=True, legendsize="small",
        )  # fmt: skip
        fig.tight_layout()
        written.append(_save(fig, out / f"study_{figure_name}_profile.png"))
    if diagnostics:
        written.append(plot_diagnostics(figure_name, out, envs, names, by, colors))
    return written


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
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _versions() -> dict[str, str | None]:
    from importlib import metadata

    versions: dict[str, str | None] = {}
    for package in ("sb3-rpo", "stable-baselines3", "torch", "warp-lang", "newton", "gymnasium", "numpy", "rliable", "arch"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    return versions


def _sittings(root: Path) -> list[dict[str, Any]]:
    try:
        lines = (root / "sittings.jsonl").read_text().splitlines()
    except OSError:
        return []
    return [{k: v for k, v in json.loads(line).items() if k != "machine"} for line in lines if line.strip()]


def _clean(value: Any) -> Any:
    """JSON without NaN/Infinity literals: numpy to Python, inf to "inf", NaN to null."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=("run", "report", "random"))
    parser.add_argument("figure", choices=sorted(FIGURES))
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="instead of each env's default seeds")
    parser.add_argument("--envs", nargs="+", default=None, help="only these envs of the figure")
    parser.add_argument("--variants", nargs="+", default=None, help="only these variants of the figure")
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time (run)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands, run nothing (run)")
    parser.add_argument("--results", type=Path, default=STUDY, help="folder of the figures' runs")
    parser.add_argument("--out", type=Path, default=RESULTS, help="where report writes study_<figure>.json and PNGs")
    parser.add_argument("--reps", type=int, default=BOOTSTRAP_REPS, help="bootstrap replications (report)")
    parser.add_argument(
        "--budget-scale",
        type=float,
        default=1.0,
        help="scale every budget and cadence (smoke tests; needs --results other than the study's)",
    )
    parser.add_argument("--device", default="cpu", help="cpu or cuda:N: where the runs train (run)")
    args = parser.parse_args()
    args.results = args.results.resolve()
    args.out = args.out.resolve()
    if args.budget_scale != 1.0 and args.command == "run" and args.results == STUDY.resolve():
        parser.error("a scaled study is not the study: give it its own --results folder")
    if args.device != "cpu" and args.command == "run" and args.results == STUDY.resolve():
        parser.error("the study's runs are the CPU's: give runs on another device their own --results folder")
    if args.command == "run":
        run_figure(args)
    elif args.command == "report":
        report(args)
    else:
        random_returns(args)


if __name__ == "__main__":
    main()
