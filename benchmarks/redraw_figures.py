"""Redraw the box plots in docs/figures from the per-instance rows stored in docs/results, solving nothing.

The figures and the CSV files they are drawn from (the runs are listed in docs/results.md, "How the figures were
produced"):

- ``boxplot_{2,3}d_10_items.png``: run A, ``benchmark_10_items.csv``;
- ``boxplot_{2,3}d_20_50_items.png``: run E, ``benchmark_20_50_items_earlier.csv``;
- ``boxplot_{2,3}d_full_size.png``: ``bench-full``'s rows, runs A and G (``benchmark_10_items.csv`` and
  ``benchmark_full_size.csv``);
- ``side30_{2,3}d.png``: ``benchmarks/side30.py``'s rows, ``side30.csv``.

Each is drawn as the command that wrote it draws it (``sb3-r2 benchmark``'s ``write_figures``, ``side30.py
--figures``: methods in the order of their first row). The packing pictures (``packings_{2,3}d.png``,
``side30_packings.png``) need the runs' solution files, which are not stored: ``side30.py --out DIR --figures
docs/figures`` redraws them from a run's folder.

Example::

    python benchmarks/redraw_figures.py                      # docs/results -> docs/figures
    python benchmarks/redraw_figures.py --out /tmp/figures   # elsewhere
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: figure stem -> (CSV files in docs/results, title format, width_per_box, margin) as their commands draw them
FIGURES: dict[str, tuple[list[str], str, float, float]] = {
    "boxplot_{d}d_10_items": (["benchmark_10_items.csv"], "{d}D bin packing", 1.6, 2.0),
    "boxplot_{d}d_20_50_items": (["benchmark_20_50_items_earlier.csv"], "{d}D bin packing", 1.6, 2.0),
    "boxplot_{d}d_full_size": (["benchmark_10_items.csv", "benchmark_full_size.csv"], "{d}D bin packing", 1.6, 2.0),
    "side30_{d}d": (["side30.csv"], "{d}D bin packing, side 30", 1.4, 2.5),
}


def read_rows(path: str | os.PathLike) -> list[dict]:
    """Per-instance rows of a results CSV (``dim, n_items, method, instance, reward, ...``), numbers as numbers."""
    with open(path, newline="") as f:
        return [
            {**r, "dim": int(r["dim"]), "n_items": int(r["n_items"]), "reward": float(r["reward"])} for r in csv.DictReader(f)
        ]


def redraw(results: str | os.PathLike, out: str | os.PathLike) -> list[str]:
    """Draw every figure of :data:`FIGURES` from ``results``' CSV files into ``out``; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    from sb3_r2.experiments.figures import box_plot

    os.makedirs(out, exist_ok=True)
    written = []
    for stem, (files, title, width_per_box, margin) in FIGURES.items():
        rows = [r for name in files for r in read_rows(Path(results) / name)]
        for d in sorted({r["dim"] for r in rows}):
            mine = [r for r in rows if r["dim"] == d]
            sizes = sorted({r["n_items"] for r in mine})
            methods = list(dict.fromkeys(r["method"] for r in mine))
            path = os.path.join(out, stem.format(d=d) + ".png")
            box_plot(path, mine, d, sizes, methods, title=title.format(d=d), width_per_box=width_per_box, margin=margin)
            written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", default=str(ROOT / "docs" / "results"), help="folder of the CSV files (default: docs/results)")
    p.add_argument("--out", default=str(ROOT / "docs" / "figures"), help="folder for the figures (default: docs/figures)")
    args = p.parse_args(argv)
    for path in redraw(args.results, args.out):
        print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
