"""Record, and compare against a recording, the outputs of a fixed set of ``sb3-r2`` commands: a refactor's check that
the command line still does exactly what it did (packings, rewards, tours, messages, exit codes).

Example (record at the base commit, then compare after each change)::

    nice -n 5 .venv/bin/python benchmarks/cli_golden.py record runs/golden-base
    nice -n 5 .venv/bin/python benchmarks/cli_golden.py compare runs/golden-base

Every command runs in a process of its own (``python -m sb3_r2``) on one thread (``OMP_NUM_THREADS=1`` and the like:
``sb3-r2 solve`` has no thread flag, and the search pins torch to one thread itself), in a fresh temporary folder
that holds the tiny instance sets the ``generate`` commands wrote. What is kept of each, in ``FOLDER/NAME/``: the
command line (``cmd``), ``stdout``, ``stderr``, the exit code (``rc``) and every file the command wrote
(``files/``), with the temporary folder's path replaced by ``<TMP>`` and the measured times masked (``"seconds"``
of a solutions file, ``... s per instance`` of a summary line). ``compare`` records into a temporary folder and
reports every file that differs, byte for byte; it exits 1 on a difference.
"""

from __future__ import annotations

import argparse
import filecmp
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

#: ``(name, arguments)``; the ``gen-*`` commands run first and write the sets the others read
GENERATE: list[tuple[str, list[str]]] = [
    ("gen-2d", ["generate", "--dim", "2", "--n-items", "6", "--count", "2", "--seed", "3", "--out", "i2.json"]),
    ("gen-3d", ["generate", "--dim", "3", "--n-items", "5", "--count", "2", "--seed", "4", "--out", "i3.json"]),
    (
        "gen-2d-uniform",
        ["generate", "--dim", "2", "--n-items", "5", "--count", "2", "--generator", "uniform", "--edge-min", "2"]
        + ["--edge-max", "6", "--out", "u2.json"],
    ),
    ("gen-3d-10", ["generate", "--dim", "3", "--n-items", "10", "--count", "1", "--seed", "6", "--out", "j3.json"]),
    ("gen-tsp", ["generate", "--problem", "tsp", "--n-items", "7", "--count", "2", "--seed", "5", "--out", "t.json"]),
]


def _bp(name: str, inst: str, method: str, *extra: str) -> tuple[str, list[str]]:
    return name, ["solve", "--method", method, "--instances", inst, "--out", f"{name}.json", "--quiet", *extra]


#: the solve commands of both bin-packing dimensions and the TSP, and a few refused flags
SOLVE: list[tuple[str, list[str]]] = [
    *(
        cmd
        for d, inst in (("2d", "i2.json"), ("3d", "i3.json"))
        for cmd in (
            _bp(f"{d}-lego", inst, "lego"),
            _bp(f"{d}-ep", inst, "ep"),
            _bp(f"{d}-mcts", inst, "mcts", "--simulations", "6"),
            _bp(f"{d}-r2", inst, "r2"),
            _bp(f"{d}-r2-sim", inst, "r2", "--simulations", "12"),
            _bp(f"{d}-r2-nomix", inst, "r2", "--rollout-mix", "0"),
            _bp(f"{d}-r2-mix", inst, "r2", "--rollout-mix", "0.3", "--simulations", "10"),
            _bp(f"{d}-r2-rollout", inst, "r2", "--rollout", "ep-contact", "--simulations", "10"),
            _bp(f"{d}-r2-gumbel", inst, "r2", "--search", "gumbel"),
            _bp(f"{d}-r2-gumbel-m", inst, "r2", "--search", "gumbel", "--simulations", "8", "--max-considered-actions", "4"),
            _bp(f"{d}-r2-puct-noinc", inst, "r2", "--search", "puct", "--rollout-mix", "0", "--no-incumbent"),
            _bp(f"{d}-r2-trees", inst, "r2", "--trees", "2", "--simulations", "10"),
            _bp(f"{d}-r2-net", inst, "r2-net"),
        )
    ),
    _bp("2d-r2-guillotine-bssf", "i2.json", "r2", "--rollout", "guillotine-bssf", "--simulations", "10"),
    _bp("2d-r2-portfolio", "i2.json", "r2", "--rollout", "portfolio", "--simulations", "6"),
    _bp("2d-uniform-r2", "u2.json", "r2", "--simulations", "10"),
    _bp("3d10-r2", "j3.json", "r2", "--simulations", "16"),
    _bp("3d10-r2-nomix", "j3.json", "r2", "--rollout-mix", "0", "--simulations", "24"),
    _bp("3d10-r2-gumbel", "j3.json", "r2", "--search", "gumbel", "--simulations", "16", "--rollout-mix", "0.5"),
    _bp("tsp-nearest", "t.json", "nearest"),
    _bp("tsp-2opt", "t.json", "2opt"),
    _bp("tsp-mcts", "t.json", "mcts", "--simulations", "6"),
    _bp("tsp-r2", "t.json", "r2"),
    _bp("tsp-r2-puct", "t.json", "r2", "--search", "puct", "--simulations", "6"),
    _bp("tsp-r2-mix", "t.json", "r2", "--rollout-mix", "0.5", "--simulations", "4"),
    _bp("tsp-r2-net", "t.json", "r2-net"),
    # refused flags: one line on stderr, exit 2
    _bp("err-rollout-3d", "i3.json", "r2", "--rollout", "guillotine"),
    _bp("err-search-ep", "i2.json", "ep", "--search", "gumbel"),
    _bp("err-rollout-nomix", "i2.json", "r2", "--rollout", "ep", "--rollout-mix", "0"),
    _bp("err-mix-range", "i2.json", "r2", "--rollout-mix", "1.5"),
    _bp("err-simulations", "i2.json", "r2", "--simulations", "0"),
    _bp("err-m-puct", "i2.json", "r2", "--search", "puct", "--max-considered-actions", "4"),
    _bp("err-tsp-jobs", "t.json", "r2", "--jobs", "2"),
    _bp("err-tsp-method", "t.json", "lego"),
]

