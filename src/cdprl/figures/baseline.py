"""Figure-match check against committed baselines, and the command that regenerates them ("bless").

Three layers (docs/design.md §4.5):

1. **Data** (primary gate): every figure/table data file of a run (``figures/*.csv``, ``figures/*.json``
   without ``*.prov.json``, ``tables/*.csv``) against ``<baseline>/<same path>``: same header/keys and
   strings, numbers within ``rtol = 1e-6, atol = 1e-9``.
2. **Image**: ``figures/*.png`` by RMS over pixels with :func:`matplotlib.testing.compare.compare_images`
   (``tol = 2``); the actual image is copied to a scratch folder first, so the ``*-failed-diff.png`` lands
   there, never in ``results/``. Skipped when matplotlib or FreeType differ from ``versions.json``.
3. A missing or extra data file fails.

A table with a ``terminated`` column (``k/n`` terminated episodes) that its baseline lacks matches when
every row reads ``0/n``, and fails naming the first row with a terminated episode.

Command line::

    python -m cdprl.figures.baseline check RUN_OUTDIR [--baseline tests/baseline/ci] [--diff-dir DIR]
    python -m cdprl.figures.baseline bless RUN_OUTDIR [--baseline tests/baseline/ci] [--only GLOB ...]

``--only`` blesses just the run's files matching the globs (relative paths, e.g. ``'*generalisation*'``):
they are added or replaced, every other baseline file is left as it is; the recorded versions must equal
the current ones (the images would otherwise be blessed against other pixels).

``make bless`` runs the CI profile (``config/ci.yaml``) and then ``bless results/ci``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cdprl.io import atomic_path, write_text_atomic

__all__ = [
    "ATOL",
    "BASELINE",
    "IMAGE_TOL",
    "RTOL",
    "Report",
    "bless",
    "check",
    "data_files",
    "image_files",
    "versions",
]

BASELINE = Path("tests/baseline/ci")
RTOL, ATOL, IMAGE_TOL = 1e-6, 1e-9, 2.0
VERSIONS = "versions.json"
TERMINATED = "terminated"  # tables' count of terminated episodes (k/n), newer than some baselines


def versions() -> dict[str, str]:
    """The versions that decide pixel output: matplotlib and its FreeType."""
    import matplotlib
    from matplotlib import ft2font

    return {"matplotlib": matplotlib.__version__, "freetype": str(ft2font.__freetype_version__)}


def data_files(outdir: str | os.PathLike) -> list[str]:
    """Figure and table data files of a run, relative to ``outdir``, sorted."""
    root = Path(outdir)
    out = [*root.glob("figures/*.csv"), *root.glob("figures/*.json"), *root.glob("tables/*.csv")]
    return sorted(str(p.relative_to(root)) for p in out if not p.name.endswith(".prov.json"))


def image_files(outdir: str | os.PathLike) -> list[str]:
    root = Path(outdir)
    return sorted(str(p.relative_to(root)) for p in root.glob("figures/*.png"))


@dataclass
class Report:
    """Outcome of :func:`check`: failures (one line each) and notes (skips)."""

    failures: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    compared: int = 0

    @property
    def ok(self) -> bool:
        return not self.failures


def _num(s: str) -> float | None:
    try:
        return float(s)
    except ValueError:
        return None


def _none_terminated(a: list[list[str]], b: list[list[str]]) -> tuple[list[list[str]], str | None]:
    """A run's table with a ``terminated`` column (``k/n`` episodes) that its baseline predates: the
    table without it when every row reads ``0/n`` (what the baseline's numbers mean), else a failure."""
    if not a or not b or TERMINATED not in a[0] or TERMINATED in b[0]:
        return a, None
    j = a[0].index(TERMINATED)
    for i, row in enumerate(a[1:], start=2):
        if j < len(row) and not row[j].startswith("0/"):
            return a, f"line {i} column {TERMINATED}: {row[j]} episodes terminated (baseline: none)"
    return [r[:j] + r[j + 1 :] for r in a], None


def _compare_csv(got: Path, exp: Path) -> str | None:
    with open(got, newline="") as f:
        a = list(csv.reader(f))
    with open(exp, newline="") as f:
        b = list(csv.reader(f))
    a, msg = _none_terminated(a, b)
    if msg:
        return msg
    if not a or not b or a[0] != b[0]:
        return f"header {a[:1]} != baseline {b[:1]}"
    if len(a) != len(b):
        return f"{len(a) - 1} rows != baseline {len(b) - 1}"
    worst: tuple[float, str] = (0.0, "")
    for i, (ra, rb) in enumerate(zip(a[1:], b[1:], strict=True), start=2):
        if len(ra) != len(rb):
            return f"line {i}: {len(ra)} cells != baseline {len(rb)}"
        for col, x, y in zip(a[0], ra, rb, strict=True):
            fx, fy = _num(x), _num(y)
            if fx is None or fy is None:
                if x != y:
                    return f"line {i} column {col}: {x!r} != baseline {y!r}"
                continue
            if math.isnan(fx) and math.isnan(fy):
                continue
            if not abs(fx - fy) <= ATOL + RTOL * abs(fy):
                rel = abs(fx - fy) / max(abs(fy), 1e-300)
                if rel > worst[0] or not worst[1]:
                    worst = (rel, f"line {i} column {col}: {x} != baseline {y} (rel. diff {rel:.3g})")
    return worst[1] or None


def _flat(o: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(o, dict):
        out: dict[str, Any] = {}
        for k in sorted(o):
            out.update(_flat(o[k], f"{prefix}{k}."))
        return out
    if isinstance(o, list):
        out = {}
        for k, v in enumerate(o):
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix.rstrip("."): o}


def _compare_json(got: Path, exp: Path) -> str | None:
    a, b = _flat(json.loads(got.read_text())), _flat(json.loads(exp.read_text()))
    if set(a) != set(b):
        return f"keys differ: {sorted(set(a) ^ set(b))[:5]}"
    for k in sorted(a):
        x, y = a[k], b[k]
        if isinstance(x, (int, float)) and isinstance(y, (int, float)) and not isinstance(x, bool):
            if not np.isclose(x, y, rtol=RTOL, atol=ATOL, equal_nan=True):
                return f"{k}: {x} != baseline {y}"
        elif x != y:
            return f"{k}: {x!r} != baseline {y!r}"
    return None


def check(
    outdir: str | os.PathLike,
    baseline: str | os.PathLike = BASELINE,
    diff_dir: str | os.PathLike | None = None,
) -> Report:
    """Compare a run's figure data and images with ``baseline``; diff images go to ``diff_dir`` (tmp)."""
    from matplotlib.testing.compare import compare_images

    run, base = Path(outdir), Path(baseline)
    rep = Report()
    got, exp = set(data_files(run)), set(data_files(base))
    for rel in sorted(exp - got):
        rep.failures.append(f"{rel}: missing from the run (baseline has it)")
    for rel in sorted(got - exp):
        rep.failures.append(f"{rel}: not in the baseline {base} (bless it?)")
    for rel in sorted(got & exp):
        cmp = _compare_json if rel.endswith(".json") else _compare_csv
        msg = cmp(run / rel, base / rel)
        rep.compared += 1
        if msg:
            rep.failures.append(f"{rel}: {msg}")
    vfile = base / VERSIONS
    recorded = json.loads(vfile.read_text()) if vfile.is_file() else None
    now = versions()
    if recorded != now:
        rep.notes.append(f"images skipped: versions {now} != recorded {recorded} ({vfile})")
        return rep
    scratch = Path(diff_dir) if diff_dir else Path(tempfile.mkdtemp(prefix="cdprl-figdiff-"))
    scratch.mkdir(parents=True, exist_ok=True)
    imgs_run, imgs_base = set(image_files(run)), set(image_files(base))
    for rel in sorted(imgs_base - imgs_run):
        rep.failures.append(f"{rel}: image missing from the run")
    for rel in sorted(imgs_run & imgs_base):
        actual = scratch / Path(rel).name
        shutil.copyfile(run / rel, actual)
        res = compare_images(str(base / rel), str(actual), tol=IMAGE_TOL)
        rep.compared += 1
        if res is not None:
            diff = actual.with_name(actual.stem + "-failed-diff.png")
            rep.failures.append(f"{rel}: image differs (RMS > {IMAGE_TOL}); diff image {diff}")
    return rep


def bless(
    outdir: str | os.PathLike, baseline: str | os.PathLike = BASELINE, only: list[str] | None = None
) -> list[str]:
    """Replace ``baseline`` by the data files and PNGs of run ``outdir`` plus ``versions.json``; with
    ``only`` (globs on the relative paths), add or replace just the matching files."""
    from fnmatch import fnmatch

    run, base = Path(outdir), Path(baseline)
    files = data_files(run) + image_files(run)
    if only:
        files = [f for f in files if any(fnmatch(f, g) for g in only)]
        if not files:
            raise SystemExit(f"bless: no figure data in {run} matches {only}")
        vfile = base / VERSIONS
        recorded = json.loads(vfile.read_text()) if vfile.is_file() else None
        if recorded != versions():
            raise SystemExit(f"bless --only: versions {versions()} != recorded {recorded}: bless all instead")
        for rel in files:
            with atomic_path(base / rel) as tmp:
                shutil.copyfile(run / rel, tmp)
        return files
    if not files:
        raise SystemExit(f"bless: no figure data in {run}")
    for sub in ("figures", "tables"):
        if (base / sub).is_dir():
            for p in (base / sub).iterdir():
                if p.is_file():
                    p.unlink()
    for rel in files:
        with atomic_path(base / rel) as tmp:
            shutil.copyfile(run / rel, tmp)
    write_text_atomic(base / VERSIONS, json.dumps(versions(), indent=1, sort_keys=True) + "\n")
    return files


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m cdprl.figures.baseline", description=__doc__.splitlines()[0])
    p.add_argument("action", choices=["check", "bless"])
    p.add_argument("outdir", help="the run's outdir (e.g. results/ci)")
    p.add_argument("--baseline", default=str(BASELINE))
    p.add_argument("--diff-dir", default=None, help="where diff images go (default: a new temporary folder)")
    p.add_argument("--only", nargs="+", default=None, help="bless: only the run's files matching these globs")
    a = p.parse_args(argv)
    if a.action == "bless":
        files = bless(a.outdir, a.baseline, a.only)
        print(f"blessed {len(files)} files into {a.baseline} ({versions()})")
        return 0
    rep = check(a.outdir, a.baseline, a.diff_dir)
    for n in rep.notes:
        print(f"note: {n}")
    for f in rep.failures:
        print(f"FAIL {f}")
    print(f"{'OK' if rep.ok else 'FAILED'}: {rep.compared} comparisons, {len(rep.failures)} failures")
    return 0 if rep.ok else 1


if __name__ == "__main__":
    sys.exit(main())
