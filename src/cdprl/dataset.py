"""The offline-RL dataset file (HDF5, docs/design.md §4.2): write, read with validation, merge.

Layout (D4RL-style, readable by h5py-based offline-RL libraries with no conversion code of ours)::

    /observations       (N, obs_dim) float32   state s_t (paper §3.4: 30 values)
    /actions            (N, act_dim) float32   action a_t in [-1, 1]; metres = action * action_scale_m
    /rewards            (N,)         float32   r_stored = scale * r_raw + shift (r_raw: paper eq. 10)
    /next_observations  (N, obs_dim) float32   s_{t+1}
    /terminals          (N,)         bool      true terminal (no bootstrap)
    /timeouts           (N,)         bool      time limit reached (bootstrap)
    /episode_ids        (N,)         int64     contiguous blocks, one per episode
    /infos/p_ref        (N, 3)       float64/32 reference position at the end of the action [m]
    /infos/p            (N, 3)       float64/32 actual platform position [m]
    /infos/<any>        (N, ...)     extra per-step arrays

File attributes: ``config`` (JSON), ``seed``, ``packages`` (JSON name -> version), ``git_commit``,
``reward_transform`` (JSON ``{"scale": s, "shift": b}``, applied by the data stage, so training never
applies it twice), ``action_scale_m`` (metres per unit action), ``content_hash`` (see :func:`content_hash`),
``format_version`` (2; version 1 files, whose hash does not cover ``action_scale_m``, are still read).

Episode contract: inside an episode ``next_observations[t] == observations[t + 1]`` exactly; the last step
of every episode, and only that step, has ``timeouts`` or ``terminals`` set.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import h5py
import numpy as np

from cdprl.errors import CdprlError
from cdprl.io import atomic_path
from cdprl.provenance import git_state, package_versions

# 2: the content hash covers action_scale_m (the metres an action means); files of version 1 are read with
# the version-1 hash (the arrays alone)
FORMAT_VERSION = 3  # 3: the content hash covers the collection kinds too (2: action_scale_m, 1: arrays)
READ_VERSIONS = (1, 2, 3)
# Fixed order of the top-level arrays; the content hash walks them in this order, then infos/ sorted by name.
ARRAY_KEYS: tuple[str, ...] = (
    "observations",
    "actions",
    "rewards",
    "next_observations",
    "terminals",
    "timeouts",
    "episode_ids",
)
REQUIRED_INFOS: tuple[str, ...] = ("p_ref", "p")
REQUIRED_ATTRS: tuple[str, ...] = (
    "config",
    "seed",
    "packages",
    "git_commit",
    "reward_transform",
    "action_scale_m",
)
JSON_ATTRS: tuple[str, ...] = ("config", "packages", "reward_transform")
# docs/design.md §3.8: |act| < 0.3 mm per axis is mapped to [-1, 1].
DEFAULT_ACTION_SCALE_M = 3e-4
_DTYPES = {
    "observations": np.float32,
    "actions": np.float32,
    "rewards": np.float32,
    "next_observations": np.float32,
    "terminals": np.bool_,
    "timeouts": np.bool_,
    "episode_ids": np.int64,
}


@dataclass
class Dataset:
    """A validated dataset in memory. Arrays as in the module docstring; ``attrs`` with JSON attrs decoded."""

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_observations: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray
    episode_ids: np.ndarray
    infos: dict[str, np.ndarray] = field(default_factory=dict)
    attrs: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def n(self) -> int:
        return int(self.observations.shape[0])

    @property
    def obs_dim(self) -> int:
        return int(self.observations.shape[1])

    @property
    def act_dim(self) -> int:
        return int(self.actions.shape[1])

    @property
    def n_episodes(self) -> int:
        return int(np.unique(self.episode_ids).size)

    @property
    def reward_transform(self) -> tuple[float, float]:
        """(scale, shift) the data stage applied: r_stored = scale * r_raw + shift."""
        rt = self.attrs["reward_transform"]
        return float(rt["scale"]), float(rt["shift"])

    @property
    def content_hash(self) -> str:
        return str(self.attrs["content_hash"])

    def identity_hashes(self) -> set[str]:
        """The hashes a recorded training may name these data by: the content hash, and the version-2
        hash of the same arrays and action scale (written before the hash covered the kinds), so a
        training recorded then is still this data's (:mod:`cdprl.adopt`, a resumed checkpoint)."""
        return {
            self.content_hash,
            content_hash(self.arrays(), self.infos, float(self.attrs["action_scale_m"])),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ARRAY_KEYS}


