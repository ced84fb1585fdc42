"""Provenance sidecars: what produced a result file (docs/design.md §4.7).

One JSON sidecar per result (``X.prov.json`` beside ``X``), layout (docs/design.md §4.7)::

    {"rule": "robot", "params": {...}, "config_md5": "...", "git_commit": "...", "git_dirty": false,
     "inputs": {"path": "<sha256>"}, "packages": {"numpy": "2.4.6", ...}, "python": "3.11.7",
     "platform": "...", "seed": null, "extra": {...}, "wall_time_s": 1.23}

``config_md5 = md5(json.dumps(params, sort_keys=True))`` — the same recipe Snakemake uses for its
"Config MD5" log line, so a sidecar of a rule given the whole config matches the run's header.
Wall time lives only here: figure data files compared in CI carry no timestamps.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from cdprl.io import sha256_file, write_json_atomic

__all__ = ["PACKAGES", "Timer", "config_md5", "git_state", "package_versions", "sidecar", "write_sidecar"]

PACKAGES: tuple[str, ...] = ("numpy", "scipy", "torch", "exudyn", "snakemake", "h5py", "matplotlib")

_T0 = time.perf_counter()


def _json_default(o: Any) -> Any:
    """numpy arrays/scalars and paths as plain JSON values (anything else is an error)."""
    if hasattr(o, "tolist"):
        return o.tolist()
    if isinstance(o, os.PathLike):
        return os.fspath(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def config_md5(obj: Any) -> str:
    """md5 hex digest of ``json.dumps(obj, sort_keys=True)`` (Snakemake's Config MD5 recipe)."""
    return hashlib.md5(json.dumps(obj, sort_keys=True, default=_json_default).encode()).hexdigest()


def package_versions(names: Iterable[str] = PACKAGES) -> dict[str, str | None]:
    """Installed versions via importlib.metadata; a missing package maps to None."""
    out: dict[str, str | None] = {}
    for name in names:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_state(root: str | os.PathLike | None = None) -> tuple[str | None, bool | None]:
    """(commit hash, dirty flag) of the checkout holding this package; (None, None) outside git."""
    root = Path(root) if root is not None else Path(__file__).resolve().parents[2]

    def git(*args: str) -> str | None:
        try:
            res = subprocess.run(
                ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10, check=False
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return res.stdout if res.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    if commit is None:
        return None, None
    status = git("status", "--porcelain", "--untracked-files=no")
    return commit.strip(), (None if status is None else bool(status.strip()))


class Timer:
    """Wall-clock stopwatch for a sidecar's ``wall_time_s`` (``with Timer() as t: ...; t.elapsed``)."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.elapsed = 0.0

    def __enter__(self) -> Timer:
        self.start = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.elapsed = time.perf_counter() - self.start


def sidecar(
    rule: str,
    params: dict[str, Any],
    inputs: Iterable[str | os.PathLike] = (),
    seed: int | None = None,
    extra: dict[str, Any] | None = None,
    wall_time_s: float | None = None,
) -> dict[str, Any]:
    """The provenance record of one result.

    ``params``: the resolved config subset the result depends on (recorded in full and hashed);
    ``inputs``: files read (sha256 each; a missing file maps to None); ``seed``: RNG seed if any;
    ``extra``: anything else worth keeping (e.g. determinism flags); ``wall_time_s``: defaults to the
    time since this module was imported (≈ process run time).
    """
    commit, dirty = git_state()
    files = {}
    for p in sorted({str(p) for p in inputs}):
        files[p] = sha256_file(p) if Path(p).is_file() else None
    return {
        "rule": rule,
        "params": json.loads(json.dumps(params, sort_keys=True, default=_json_default)),
        "config_md5": config_md5(params),
        "git_commit": commit,
        "git_dirty": dirty,
        "inputs": files,
        "packages": package_versions(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "executable": sys.executable,
        "seed": seed,
        "extra": extra or {},
        "wall_time_s": round(time.perf_counter() - _T0 if wall_time_s is None else wall_time_s, 6),
    }


def write_sidecar(
    path: str | os.PathLike, rule: str, params: dict[str, Any], **kwargs: Any
) -> dict[str, Any]:
    """Build :func:`sidecar` and write it atomically to ``path`` (JSON, sorted keys); return the record."""
    rec = sidecar(rule, params, **kwargs)
    write_json_atomic(path, rec)
    return rec
