"""Summary of the proximal-update study (``benchmarks/run_proximal_study.sh``): return and proximality per variant.

    python -m benchmarks.proximal_summary [--results benchmarks/results/proximal] [--env WarpHopper-v0]

For every variant folder and seed: the last evaluation return and the mean of the last 3 evaluations (the report's
"final return"), and over the run's iterations (SB3's ``progress.csv``) the median of ``train/kl`` (KL(pi_old || pi)
after the epochs), of ``train/effective_sample_fraction`` (the share of samples inside the clip range) and of
``train/rho_max``. Writes ``benchmarks/results/proximal_<env>.json`` and ``.png`` (return vs env steps).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
from pathlib import Path

import numpy as np

from benchmarks.common import RESULTS, machine, print_table, progress_texts, write_json

FINAL_EVALUATIONS = 3


def column_median(rows: list[dict[str, str]], key: str) -> float:
    values = [float(row[key]) for row in rows if row.get(key) not in (None, "", "nan")]
    return float(np.median(values)) if values else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", type=Path, default=RESULTS / "proximal")
    parser.add_argument("--env", default="WarpHopper-v0")
    args = parser.parse_args()
    records, rows = [], []
    for curve_path in sorted(args.results.glob(f"*/{args.env}/*/curve.json")):
        variant, run = curve_path.parts[-4], curve_path.parent
        saved = json.loads(curve_path.read_text())
        curve = np.asarray(saved["curve"], dtype=float)
        progress = []
        for text in progress_texts(run):
            progress += list(csv.DictReader(io.StringIO(text)))
        record = {
            "variant": variant,
            "algo": saved["algo"],
            "seed": saved["seed"],
            "settings": saved["settings"],
            "env_steps": int(curve[-1, 0]),
            "last_return": float(curve[-1, 2]),
            "final_return": float(curve[-FINAL_EVALUATIONS:, 2].mean()),
            "kl_median": column_median(progress, "train/kl"),
            "effective_sample_fraction_median": column_median(progress, "train/effective_sample_fraction"),
            "rho_max_median": column_median(progress, "train/rho_max"),
            "curve": curve.tolist(),
        }
        records.append(record)
        rows.append([variant, saved["algo"].upper(), saved["seed"], f"{record['env_steps']:,}", f"{record['last_return']:.0f}",
                     f"{record['final_return']:.0f}", f"{record['kl_median']:.3f}",
                     f"{record['effective_sample_fraction_median']:.2f}", f"{record['rho_max_median']:.1f}"])  # fmt: skip
    headers = ["variant", "algo", "seed", "env steps", "last return", f"mean of last {FINAL_EVALUATIONS}",
               "median KL after epochs", "median share in clip", "median rho_max"]  # fmt: skip
    table = print_table(headers, rows)
    payload = {"machine": machine(), "env": args.env, "results": records, "table": table}
    print("wrote", write_json(f"proximal_{args.env}", payload))
    plot(args.env, records)


def plot(env_id: str, records: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    variants = sorted({record["variant"] for record in records})
    colours = dict(zip(variants, plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False))
    fig, ax = plt.subplots(figsize=(7, 4))
    labelled: set[str] = set()
    for record in records:
        curve = np.asarray(record["curve"])
        label = None if record["variant"] in labelled else record["variant"]
        labelled.add(record["variant"])
        ax.plot(curve[:, 0], curve[:, 2], color=colours[record["variant"]], marker="o", ms=3, label=label,
                linestyle="-" if record["seed"] % 2 == 0 else "--")  # fmt: skip
    ax.set_xlabel("env steps")
    ax.set_ylabel("evaluation return (8 deterministic episodes)")
    ax.set_title(f"{env_id}: proximal-update variants (solid: even seeds, dashed: odd)")
    ax.legend()
    fig.tight_layout()
    path = RESULTS / f"proximal_{env_id}.png"
    fig.savefig(path, dpi=110)
    print("wrote", path)


if __name__ == "__main__":
    main()
