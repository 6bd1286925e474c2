"""``run`` and ``random``: train a figure's unfinished runs, ``--jobs`` at a time, each a
``python -m benchmarks.locomotion_learning`` process; and the random policy's returns under the same evaluation."""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import machine, print_table
from benchmarks.locomotion_learning import final_return
from benchmarks.study.files import ROOT, figure_folder, git_state, is_finished, log_error, now, read_curve, relative
from benchmarks.study.protocol import (
    FIGURES,
    Protocol,
    Variant,
    device_memory_gb,
    grid_problems,
    protocol,
    selected,
    set_arguments,
    unavailable,
)


@dataclass(frozen=True)
class Job:
    """One ``benchmarks.locomotion_learning`` run of a figure: a variant on an env with a seed."""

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
        """The run's log, beside its folder (``<algo>_seed<seed>.log``): every sitting appends to it."""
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
        command = ["python", *(relative(part) for part in self.command()[1:])]
        return shlex.join(command) + " >> " + shlex.quote(relative(str(self.log))) + " 2>&1"


def run_figure(args: argparse.Namespace) -> None:
    """Train the figure's unfinished runs (``--dry-run``: print their commands), recording the sitting."""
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
    print(f"{args.figure}: {finished} runs finished, {len(jobs)} to run ({args.jobs} at a time) under {relative(str(root))}")
    for env_id in envs:
        proto = protocol(figure.spec(env_id), args.budget_scale)
        print(f"  {env_id}: budget {proto.budget:,}, evaluation every {proto.eval_every:,} ({proto.eval_episodes} episodes)")
    if args.dry_run:
        for job in jobs:
            state = "resume" if read_curve(job.folder) is not None else "new"
            error = log_error(job.log)
            print(f"[{state}{f'; its last sitting ended with {error}' if error else ''}] {job.shown()}")
        return
    if not jobs:
        return
    root.mkdir(parents=True, exist_ok=True)
    sitting = {
        "started": now(),
        "jobs": args.jobs,
        "budget_scale": args.budget_scale,
        "device": args.device,
        "device_memory_gb": args.device_memory_gb,
        "runs": [f"{job.variant.name}/{job.env_id}/{job.folder.name}" for job in jobs],
        "machine": machine(args.device),
        "git": git_state(),
    }
    with open(root / "sittings.jsonl", "a") as handle:
        handle.write(json.dumps(sitting) + "\n")
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    memory = {id(job): device_memory_gb(job.variant, job.env_id) for job in jobs}
    if args.device_memory_gb is not None:
        print(f"device memory: {args.device_memory_gb:.1f} GB; a run starts where its estimate fits (study.protocol)")
    began = time.perf_counter()
    waiting, running = list(jobs), {}
    pool = ThreadPoolExecutor(max_workers=args.jobs)
    done, requeued = 0, set()
    try:
        while waiting or running:
            for job in _to_start(waiting, list(running.values()), args.jobs, memory, args.device_memory_gb):
                waiting.remove(job)
                running[pool.submit(_execute, job, environment)] = job
            finished_now, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished_now:
                job = running.pop(future)
                code, seconds = future.result()
                saved = read_curve(job.folder)
                finished = is_finished(saved, job.proto.budget)
                if (
                    args.device_memory_gb is not None
                    and not finished
                    and _requeue_out_of_memory(job, log_error(job.log), memory, requeued)
                ):
                    waiting.insert(0, job)
                    print(
                        f"{job.variant.name} {job.env_id} seed {job.seed}: out of device memory after {seconds:.0f} s; "
                        f"requeued once, to start when {memory[id(job)]:.1f} GB fit",
                        flush=True,
                    )
                    continue
                done += 1
                if finished:
                    state = f"finished, final return {final_return(np.asarray(saved['curve'], dtype=float)):.1f}"
                elif saved:
                    state = f"STOPPED at {saved['curve'][-1][0]:,} steps (exit code {code}; see {relative(str(job.log))})"
                else:
                    state = f"FAILED (exit code {code}; see {relative(str(job.log))})"
                elapsed = (time.perf_counter() - began) / 60
                print(
                    f"[{done}/{len(jobs)}, {elapsed:.1f} min] {job.variant.name} {job.env_id} seed {job.seed}: {state} "
                    f"({seconds:.0f} s)",
                    flush=True,
                )
    except KeyboardInterrupt:
        # Ctrl-C reaches the runs too (one process group); the waiting ones are not started
        print("interrupted: no further runs start; the stopped ones resume from their last evaluation next time")
        pool.shutdown(wait=True, cancel_futures=True)
        raise SystemExit(130) from None
    pool.shutdown()


def _to_start(
    waiting: list[Job], running: list[Job], jobs: int, memory: dict[int, float], budget_gb: float | None
) -> list[Job]:
    """The waiting jobs to start now, in their order: up to ``jobs`` running, and within ``budget_gb`` of device memory
    by their estimates (``memory``, by ``id(job)``; a later, smaller job may start before an earlier one that does not
    fit). A job larger than the whole budget starts alone rather than never."""
    chosen: list[Job] = []
    used = sum(memory[id(job)] for job in running)
    for job in waiting:
        if len(running) + len(chosen) >= jobs:
            break
        if budget_gb is None or used + memory[id(job)] <= budget_gb or not (running or chosen):
            chosen.append(job)
            used += memory[id(job)]
    return chosen


#: an out-of-memory run is requeued once, its estimate grown by this factor: it starts again when that much is free
OUT_OF_MEMORY_GROWTH = 1.5


def _requeue_out_of_memory(job: Job, error: str | None, memory: dict[int, float], requeued: set[int]) -> bool:
    """Whether ``job``, stopped by ``error`` (its log's last exception), goes back to the queue: only where it ran out
    of device memory, and once. Its estimate in ``memory`` grows by :data:`OUT_OF_MEMORY_GROWTH`, so that it waits for
    the runs beside it to free more than the estimate that let it start (a job larger than the budget starts alone)."""
    if error is None or id(job) in requeued or not ("OutOfMemoryError" in error or "out of memory" in error.lower()):
        return False
    requeued.add(id(job))
    memory[id(job)] *= OUT_OF_MEMORY_GROWTH
    return True


def _execute(job: Job, environment: dict[str, str]) -> tuple[int, float]:
    """Run one job to its end, appending to its log; returns its exit code and seconds."""
    job.log.parent.mkdir(parents=True, exist_ok=True)
    began = time.perf_counter()
    with open(job.log, "a") as log:
        log.write(f"# {now()}: {shlex.join(job.command())}\n")
        log.flush()
        code = subprocess.run(job.command(), cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, env=environment).returncode
    return code, time.perf_counter() - began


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