COMMANDS = GENERATE + SOLVE

_ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
_SECONDS = re.compile(rb'"seconds": [0-9.eE+-]+')
_PER_INSTANCE = re.compile(rb"[0-9.]+ s per instance")


def mask(data: bytes, tmp: str) -> bytes:
    """``data`` with the temporary folder's path and the measured times replaced by fixed marks."""
    data = data.replace(os.fsencode(tmp), b"<TMP>")
    data = _SECONDS.sub(b'"seconds": <T>', data)
    return _PER_INSTANCE.sub(b"<T> s per instance", data)


def record(folder: Path, names: Sequence[str] | None = None, *, python: str = sys.executable) -> None:
    """Run the commands (those named in ``names`` and the ``generate`` ones; all by default) into ``folder``."""
    if folder.exists():
        raise SystemExit(f"cli_golden: {folder} exists; remove it or name another folder")
    wanted = None if names is None else set(names)
    env = {**os.environ, **_ONE_THREAD, "PYTHONHASHSEED": "0", "COLUMNS": "120"}
    tmp_parent = tempfile.mkdtemp(prefix="cli-golden-")
    try:
        tmp = os.path.join(tmp_parent, "work")
        os.mkdir(tmp)
        staging = Path(tmp_parent) / "out"
        for name, args in COMMANDS:
            if wanted is not None and name not in wanted and not name.startswith("gen-"):
                continue
            before = set(os.listdir(tmp))
            proc = subprocess.run([python, "-m", "sb3_r2", *args], cwd=tmp, env=env, capture_output=True)
            out = staging / name
            (out / "files").mkdir(parents=True)
            (out / "cmd").write_text("sb3-r2 " + " ".join(args) + "\n", encoding="utf-8")
            (out / "stdout").write_bytes(mask(proc.stdout, tmp))
            (out / "stderr").write_bytes(mask(proc.stderr, tmp))
            (out / "rc").write_text(f"{proc.returncode}\n", encoding="utf-8")
            for f in sorted(set(os.listdir(tmp)) - before):
                (out / "files" / f).write_bytes(mask(Path(tmp, f).read_bytes(), tmp))
            print(f"{name}: rc {proc.returncode}", file=sys.stderr)
        folder.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(staging, folder)  # only a complete recording gets the folder's name
    finally:
        shutil.rmtree(tmp_parent, ignore_errors=True)


def differences(a: Path, b: Path) -> list[str]:
    """The relative paths of the files that differ between two recordings, or that only one of them has."""
    out: list[str] = []

    def walk(cmp: filecmp.dircmp, prefix: str) -> None:
        out.extend(f"{prefix}{n} (only in {cmp.left})" for n in cmp.left_only)
        out.extend(f"{prefix}{n} (only in {cmp.right})" for n in cmp.right_only)
        _, mismatch, errors = filecmp.cmpfiles(cmp.left, cmp.right, cmp.common_files, shallow=False)
        out.extend(f"{prefix}{n}" for n in mismatch + errors)
        for sub, c in sorted(cmp.subdirs.items()):
            walk(c, f"{prefix}{sub}/")

    walk(filecmp.dircmp(a, b), "")
    return sorted(out)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("action", choices=("record", "compare"))
    p.add_argument("folder", type=Path, help="the recording to write (record) or to compare against (compare)")
    p.add_argument("--only", nargs="+", default=None, metavar="NAME", help="these commands only (and the generate ones)")
    args = p.parse_args(argv)
    if args.action == "record":
        record(args.folder, args.only)
        return 0
    with tempfile.TemporaryDirectory(prefix="cli-golden-now-") as d:
        now = Path(d) / "now"
        record(now, args.only)
        base = args.folder
        if args.only is not None:
            keep = {n for n, _ in COMMANDS if n in args.only or n.startswith("gen-")}
            diff = [x for n in sorted(keep) for x in differences(base / n, now / n)]
        else:
            diff = differences(base, now)
        for line in diff:
            print(f"differs: {line}")
        print(f"{len(diff)} difference(s) against {base}")
        return 1 if diff else 0


if __name__ == "__main__":
    raise SystemExit(main())
