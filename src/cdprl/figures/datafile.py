"""Figure and table data files: CSV with a fixed header, ``%.6g`` numbers, rows in a deterministic order.

These files are what CI compares against the committed baselines (numerically), so they carry no
timestamps, host names or run times.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterable, Sequence
from typing import Any

from cdprl.errors import CdprlError
from cdprl.io import write_text_atomic

__all__ = ["fmt", "read_csv", "write_csv"]


def fmt(v: Any) -> str:
    """A cell as text: floats as ``%.6g`` (nan as ``nan``), everything else ``str``."""
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        return f"{v:.6g}"
    if hasattr(v, "item"):  # numpy scalar
        return fmt(v.item())
    return str(v)


def write_csv(path: str | os.PathLike, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """Write ``rows`` under ``header`` atomically (``\\n`` line ends, ``%.6g`` floats)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        if len(row) != len(header):
            raise CdprlError(f"{path}: row of {len(row)} cells under a header of {len(header)}")
        w.writerow([fmt(v) for v in row])
    write_text_atomic(path, buf.getvalue())


def read_csv(path: str | os.PathLike, required: Sequence[str] = ()) -> list[dict[str, str]]:
    """Rows of a CSV as dicts of strings; fail naming the file if a ``required`` column is missing."""
    try:
        with open(path, newline="") as f:
            r = csv.DictReader(f)
            rows = list(r)
            cols = r.fieldnames or []
    except OSError as exc:
        raise CdprlError(f"{path}: cannot read ({exc})") from None
    missing = [c for c in required if c not in cols]
    if missing:
        raise CdprlError(f"{path}: missing column(s) {', '.join(missing)}")
    return rows
