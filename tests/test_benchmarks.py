"""The benchmarks package: its study's runs are started as ``python -m benchmarks.locomotion_learning`` from the root,
and its figures are written as PNGs of 256 colours that look the same as matplotlib's."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # a bare ``pytest`` puts ``tests/`` on ``sys.path``, not the root
    sys.path.insert(0, str(ROOT))

from benchmarks.common import save_figure, small_png  # noqa: E402
from benchmarks.study.files import STUDY, read_curve  # noqa: E402
from benchmarks.study.protocol import FIGURES, device_memory_gb, grid_problems, protocol, unavailable  # noqa: E402
from benchmarks.study.run import OUT_OF_MEMORY_GROWTH, Job, _requeue_out_of_memory, _to_start  # noqa: E402
from benchmarks.study.runs import Run  # noqa: E402
from benchmarks.study.tables import Selection, final_return_steps_table  # noqa: E402


def test_a_study_run_is_the_locomotion_module_run_from_the_root() -> None:
    figure = FIGURES["classic"]
    variant = figure.variants[0]
    job = Job(variant, "WarpPendulum-v0", 3, protocol(figure.spec("WarpPendulum-v0")), STUDY / "classic" / variant.name)
    assert job.command()[1:3] == ["-m", "benchmarks.locomotion_learning"]
    assert job.shown().startswith("python -m benchmarks.locomotion_learning --env WarpPendulum-v0 --algo rpo --seed 3 ")
    assert job.shown().endswith(" >> benchmarks/results/study/classic/rpo/WarpPendulum-v0/rpo_seed3.log 2>&1")


def test_the_gpu_suite_starts_the_runs_that_fit_the_device_memory_in_the_figures_order() -> None:
    # on an H100 twelve 4096-env runs at once ran out of memory (a Humanoid window ~30 GB, Ant's and the quadruped's
    # ~9 GB): the Humanoid's RPO goes first, then whatever fits beside it, in the figure's order
    figure = FIGURES["suite_gpu"]
    jobs = [Job(v, env, 0, protocol(figure.spec(env)), Path("unused")) for env in figure.envs for v in figure.variants]
    memory = {id(job): device_memory_gb(job.variant, job.env_id) for job in jobs}
    job = {(job.variant.name, job.env_id): job for job in jobs}
    gb = {key: memory[id(value)] for key, value in job.items()}
    assert 30 < gb["rpo", "WarpHumanoid-v0"] < 45 and 9 < gb["rpo", "WarpAnt-v0"] < 16 and gb["ppo", "WarpHumanoid-v0"] < 5
    budget = 67.7  # the script's default on an H100: 85% of its 80 GB

    def names(started: list[Job]) -> list[tuple[str, str]]:
        return [(j.variant.name, j.env_id) for j in started]

    started = _to_start(jobs, [], 12, memory, budget)
    assert names(started)[0] == ("rpo", "WarpHumanoid-v0") and ("shac", "WarpHumanoid-v0") not in names(started)
    assert ("rpo", "WarpAnt-v0") in names(started) and sum(memory[id(j)] for j in started) <= budget
    # a later, smaller run fills what an earlier one leaves: every PPO run starts beside the Humanoid's RPO
    assert {("ppo", env) for env in figure.envs} <= set(names(started))
    # once the Humanoid's RPO is done, its SHAC is the first to start
    rest = [j for j in jobs if all(j is not s for s in started)]
    after = _to_start(rest, [j for j in started if j is not job["rpo", "WarpHumanoid-v0"]], 12, memory, budget)
    assert names(after)[0] == ("shac", "WarpHumanoid-v0")
    # without a budget, the first twelve; a run larger than the whole budget starts alone rather than never
    assert _to_start(jobs, [], 12, memory, None) == jobs[:12]
    assert _to_start(jobs, [], 12, memory, 10.0) == [job["rpo", "WarpHumanoid-v0"]]
    assert _to_start(jobs[1:], [job["rpo", "WarpHumanoid-v0"]], 12, memory, 10.0) == []


def test_a_run_out_of_device_memory_is_requeued_once_with_a_larger_estimate() -> None:
    figure = FIGURES["suite_gpu"]
    ant, humanoid = (Job(figure.variants[0], env, 0, protocol(figure.spec(env)), Path("unused")) for env in (
        "WarpAnt-v0", "WarpHumanoid-v0"))  # fmt: skip
    memory = {id(ant): 12.0, id(humanoid): 40.0}
    requeued: set[int] = set()
    oom = "torch.OutOfMemoryError: CUDA out of memory. Tried to allocate 2.00 GiB"
    assert not _requeue_out_of_memory(ant, None, memory, requeued)  # ended without an exception
    assert not _requeue_out_of_memory(ant, "FloatingPointError: NaN in the actions", memory, requeued)
    assert memory[id(ant)] == 12.0 and not requeued
    assert _requeue_out_of_memory(ant, oom, memory, requeued)
    assert memory[id(ant)] == pytest.approx(12.0 * OUT_OF_MEMORY_GROWTH)
    # once only: a second failure stays failed, and so does its estimate
    assert not _requeue_out_of_memory(ant, oom, memory, requeued) and memory[id(ant)] == pytest.approx(18.0)
    # Warp's allocator says it in words; the grown estimate now waits for the Humanoid's run beside it to end
    assert _requeue_out_of_memory(humanoid, "RuntimeError: Failed to allocate: out of memory", memory, requeued)
    assert _to_start([ant], [humanoid], 12, memory, 67.7) == [] and _to_start([ant], [], 12, memory, 67.7) == [ant]


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_every_run_of_a_figure_can_start_and_stays_on_its_grid(name: str) -> None:
    # a variant whose YAML entry is missing, or whose rollout does not divide the budget or whose envs the evaluation
    # cadence, would only show when its run starts (hours into a study), or as curves off the common grid
    figure = FIGURES[name]
    problems = []
    for env_id in figure.envs:
        proto = protocol(figure.spec(env_id))
        for variant in figure.variants:
            why = unavailable(variant, env_id)
            found = [why] if why else grid_problems(variant, env_id, proto)
            problems += [f"{variant.name} on {env_id}: {problem}" for problem in found]
    assert problems == []


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_every_stored_run_of_a_figure_trained_with_the_settings_its_variant_gives_today(name: str) -> None:
    # a YAML entry changed after its runs, or a run folder moved under another variant, would put runs of other settings
    # into a figure without a sign; each run's curve.json records the settings it trained with (their repr)
    import inspect

    from benchmarks.locomotion_learning import ALGOS  # the classes the study's runs train
    from sb3_rpo.hyperparams import NOT_CONSTRUCTOR_KEYWORDS, shipped_entry

    figure = FIGURES[name]
    problems = []
    for variant in figure.variants:
        defaults = {key: repr(p.default) for key, p in inspect.signature(ALGOS[variant.algo].__init__).parameters.items()}
        for env_id, seeds in figure.envs.items():
            entry = shipped_entry(variant.algo, env_id, variant.overrides)
            # an entry leaving a key out trains with the constructor's default, which is what an older run recorded
            given = {key: repr(value) for key, value in entry.items() if key not in NOT_CONSTRUCTOR_KEYWORDS}
            expected = {**defaults, **given}
            for seed in seeds:
                saved = read_curve(STUDY / name / variant.name / env_id / f"{variant.algo}_seed{seed}")
                if saved is None:
                    continue
                recorded = {**defaults, **saved["settings"]}
                differ = sorted(key for key in expected.keys() | recorded.keys() if expected.get(key) != recorded.get(key))
                where = f"{variant.name}/{env_id}/seed {seed}"
                problems += [f"{where}: {key} {recorded.get(key)} != {expected.get(key)}" for key in differ]
                if saved["n_envs"] != entry["n_envs"]:
                    problems.append(f"{where}: n_envs {saved['n_envs']} != {entry['n_envs']}")
    assert problems == []


def test_steps_to_a_variants_final_return_are_its_own_against_the_baselines() -> None:
    figure = FIGURES["suite"]
    variants = [v for v in figure.variants if v.name in ("rpo", "shac")]
    steps = np.arange(8) * 1000.0

    def run(name: str, returns: list[float]) -> Run:
        curve = np.stack([steps, steps / 100, np.array(returns), np.full(8, 1000.0)], axis=1)
        return Run(name, "WarpAnt-v0", 0, Path("."), {}, curve, True)

    # SHAC ends at 3000 (its last 3 evaluations), first there at 4000 steps; RPO passes 3000 at 2000 steps and stays
    runs = [
        run("rpo", [0, 1000, 3500, 3600, 3700, 3800, 3900, 4000]),
        run("shac", [0, 500, 1000, 2000, 3000, 3000, 3000, 3000]),
    ]
    spec = figure.spec("WarpAnt-v0")
    sel = Selection("suite", figure, ["WarpAnt-v0"], variants, runs, {"WarpAnt-v0": spec}, {"WarpAnt-v0": protocol(spec)}, 50)
    tables: dict[str, str] = {}
    out = final_return_steps_table(sel, tables)["WarpAnt-v0"]["shac"]
    assert out["target"] == 3000.0
    for criterion in ("first", "sustained"):
        assert out[criterion]["steps"] == [4000.0] and out[criterion]["rpo_steps"] == [2000.0]
        assert out[criterion]["ratio"] == 2.0
    assert "WarpAnt-v0" in tables["steps_to_final_return"] and "3000.0" in tables["steps_to_final_return"]


def test_a_figure_is_written_with_a_palette_that_keeps_its_look(tmp_path: Path) -> None:
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    fig, ax = plt.subplots(figsize=(4, 3))
    steps = np.linspace(0, 1, 50)
    for k in range(4):
        ax.plot(steps, np.sin(steps * (k + 1)), marker=".")
        ax.fill_between(steps, np.sin(steps * (k + 1)) - 0.1, np.sin(steps * (k + 1)) + 0.1, alpha=0.2)
    full = io.BytesIO()
    fig.savefig(full, format="png", dpi=80)
    path = save_figure(fig, tmp_path / "figure.png", dpi=80)
    plt.close(fig)
    small = Image.open(path)
    assert small.mode == "P" and len(path.read_bytes()) < len(full.getvalue())
    original = np.asarray(Image.open(io.BytesIO(full.getvalue())).convert("RGB"), dtype=float)
    error = np.abs(np.asarray(small.convert("RGB"), dtype=float) - original).max(axis=2)
    # a shade here and there, on antialiased edges (the study's figures: a mean of 0.5-0.8 levels, 0.7% above 16)
    assert error.mean() < 2 and (error > 32).mean() < 0.01

    # a PNG with transparency keeps it: a palette would lose the alpha channel
    clear = io.BytesIO()
    Image.new("RGBA", (8, 8), (255, 0, 0, 0)).save(clear, format="png")
    assert small_png(clear.getvalue()) == clear.getvalue()
