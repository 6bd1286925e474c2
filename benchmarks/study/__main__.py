"""The command line: ``python -m benchmarks.study run|report|random <figure> [options]`` (the package's docstring)."""

from __future__ import annotations

import argparse
from pathlib import Path

import benchmarks.study
from benchmarks.common import RESULTS
from benchmarks.study.files import STUDY
from benchmarks.study.protocol import BOOTSTRAP_REPS, FIGURES
from benchmarks.study.report import report
from benchmarks.study.run import random_returns, run_figure


def main() -> None:
    """Parse the command line and run its command."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.study",
        description=benchmarks.study.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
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
    parser.add_argument(
        "--device-memory-gb",
        type=float,
        default=None,
        help="start a run only where its estimated device memory fits beside the running ones' (run; default: no limit)",
    )
    args = parser.parse_args()
    args.results = args.results.resolve()
    args.out = args.out.resolve()
    if args.jobs < 1:
        parser.error(f"--jobs must be at least 1, got {args.jobs}")
    if args.device_memory_gb is not None and not args.device_memory_gb > 0:
        parser.error(f"--device-memory-gb must be positive, got {args.device_memory_gb}")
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
