"""Helpers shared by the sub-commands: reading the config a rule passes in."""

from __future__ import annotations

import argparse
import json
from typing import Any

from cdprl.config import load_config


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