# ----------------------------------------------------------------------------------------------- hashing


def content_hash(
    arrays: Mapping[str, np.ndarray],
    infos: Mapping[str, np.ndarray],
    action_scale_m: float | None,
    kinds: Iterable[str] | None = None,
) -> str:
    """sha256 over (name, dtype, shape, C-order little-endian bytes) of every array, in a fixed key order,
    then ``action_scale_m`` [m per unit action] as a float64 (``None``: the version-1 hash, arrays only),
    then the collection ``kinds`` (:func:`dataset_kinds`, sorted; ``None``: the version-2 hash).

    Depends on the contents only: not on HDF5 chunking, compression, timestamps or attribute order.
    """
    h = hashlib.sha256()
    items = [(k, arrays[k]) for k in ARRAY_KEYS] + [(f"infos/{k}", infos[k]) for k in sorted(infos)]
    if action_scale_m is not None:
        items.append(("action_scale_m", np.float64(action_scale_m)))
    if kinds is not None:
        items.append(("kinds", np.frombuffer(",".join(sorted(kinds)).encode(), dtype=np.uint8)))
    for name, a in items:
        a = np.ascontiguousarray(a)
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        h.update(f"{name}|{a.dtype.str}|{a.shape}\n".encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def dataset_kinds(config: Any) -> set[str]:
    """The collection kinds (cdprl.collect.KINDS: linear, circular, experiment) a dataset's ``config``
    attribute records, of every merged part; empty when it records none (e.g. a synthetic dataset)."""
    if not isinstance(config, Mapping):
        return set()
    kinds = {str(config["kind"])} if "kind" in config else set()
    for part in config.get("merged_from") or ():
        if isinstance(part, Mapping):
            kinds |= dataset_kinds(part.get("config"))
    return kinds


def _recorded_bounds(config: Any) -> set[float]:
    """The ``mdp.action_bound_m`` values a dataset's ``config`` attribute records (of every merged part)."""
    if not isinstance(config, Mapping):
        return set()
    mdp = config.get("mdp")
    out = {float(mdp["action_bound_m"])} if isinstance(mdp, Mapping) and "action_bound_m" in mdp else set()
    for part in config.get("merged_from") or ():
        if isinstance(part, Mapping):
            out |= _recorded_bounds(part.get("config"))
    return out


# -------------------------------------------------------------------------------------------- validation


def _fail(path: str | os.PathLike | None, msg: str) -> CdprlError:
    where = f"{path}: " if path is not None else "dataset: "
    return CdprlError(where + " ".join(str(msg).split()))


def _coerce(name: str, a: Any, path: Any) -> np.ndarray:
    """Cast one top-level array to its stored dtype, refusing lossy casts (e.g. terminals not in {0, 1})."""
    a = np.asarray(a)
    want = _DTYPES[name]
    if want is np.bool_:
        if a.dtype != np.bool_:
            if not np.all((a == 0) | (a == 1)):
                raise _fail(path, f"'{name}' must be bool or 0/1 values")
            a = a.astype(np.bool_)
    elif want is np.int64:
        if not np.issubdtype(a.dtype, np.integer):
            raise _fail(path, f"'{name}' must be integer, got dtype {a.dtype}")
        a = a.astype(np.int64, copy=False)
    else:
        if not np.issubdtype(a.dtype, np.floating):
            raise _fail(path, f"'{name}' must be floating point, got dtype {a.dtype}")
        a = a.astype(np.float32, copy=False)
    return a


def validate(ds: Dataset) -> None:
    """Check shapes, dtypes, finiteness, action range and the episode contract; one-line CdprlError."""
    p = ds.path
    obs, nobs, act = ds.observations, ds.next_observations, ds.actions
    if obs.ndim != 2 or obs.shape[0] == 0:
        raise _fail(p, f"'observations' must have shape (N, obs_dim) with N > 0, got {obs.shape}")
    n = obs.shape[0]
    if nobs.shape != obs.shape:
        raise _fail(p, f"'next_observations' shape {nobs.shape} != 'observations' shape {obs.shape}")
    if act.ndim != 2 or act.shape[0] != n:
        raise _fail(p, f"'actions' must have shape ({n}, act_dim), got {act.shape}")
    for k in ("rewards", "terminals", "timeouts", "episode_ids"):
        a = getattr(ds, k)
        if a.shape != (n,):
            raise _fail(p, f"'{k}' must have shape ({n},), got {a.shape}")
    for k, want in _DTYPES.items():
        if getattr(ds, k).dtype != want:
            raise _fail(p, f"'{k}' has dtype {getattr(ds, k).dtype}, expected {np.dtype(want)}")
    for k in ("observations", "actions", "rewards", "next_observations"):
        a = getattr(ds, k)
        if not np.all(np.isfinite(a)):
            bad = int(np.flatnonzero(~np.isfinite(a).reshape(n, -1).all(axis=1))[0])
            raise _fail(p, f"'{k}' has a non-finite value at row {bad}")
    if np.any(np.abs(act) > 1.0):
        raise _fail(p, f"'actions' outside [-1, 1] (max |a| = {float(np.abs(act).max()):.6g})")
    for name in REQUIRED_INFOS:
        if name not in ds.infos:
            raise _fail(p, f"missing 'infos/{name}'")
    for name, a in ds.infos.items():
        if a.ndim < 1 or a.shape[0] != n:
            raise _fail(p, f"'infos/{name}' must have {n} rows, got shape {a.shape}")
        if name in REQUIRED_INFOS and a.shape != (n, 3):
            raise _fail(p, f"'infos/{name}' must have shape ({n}, 3) [m], got {a.shape}")
        if np.issubdtype(a.dtype, np.floating) and not np.all(np.isfinite(a)):
            raise _fail(p, f"'infos/{name}' has a non-finite value")
    _check_episodes(ds)
    _check_attrs(ds.attrs, p)


def _check_episodes(ds: Dataset) -> None:
    p, ep = ds.path, ds.episode_ids
    n = ep.shape[0]
    change = np.flatnonzero(ep[1:] != ep[:-1])  # last row of each episode except the final one
    ends = np.append(change, n - 1)
    if np.unique(ep[ends]).size != ends.size:
        raise _fail(p, "'episode_ids' are not contiguous (an episode id appears in two separate blocks)")
    done = ds.terminals | ds.timeouts
    is_end = np.zeros(n, dtype=bool)
    is_end[ends] = True
    if not np.all(done[ends]):
        e = int(ends[~done[ends]][0])
        raise _fail(p, f"episode {int(ep[e])} ends at row {e} without a terminal or timeout flag")
    if np.any(done & ~is_end):
        e = int(np.flatnonzero(done & ~is_end)[0])
        raise _fail(p, f"row {e} has a terminal/timeout flag inside episode {int(ep[e])}")
    inner = ~is_end[:-1]  # rows t whose successor t+1 is in the same episode
    mism = inner & np.any(ds.next_observations[:-1] != ds.observations[1:], axis=1)
    if np.any(mism):
        t = int(np.flatnonzero(mism)[0])
        raise _fail(p, f"'next_observations[{t}]' != 'observations[{t + 1}]' inside episode {int(ep[t])}")


def _check_attrs(attrs: Mapping[str, Any], path: Any) -> None:
    for k in REQUIRED_ATTRS:
        if k not in attrs:
            raise _fail(path, f"missing attribute '{k}'")
    rt = attrs["reward_transform"]
    if not isinstance(rt, Mapping) or set(rt) != {"scale", "shift"}:
        raise _fail(path, f"attribute 'reward_transform' must be {{'scale': s, 'shift': b}}, got {rt!r}")
    if not all(isinstance(rt[k], int | float) and math.isfinite(rt[k]) for k in rt) or rt["scale"] == 0:
        raise _fail(path, f"attribute 'reward_transform' must hold finite numbers, scale != 0: {rt!r}")
    a = attrs["action_scale_m"]
    if not isinstance(a, int | float) or not (math.isfinite(a) and a > 0):
        raise _fail(path, f"attribute 'action_scale_m' must be a positive number of metres, got {a!r}")
    bounds = _recorded_bounds(attrs["config"])
    if bounds and bounds != {float(a)}:
        raise _fail(
            path,
            f"attribute 'action_scale_m' {a!r} m differs from the recorded config's mdp.action_bound_m "
            f"{sorted(bounds)} m",
        )


# --------------------------------------------------------------------------------------- write / read


def write_dataset(
    path: str | os.PathLike,
    arrays: Mapping[str, Any],
    infos: Mapping[str, Any],
    attrs: Mapping[str, Any],
    compression: str | None = "gzip",
) -> str:
    """Validate and write a dataset atomically (temporary name, then rename). Returns the content hash.

    ``arrays``: the seven top-level arrays (terminals/timeouts may be 0/1 floats; cast to bool).
    ``attrs``: config (dict or JSON str), seed, packages (dict or JSON str), git_commit,
    reward_transform ({"scale", "shift"}), action_scale_m [m per unit action].
    ``content_hash`` is computed here.
    """
    path = Path(path)
    missing = [k for k in ARRAY_KEYS if k not in arrays]
    if missing:
        raise _fail(path, f"missing array '{missing[0]}'")
    arr = {k: _coerce(k, arrays[k], path) for k in ARRAY_KEYS}
    inf = {str(k): np.ascontiguousarray(np.asarray(v)) for k, v in infos.items()}
    dec = {k: (json.loads(v) if k in JSON_ATTRS and isinstance(v, str) else v) for k, v in attrs.items()}
    ds = Dataset(**arr, infos=inf, attrs=dec, path=path)
    validate(ds)
    digest = content_hash(arr, inf, float(dec["action_scale_m"]), dataset_kinds(dec.get("config")))
    if "content_hash" in dec and dec["content_hash"] != digest:
        raise _fail(path, "given 'content_hash' does not match the arrays")
    opts: dict[str, Any] = {}
    if compression is not None:
        opts = {"compression": compression, "shuffle": True}
    with atomic_path(path) as tmp, open(tmp, "r+b", buffering=0) as raw:
        sink = _SpillFile(raw)
        with h5py.File(sink, "w", track_order=True) as f:
            for k in ARRAY_KEYS:
                f.create_dataset(k, data=arr[k], **opts)
            g = f.create_group("infos")
            for k in sorted(inf):
                g.create_dataset(k, data=inf[k], **opts)
            for k, v in dec.items():
                if k in ("content_hash", "format_version"):
                    continue
                f.attrs[k] = json.dumps(v, sort_keys=True) if k in JSON_ATTRS else v
            f.attrs["content_hash"] = digest
            f.attrs["format_version"] = FORMAT_VERSION
        if sink.error is not None:  # HDF5 closed the file cleanly; atomic_path removes the temporary
            raise sink.error
    return digest


class _SpillFile:
    """The file HDF5 writes a dataset through (h5py's ``fileobj`` driver), which never fails a write.

    HDF5 cannot recover from a failed write (a full device): the dataset's close fails, the file's close
    then reads freed memory (a segfault, in ``H5Fclose`` or at exit, after h5py's "Exception ignored"
    tracebacks). So the first failed write is kept in :attr:`error`, and that write and every later one go
    to memory instead: HDF5 finishes and closes the file as usual, and the caller raises :attr:`error`.
    """

    def __init__(self, raw: BinaryIO) -> None:
        self._raw = raw  # unbuffered: a failure shows in the write that meets it
        self._pos = 0
        self._spilled: list[tuple[int, bytes]] = []  # (offset, bytes) written after the failure, in order
        self._size = 0  # the file's size as HDF5 sees it, once spilled
        self.error: OSError | None = None

    def _spill(self, exc: OSError) -> None:
        self.error = exc
        self._size = self._raw.seek(0, os.SEEK_END)

    def seek(self, pos: int, whence: int = os.SEEK_SET) -> int:
        if whence == os.SEEK_END:
            pos += self._size if self.error is not None else self._raw.seek(0, os.SEEK_END)
        elif whence == os.SEEK_CUR:
            pos += self._pos
        self._pos = pos
        return pos

    def tell(self) -> int:
        return self._pos

    def write(self, data: Any) -> int:
        view = memoryview(data).cast("B")
        done = 0
        if self.error is None:
            try:
                self._raw.seek(self._pos)
                while done < len(view):  # a raw write may write part of it
                    done += self._raw.write(view[done:]) or 0
            except OSError as exc:
                self._spill(exc)
        if done < len(view):
            self._spilled.append((self._pos + done, bytes(view[done:])))
            self._size = max(self._size, self._pos + len(view))
        self._pos += len(view)
        return len(view)

    def readinto(self, buf: Any) -> int:
        view = memoryview(buf).cast("B")
        self._raw.seek(self._pos)
        n = self._raw.readinto(view) or 0
        view[n:] = bytes(len(view) - n)
        for at, data in self._spilled:  # what went to memory, later writes over earlier ones
            lo, hi = max(at, self._pos), min(at + len(data), self._pos + len(view))
            if lo < hi:
                view[lo - self._pos : hi - self._pos] = data[lo - at : hi - at]
        if self.error is not None:
            n = max(min(len(view), self._size - self._pos), 0)
        self._pos += n
        return n

    def read(self, size: int = -1) -> bytes:
        if size < 0:
            end = self._size if self.error is not None else self._raw.seek(0, os.SEEK_END)
            size = max(end - self._pos, 0)
        buf = bytearray(size)
        return bytes(buf[: self.readinto(buf)])

    def truncate(self, size: int | None = None) -> int:
        size = self._pos if size is None else size
        if self.error is None:
            try:
                return self._raw.truncate(size)
            except OSError as exc:
                self._spill(exc)
        self._size = size
        return size

    def flush(self) -> None:
        pass


def _decode_attr(v: Any) -> Any:
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def read_dataset(path: str | os.PathLike, check_hash: bool = True) -> Dataset:
    """Read and validate a dataset file; any problem is a one-line CdprlError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise _fail(path, "dataset file not found")
    try:
        with h5py.File(path, "r") as f:
            for k in ARRAY_KEYS:
                if k not in f:
                    raise _fail(path, f"missing array '{k}'")
            arr = {k: _coerce(k, f[k][()], path) for k in ARRAY_KEYS}
            if "infos" not in f or not isinstance(f["infos"], h5py.Group):
                raise _fail(path, "missing group 'infos'")
            infos = {k: f["infos"][k][()] for k in f["infos"]}
            attrs = {k: _decode_attr(v) for k, v in f.attrs.items()}
    except CdprlError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise _fail(path, f"cannot read HDF5 dataset (corrupt or truncated?): {exc}") from None
    for k in (*REQUIRED_ATTRS, "content_hash"):
        if k not in attrs:
            raise _fail(path, f"missing attribute '{k}'")
    for k in JSON_ATTRS:
        try:
            attrs[k] = json.loads(attrs[k])
        except (TypeError, json.JSONDecodeError):
            raise _fail(path, f"attribute '{k}' is not valid JSON") from None
    ds = Dataset(**arr, infos=infos, attrs=attrs, path=path)
    validate(ds)
    version = attrs.get("format_version", 1)
    if not isinstance(version, int) or isinstance(version, bool) or version not in READ_VERSIONS:
        raise _fail(path, f"format_version {version!r}: this cdprl reads versions {list(READ_VERSIONS)}")
    scale = float(attrs["action_scale_m"]) if version >= 2 else None
    kinds = dataset_kinds(attrs.get("config")) if version >= 3 else None
    if check_hash and content_hash(arr, infos, scale, kinds) != attrs["content_hash"]:
        covered = {1: "arrays", 2: "arrays or action_scale_m"}.get(version, "arrays, action_scale_m or kind")
        raise _fail(path, f"content hash mismatch: the {covered} were modified or the file is corrupt")
    return ds


# ---------------------------------------------------------------------------------------------- merge


def provenance_attrs() -> dict[str, Any]:
    """``packages`` and ``git_commit`` attributes for a file written now (commit + "-dirty" if modified)."""
    commit, dirty = git_state()
    return {"packages": package_versions(), "git_commit": (commit or "unknown") + ("-dirty" if dirty else "")}


def merge_datasets(paths: Sequence[str | os.PathLike], out_path: str | os.PathLike) -> str:
    """Concatenate datasets into ``out_path``; episode ids renumbered 0..E-1 in file order. Returns the hash.

    Refuses files whose obs/act dims, reward transforms, action scales or info keys differ.
    """
    return write_dataset(out_path, *merged(paths, out_path))


def merged(
    paths: Sequence[str | os.PathLike], out_path: str | os.PathLike
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, Any]]:
    """What :func:`merge_datasets` writes to ``out_path``, in memory: (arrays, infos, attrs)."""
    if not paths:
        raise CdprlError(f"{out_path}: no input datasets to merge")
    parts = [read_dataset(p) for p in paths]
    ref = parts[0]
    for d in parts[1:]:
        for what, a, b in (
            ("obs_dim", d.obs_dim, ref.obs_dim),
            ("act_dim", d.act_dim, ref.act_dim),
            ("reward_transform", d.reward_transform, ref.reward_transform),
            ("action_scale_m", d.attrs["action_scale_m"], ref.attrs["action_scale_m"]),
            ("infos keys", sorted(d.infos), sorted(ref.infos)),
        ):
            if a != b:
                raise CdprlError(f"{d.path}: cannot merge: {what} {a} differs from {b} in {ref.path}")
    arrays: dict[str, np.ndarray] = {}
    for k in ARRAY_KEYS:
        if k == "episode_ids":
            continue
        arrays[k] = np.concatenate([getattr(d, k) for d in parts])
    ids, offset = [], 0
    for d in parts:  # episodes are contiguous blocks (validated): number them in order of appearance
        ids.append(offset + np.cumsum(np.r_[True, d.episode_ids[1:] != d.episode_ids[:-1]]) - 1)
        offset = int(ids[-1][-1]) + 1
    arrays["episode_ids"] = np.concatenate(ids).astype(np.int64)
    infos = {k: np.concatenate([d.infos[k] for d in parts]) for k in ref.infos}
    attrs = {
        "config": {
            "merged_from": [
                {
                    "file": str(d.path),
                    "content_hash": d.content_hash,
                    "seed": d.attrs["seed"],
                    "config": d.attrs["config"],
                }
                for d in parts
            ]
        },
        "seed": ref.attrs["seed"],
        **provenance_attrs(),
        "reward_transform": ref.attrs["reward_transform"],
        "action_scale_m": ref.attrs["action_scale_m"],
    }
    return arrays, infos, attrs


# ------------------------------------------------------------------------------------------ synthetic


def synthetic_dataset(
    n_episodes: int = 4,
    steps: int = 50,
    obs_dim: int = 30,
    act_dim: int = 3,
    seed: int = 0,
    reward_transform: tuple[float, float] = (1.0, 0.0),
    c: float = 10.0,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, Any]]:
    """A small random dataset obeying the file contract, for tests and benchmarks: (arrays, infos, attrs).

    Observation column 0 is the step number t and column 1 the episode number, so alignment is checkable.
    Rewards follow eq. (10), r = -||p - p_ref|| - c * a^T a (p in metres, a in [-1, 1]), then
    r_stored = scale * r + shift. Episodes end with a time-out (every third one with a terminal instead).
    """
    rng = np.random.default_rng(seed)
    n = n_episodes * steps
    seq = rng.normal(size=(n_episodes, steps + 1, obs_dim)).astype(np.float32)
    seq[:, :, 0] = np.arange(steps + 1, dtype=np.float32)
    if obs_dim > 1:
        seq[:, :, 1] = np.arange(n_episodes, dtype=np.float32)[:, None]
    obs = seq[:, :-1].reshape(n, obs_dim)
    nobs = seq[:, 1:].reshape(n, obs_dim)
    act = np.clip(rng.normal(scale=0.4, size=(n, act_dim)), -1, 1).astype(np.float32)
    p_ref = rng.uniform(-1, 1, size=(n, 3))
    p = p_ref + rng.normal(scale=0.01, size=(n, 3))
    r_raw = -np.linalg.norm(p - p_ref, axis=1) - c * np.sum(act.astype(np.float64) ** 2, axis=1)
    s, b = reward_transform
    last = np.zeros((n_episodes, steps), dtype=bool)
    last[:, -1] = True
    term = last & (np.arange(n_episodes) % 3 == 2)[:, None]
    arrays = {
        "observations": obs,
        "actions": act,
        "rewards": (s * r_raw + b).astype(np.float32),
        "next_observations": nobs,
        "terminals": term.reshape(n),
        "timeouts": (last & ~term).reshape(n),
        "episode_ids": np.repeat(np.arange(n_episodes, dtype=np.int64), steps),
    }
    infos = {"p_ref": p_ref, "p": p, "reward_raw": r_raw}
    attrs = {
        "config": {"synthetic": {"n_episodes": n_episodes, "steps": steps, "c": c}},
        "seed": seed,
        "packages": package_versions(),
        "git_commit": "synthetic",
        "reward_transform": {"scale": float(s), "shift": float(b)},
        "action_scale_m": DEFAULT_ACTION_SCALE_M,
    }
    return arrays, infos, attrs
