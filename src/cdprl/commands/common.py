"""Helpers shared by the sub-commands: reading the config a rule passes in, checking the outputs can be
written before any compute."""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from cdprl.config import load_config
from cdprl.errors import CdprlError


def add_config_argument(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument(
        "--config",
        required=required,
        help="config file (YAML) or the resolved config as a JSON string (what the rules pass)",
    )


def read_config(value: str) -> dict[str, Any]:
    """The validated config from a path or an inline JSON object (rules pass the sections they use)."""
    if value.lstrip().startswith("{"):
        return load_config(json.loads(value), partial=True, source="--config")
    return load_config(value)


def policy_files(policy: str | os.PathLike | None) -> list[str]:
    """A policy folder's files a result depends on (weights and their sidecar, not its provenance), for a
    provenance sidecar's ``inputs``; none without a policy."""
    names = ("policy.json", "policy.safetensors")
    return [str(Path(policy) / n) for n in names if (Path(policy) / n).is_file()] if policy else []


def check_outputs(
    files: Iterable[str | os.PathLike | None] = (), folders: Iterable[str | os.PathLike] = ()
) -> None:
    """Refuse, before any compute, an output that could not be written: the folder of each of ``files``
    and each of ``folders`` (or, when missing, its nearest existing parent, where it would be created)
    must accept a new file. Probed by creating and removing one (permission bits alone miss read-only
    mounts and root). ``None`` entries (optional outputs not asked for) are skipped."""
    wanted = [(Path(f), Path(f).parent) for f in files if f is not None]
    wanted += [(Path(d), Path(d)) for d in folders]
    for out, folder in wanted:
        probe = folder
        while not probe.exists() and probe != probe.parent:
            probe = probe.parent
        if not probe.is_dir():
            raise CdprlError(f"{out}: cannot write the output: {probe} is not a folder")
        try:
            fd, name = tempfile.mkstemp(prefix=".cdprl-write-check.", dir=probe)
            os.close(fd)
            os.unlink(name)
        except OSError as exc:
            raise CdprlError(
                f"{out}: cannot write the output: folder {probe} is not writable ({exc.strerror or exc}); "
                "nothing was computed"
            ) from None


def add_set_argument(p: argparse.ArgumentParser, help_: str) -> None:
    """The repeatable ``--set KEY=VALUE`` of the training commands (parsed into ``args.overrides``)."""
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=help_)
