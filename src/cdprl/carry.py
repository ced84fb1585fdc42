"""An unfinished training carried across runs and machines: its checkpoint in a compact, committable form.

A training's checkpoint (:mod:`cdprl.training`) is ``checkpoint.json`` (config, dataset content hash,
torch, epoch, the epochs' log rows, the tensor layout) and one safetensors file of the weights, Adam
moments and RNG state (4.2 MB for the paper's 2 x 256 networks). :func:`pack` writes it into a record
folder as

* ``checkpoint.json``: the same metadata, its ``file`` naming the packed tensors and ``packed`` saying
  how they were packed (the raw file's size and sha256 stay in ``sha256``);
* ``checkpoint.safetensors.xz``: the tensor file's bytes split into 4 byte planes (a float32's sign and
  exponent bytes compress, its mantissa bytes do not) and xz-compressed: 3.3 MB, 80 % of the raw file.

:func:`unpack` restores the exact bytes (their sha256 is checked) into a training folder, where ``cdprl
train --resume-if-compatible`` continues the training with the bits of an uninterrupted run.
"""

from __future__ import annotations

import copy
import hashlib
import json
import lzma
import time
from pathlib import Path
from typing import Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.io import atomic_path, sha256_file, write_json_atomic

__all__ = ["PACKED", "pack", "read_live_checkpoint", "shuffle", "unpack", "unshuffle"]

PACKED = "checkpoint.safetensors.xz"
CODEC = "byteplanes4+xz"
_WIDTH = 4  # bytes of a float32


def shuffle(raw: bytes, width: int = _WIDTH) -> bytes:
    """The bytes regrouped by their position in each ``width``-byte word (zero-padded to a whole word)."""
    pad = (-len(raw)) % width
    words = np.frombuffer(raw + b"\0" * pad, dtype=np.uint8).reshape(-1, width)
    return words.T.tobytes()


def unshuffle(planes: bytes, n: int, width: int = _WIDTH) -> bytes:
    """The inverse of :func:`shuffle`: the first ``n`` bytes of the words rebuilt from their planes."""
    if len(planes) % width or len(planes) < n:
        raise ValueError(f"{len(planes)} plane bytes do not hold {n} bytes in {width}-byte words")
    return np.frombuffer(planes, dtype=np.uint8).reshape(width, -1).T.tobytes()[:n]


def read_live_checkpoint(folder: Path, tries: int = 5) -> tuple[dict[str, Any], bytes]:
    """``folder``'s checkpoint metadata and tensor bytes, consistent with each other while the training
    may still be writing the next epoch's (it replaces the tensor file, then checkpoint.json): read
    again until the bytes match the metadata's sha256."""
    path = folder / "checkpoint.json"
    for _ in range(tries):
        try:
            meta = json.loads(path.read_text())
            raw = (folder / meta["file"]).read_bytes()
        except (OSError, KeyError, TypeError, json.JSONDecodeError):
            time.sleep(0.2)
            continue
        if hashlib.sha256(raw).hexdigest() == meta.get("sha256"):
            return meta, raw
        time.sleep(0.2)
    raise CdprlError(
        f"{path}: no consistent checkpoint in {tries} reads (unreadable, or its tensor file differs)"
    )


def pack(folder: Path, dest: Path, torch_version: str | None = None) -> dict[str, Any]:
    """Write the checkpoint of the training in ``folder`` into ``dest`` (see the module docstring); the
    checkpoint's torch version is recorded as ``torch_version`` where it records none (checkpoints written
    before it did). Returns the packed metadata."""
    meta, raw = read_live_checkpoint(folder)
    packed = lzma.compress(shuffle(raw), preset=6)
    out = copy.deepcopy(meta)
    out["file"] = PACKED
    out.setdefault("torch", torch_version)
    out["packed"] = {"codec": CODEC, "raw_bytes": len(raw), "bytes": len(packed)}
    dest.mkdir(parents=True, exist_ok=True)
    with atomic_path(dest / PACKED) as tmp:
        tmp.write_bytes(packed)
    out["packed"]["sha256"] = sha256_file(dest / PACKED)
    write_json_atomic(dest / "checkpoint.json", out)  # last: the pair is whole once it exists
    return out


def unpack(src: Path, out: Path) -> int:
    """Restore the packed checkpoint in ``src`` into the training folder ``out`` as
    ``checkpoints/epoch_NNNN.safetensors`` + ``checkpoint.json``; returns its epoch. A packed file that is
    not the recorded one, or that does not unpack to the recorded bytes, is a CdprlError."""
    path = src / "checkpoint.json"
    try:
        meta = json.loads(path.read_text())
        info, epoch = meta["packed"], int(meta["epoch"])
        if info.get("codec") != CODEC:
            raise CdprlError(f"{path}: packed as {info.get('codec')!r}, not {CODEC!r}")
        if sha256_file(src / meta["file"]) != info["sha256"]:
            raise CdprlError(f"{src / meta['file']}: sha256 differs from {path}")
        raw = unshuffle(lzma.decompress((src / meta["file"]).read_bytes()), int(info["raw_bytes"]))
    except (OSError, KeyError, TypeError, ValueError, lzma.LZMAError, json.JSONDecodeError) as exc:
        raise CdprlError(f"{path}: unreadable carried checkpoint ({' '.join(str(exc).split())})") from None
    if hashlib.sha256(raw).hexdigest() != meta["sha256"]:
        raise CdprlError(f"{src / meta['file']}: unpacks to other bytes than {path} records")
    rel = f"checkpoints/epoch_{epoch:04d}.safetensors"
    with atomic_path(out / rel) as tmp:
        tmp.write_bytes(raw)
    restored = {k: v for k, v in meta.items() if k != "packed"}
    write_json_atomic(out / "checkpoint.json", {**restored, "file": rel})
    for old in (out / "checkpoints").glob("epoch_*.safetensors"):
        if old.name != Path(rel).name:
            old.unlink()
    return epoch
