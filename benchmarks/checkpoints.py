"""The unfinished study runs' checkpoints, carried from one session to the next in a folder of ``main``.

A CPU session ends with runs half done. Their curves and logs are tracked; their checkpoints (model and optimizer
state, a few MB per robot run) are transient: the next session resumes from them and the session after needs other
ones. They live in :data:`STORE` (``benchmarks/results/checkpoints``), one archive per figure, and every save replaces
the folder's contents, so the tree holds only the last session's and a figure whose runs all finished leaves nothing
there. (They travelled on a branch of their own before, which kept them out of ``main``'s history, but a new session's
checkout brings ``main`` alone: the branch did not reach the next session, and with it went 589,824 steps of a run.)
Each session's archives stay in ``main``'s history, a few MB each::

    python -m benchmarks.checkpoints save suite outliers     # at a session's end, after the runs are stopped; commit
    python -m benchmarks.checkpoints restore                 # at the next one's start, before the runs go on
    python -m benchmarks.checkpoints list

``save`` packs each figure's unfinished runs (``benchmarks.gpu_suite.pack(..., models_only=True)``: their checkpoints
and per-update logs) into ``<figure>.tgz`` (split by env, ``<figure>_<env>.tgz``, where one would exceed ``max_mb``);
``restore`` unpacks every archive of the folder into ``benchmarks/results/study``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks.gpu_suite import pack, unpack

ROOT = Path(__file__).resolve().parents[1]
STORE = ROOT / "benchmarks" / "results" / "checkpoints"
WORK = ROOT / "benchmarks" / "results" / "study"


def archives(store: Path = STORE) -> list[Path]:
    """The archives in ``store`` (none when it does not exist)."""
    return sorted(store.glob("*.tgz")) if store.is_dir() else []


def save(figures: list[str], work: Path = WORK, store: Path = STORE, max_mb: float = 64.0) -> dict[str, dict]:
    """Replace the archives in ``store`` with those of the unfinished runs of ``figures`` under ``work``.

    :return: per figure the pack's counts (:func:`benchmarks.gpu_suite.pack`)
    """
    for old in archives(store):
        old.unlink()
    store.mkdir(parents=True, exist_ok=True)
    packed = {}
    for figure in figures:
        packed[figure] = pack(work, figure, store / f"{figure}.tgz", max_mb, models_only=True)
        if not packed[figure]["files"]:
            (store / f"{figure}.tgz").unlink()  # every run of the figure finished: nothing to carry
    if not archives(store):
        store.rmdir()
    return packed


def restore(work: Path = WORK, store: Path = STORE) -> dict[str, int]:
    """Unpack every archive of ``store`` under ``work``; returns the files extracted per archive."""
    return {path.name: unpack(path, work) for path in archives(store)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=("save", "restore", "list"))
    parser.add_argument("figures", nargs="*", help="the figures whose unfinished runs to save (save)")
    parser.add_argument("--work", type=Path, default=WORK, help="the study's results folder")
    parser.add_argument("--store", type=Path, default=STORE, help="the archives' folder")
    args = parser.parse_args()
    if args.command == "save":
        if not args.figures:
            parser.error("save needs the figures")
        for figure, counts in save(args.figures, args.work, args.store).items():
            print(f"{figure}: {counts['files']} files, {counts['packed_mb']:.1f} MB packed")
        print(f"{args.store}: {', '.join(path.name for path in archives(args.store)) or 'empty'}; commit it")
    elif args.command == "restore":
        for name, count in restore(args.work, args.store).items():
            print(f"{name}: {count} files unpacked into {args.work}")
    else:
        for path in archives(args.store):
            print(f"{path.name}  {path.stat().st_size / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
