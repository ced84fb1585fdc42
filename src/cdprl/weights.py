"""Weights on disk: a safetensors file beside its JSON sidecar, read in one way for every network file
(the policy, :mod:`cdprl.policy`; the critics, :mod:`cdprl.critics`).

safetensors never executes code; a pickle or ``torch.save`` file is recognised by its first bytes and
refused. Every failure is one line naming the file.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from safetensors import SafetensorError, safe_open
from torch import Tensor

from cdprl.errors import CdprlError
from cdprl.io import sha256_file

__all__ = ["check_shapes", "read_sidecar", "read_weights"]


def read_sidecar(side: Path, fmt: str, keys: Sequence[str]) -> dict[str, Any]:
    """The sidecar's JSON, checked for its ``format`` and the top-level ``keys``."""
    try:
        meta = json.loads(side.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CdprlError(f"{side}: not valid JSON: {' '.join(str(exc).split())}") from None
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        got = meta.get("format") if isinstance(meta, dict) else None
        raise CdprlError(f"{side}: not a {fmt} sidecar (format = {got!r})")
    for key in keys:
        if key not in meta:
            raise CdprlError(f"{side}: missing key '{key}'")
    return meta


def read_weights(weights: Path, sha256: str, sidecar_name: str) -> dict[str, Tensor]:
    """Every tensor of a safetensors file whose sha256 the sidecar ``sidecar_name`` records."""
    try:
        with safe_open(str(weights), framework="pt") as f:
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError) as exc:
        with open(weights, "rb") as f:
            head = f.read(4)
        if head[:1] == b"\x80" or head == b"PK\x03\x04":
            raise CdprlError(f"{weights}: is a pickle / torch.save file, not safetensors: refused") from None
        raise CdprlError(
            f"{weights}: not a readable safetensors file: {' '.join(str(exc).split())}"
        ) from None
    if sha256_file(weights) != sha256:
        raise CdprlError(f"{weights}: sha256 does not match {sidecar_name} (weights replaced or corrupt)")
    return tensors


def check_shapes(weights: Path, tensors: dict[str, Tensor], shapes: dict[str, list[int]]) -> None:
    """Exactly the tensors ``shapes`` names, each of its shape."""
    for name, shape in shapes.items():
        if name not in tensors:
            raise CdprlError(f"{weights}: missing tensor '{name}'")
        if list(tensors[name].shape) != shape:
            raise CdprlError(
                f"{weights}: tensor '{name}' has shape {list(tensors[name].shape)}, expected {shape}"
            )
    extra = sorted(set(tensors) - set(shapes))
    if extra:
        raise CdprlError(f"{weights}: unexpected tensor '{extra[0]}'")
