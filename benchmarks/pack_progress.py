"""Move the finished runs' per-update logs (SB3's ``progress*.csv``) under ``benchmarks/results/`` into one archive.

    python -m benchmarks.pack_progress            # pack, then delete the loose files it packed
    python -m benchmarks.pack_progress --keep     # pack, keep the loose files

The logs are most of the results' bytes (8.2 MB of 15 MB before they were packed) and compress threefold (to 2.6 MB); the
readers (``benchmarks.study report``, ``benchmarks.proximal_summary``) find a run's packed logs where none lie beside it
(``common.progress_texts``). Files already in :data:`common.PROGRESS_ARCHIVE` stay, a loose file of the same path
replaces its packed copy. A run whose ``curve.json`` says it is unfinished is left alone: it is still writing its log
(or will resume and write the next). The archive is written the same way for the same files (sorted, no times or
owners), so packing again without changes gives the same bytes.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import tarfile
from pathlib import Path

from benchmarks.common import PROGRESS_ARCHIVE, RESULTS, packed_progress


def _unfinished(run: Path) -> bool:
    try:
        return not json.loads((run / "curve.json").read_text()).get("finished")
    except FileNotFoundError:
        return False
    except json.JSONDecodeError:  # being written right now
        return True


#: figures whose per-update logs are not kept: their reports keep what they read from them (the diagnostics are the
#: stability figure's), and the logs would more than double the archive
NOT_KEPT = ("study/classic", "study/ablation")


def loose_logs(results: Path) -> list[Path]:
    """The finished runs' ``progress*.csv`` files under ``results`` (links to other folders not followed), but those of
    :data:`NOT_KEPT`."""
    found = []
    for folder, _, names in os.walk(results):
        run = Path(folder)
        if any(run.relative_to(results).as_posix().startswith(prefix) for prefix in NOT_KEPT):
            continue
        logs = [run / name for name in names if name.startswith("progress") and name.endswith(".csv")]
        if logs and not _unfinished(run):
            found += logs
    return sorted(found)


def write_archive(texts: dict[str, str], archive: Path) -> None:
    partial = archive.with_name(archive.name + ".partial")
    with tarfile.open(partial, "w:xz", preset=9) as tar:
        for name in sorted(texts):
            data = texts[name].encode()
            info = tarfile.TarInfo(name)
            info.size, info.mode = len(data), 0o644
            tar.addfile(info, io.BytesIO(data))
    os.replace(partial, archive)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--keep", action="store_true", help="keep the loose files")
    args = parser.parse_args()
    logs = loose_logs(RESULTS)
    texts = {name: text for name, text in packed_progress().items() if not name.startswith(NOT_KEPT)}
    texts.update({str(path.relative_to(RESULTS)): path.read_text() for path in logs})
    write_archive(texts, PROGRESS_ARCHIVE)
    raw = sum(len(text.encode()) for text in texts.values())
    print(
        f"{PROGRESS_ARCHIVE.relative_to(RESULTS.parent.parent)}: {len(texts)} logs, {raw / 2**20:.1f} MB in "
        f"{PROGRESS_ARCHIVE.stat().st_size / 2**20:.1f} MB ({len(logs)} loose files packed)"
    )
    if not args.keep:
        for path in logs:
            path.unlink()


if __name__ == "__main__":
    main()
