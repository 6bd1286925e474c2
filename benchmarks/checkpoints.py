"""The unfinished study runs' checkpoints, carried from one session to the next on a git branch of their own.

A CPU session ends with runs half done. Their curves and logs are tracked on ``main``; their checkpoints (model and
optimizer state, a few MB per robot run) are transient: the next session resumes from them and the session after
needs other ones. Committed on ``main`` they would stay in its history forever, one copy per session. Here they live
on the branch ``study-checkpoints`` instead, one commit without a parent, replaced at every save (the previous one
becomes unreachable and git collects it)::

    python -m benchmarks.checkpoints save suite outliers     # at a session's end, after the runs are stopped
    python -m benchmarks.checkpoints restore                 # at the next one's start, before the runs go on
    python -m benchmarks.checkpoints list

``save`` packs each figure's unfinished runs (``benchmarks.gpu_suite.pack(..., models_only=True)``: their checkpoints
and per-update logs) into ``<figure>.tgz`` and commits those archives; ``restore`` unpacks every archive of the branch
into ``benchmarks/results/study``.
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
from pathlib import Path

from benchmarks.gpu_suite import pack, unpack

ROOT = Path(__file__).resolve().parents[1]
BRANCH = "study-checkpoints"
WORK = ROOT / "benchmarks" / "results" / "study"


def _git(repo: Path, *args: str, stdin: bytes | None = None) -> str:
    result = subprocess.run(["git", "-C", str(repo), *args], input=stdin, capture_output=True, check=True)
    return result.stdout.decode().strip()


def save(figures: list[str], work: Path = WORK, repo: Path = ROOT, branch: str = BRANCH, max_mb: float = 64.0) -> dict:
    """Pack the unfinished runs of ``figures`` under ``work`` and make them the one commit of ``branch``.

    :return: per figure the pack's counts (:func:`benchmarks.gpu_suite.pack`), and the commit
    """
    entries, packed = [], {}
    with tempfile.TemporaryDirectory() as folder:
        for figure in figures:
            archive = Path(folder) / f"{figure}.tgz"
            packed[figure] = pack(work, figure, archive, max_mb, models_only=True)
            # the archive, or the per-env parts pack() split it into (env ids start with "Warp")
            for part in sorted([*Path(folder).glob(f"{figure}.tgz"), *Path(folder).glob(f"{figure}_Warp*.tgz")]):
                blob = _git(repo, "hash-object", "-w", str(part))
                entries.append(f"100644 blob {blob}\t{part.name}")
    tree = _git(repo, "mktree", stdin=("\n".join(entries) + "\n").encode() if entries else b"")
    message = f"Checkpoints of the unfinished runs of {', '.join(figures)}"
    commit = _git(repo, "commit-tree", tree, "-m", message)
    _git(repo, "update-ref", f"refs/heads/{branch}", commit)
    return {"figures": packed, "commit": commit}


def archives(repo: Path = ROOT, branch: str = BRANCH) -> list[str]:
    """The archives on ``branch`` (none when it does not exist)."""
    exists = subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", "--quiet", branch], capture_output=True)
    if exists.returncode != 0:
        return []
    return [name for name in _git(repo, "ls-tree", "--name-only", branch).splitlines() if name.endswith(".tgz")]


def restore(work: Path = WORK, repo: Path = ROOT, branch: str = BRANCH) -> dict[str, int]:
    """Unpack every archive of ``branch`` under ``work``; returns the files extracted per archive."""
    extracted = {}
    with tempfile.TemporaryDirectory() as folder:
        for name in archives(repo, branch):
            path = Path(folder) / name
            path.write_bytes(subprocess.run(["git", "-C", str(repo), "show", f"{branch}:{name}"], capture_output=True,
                                            check=True).stdout)  # fmt: skip
            extracted[name] = unpack(path, work)
    return extracted


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=("save", "restore", "list"))
    parser.add_argument("figures", nargs="*", help="the figures whose unfinished runs to save (save)")
    parser.add_argument("--work", type=Path, default=WORK, help="the study's results folder")
    args = parser.parse_args()
    if args.command == "save":
        if not args.figures:
            parser.error("save needs the figures")
        result = save(args.figures, args.work)
        for figure, counts in result["figures"].items():
            print(f"{figure}: {counts['files']} files, {counts['packed_mb']:.1f} MB packed")
        print(f"{BRANCH} -> {result['commit'][:10]}")
    elif args.command == "restore":
        for name, count in restore(args.work).items():
            print(f"{name}: {count} files unpacked into {args.work}")
    else:
        for name in archives():
            print(name)


if __name__ == "__main__":
    main()
