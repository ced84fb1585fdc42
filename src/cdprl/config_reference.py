"""``config/README.md``: the reference of every config key, generated from the schema.

Each key of ``workflow/schemas/config.schema.yaml`` becomes one table row: its path, the values it
accepts, its default, its unit and its description and source.  The schema carries them: ``description``,
and the annotation keywords ``unit`` (SI symbol, ``-`` for dimensionless, counts, names and switches) and
``source`` (paper section/equation or the reason for a key the paper does not have), which JSON Schema
validators ignore.  A key without ``unit`` takes the one its name ends in (``_s``, ``_mm``, ...), else the
unit of the ``$defs`` entry it refers to, else ``-``; a key without ``source`` takes its parent's.

    cdprl config-reference --out config/README.md      (--check: exit 1 if the file is not current)
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from cdprl.config import BASE_KEY, load_schema

__all__ = ["Row", "config_reference", "reference_rows"]

# key-name suffix -> unit (the config's naming convention: SI inside, other units named in the key)
SUFFIX_UNITS = {
    "_s": "s",
    "_ms": "ms",
    "_mm": "mm",
    "_m": "m",
    "_rad": "rad",
    "_hz": "Hz",
    "_ppm": "ppm",
}


@dataclass(frozen=True)
class Row:
    """One config key: dotted path (``[]`` = every list item, ``NAME`` = any mapping key) and its facts."""

    path: str
    accepts: str
    default: str
    unit: str
    description: str
    source: str
    depth: int


def _resolve(node: dict[str, Any], defs: dict[str, Any]) -> dict[str, Any]:
    """``node`` with its ``$ref`` merged in (local keywords win; ``properties`` merged key by key)."""
    ref = node.get("$ref")
    if ref is None:
        return node
    base = _resolve(defs[ref.removeprefix("#/$defs/")], defs)
    out = {**base, **{k: v for k, v in node.items() if k != "$ref"}}
    if "properties" in base and "properties" in node:
        props = {k: {**v, **node["properties"].get(k, {})} for k, v in base["properties"].items()}
        props.update({k: v for k, v in node["properties"].items() if k not in props})
        out["properties"] = props
    return out


def _num(x: float) -> str:
    return json.dumps(x)


def _accepts(node: dict[str, Any], defs: dict[str, Any]) -> str:
    """What a key accepts, in words: type, bounds, choices, list shape."""
    if "enum" in node:
        return "one of " + ", ".join("null" if v is None else str(v) for v in node["enum"])
    kind = node.get("type")
    if isinstance(kind, list):
        return " or ".join(kind)
    if kind in ("number", "integer"):
        lo = (">=", node["minimum"]) if "minimum" in node else None
        lo = (">", node["exclusiveMinimum"]) if "exclusiveMinimum" in node else lo
        hi = ("<=", node["maximum"]) if "maximum" in node else None
        hi = ("<", node["exclusiveMaximum"]) if "exclusiveMaximum" in node else hi
        parts = [f"{b[0]} {_num(b[1])}" for b in (lo, hi) if b is not None]
        return f"{kind} {', '.join(parts)}" if parts else kind
    if kind == "array":
        items = _resolve(node.get("items", {}), defs)
        n_min, n_max = node.get("minItems"), node.get("maxItems")
        if n_min is not None and n_min == n_max:
            shape = f"{n_min} x {_accepts(items, defs)}"
        else:
            shape = f"list of {_accepts(items, defs)}" if items else "list"
            shape += f", >= {n_min} items" if n_min else ""
            shape += f", <= {n_max} items" if n_max is not None else ""
        return shape + (", unique" if node.get("uniqueItems") else "")
    if kind == "object":
        return "mapping"
    if kind == "string":
        return f"string {node['pattern']}" if "pattern" in node else "string"
    return kind or "any"


def _default(node: dict[str, Any], required: bool, unset: str) -> str:
    if "default" in node:
        value = node["default"]
        if value == {} and "properties" in node:
            return "its keys' defaults"
        return json.dumps(value)
    return "required" if required else unset


def _unit(key: str, node: dict[str, Any], ref_unit: str | None) -> str:
    if "unit" in node:
        return str(node["unit"])
    for suffix, unit in SUFFIX_UNITS.items():
        if key.endswith(suffix):
            return unit
    return ref_unit or "-"


def reference_rows(schema: dict[str, Any] | None = None) -> list[Row]:
    """Every key of the schema, depth first in schema order."""
    schema = load_schema() if schema is None else schema
    defs = schema.get("$defs", {})
    rows: list[Row] = []

    def walk(raw: dict[str, Any], path: str, key: str, need: bool, src: str, unset: str, depth: int) -> None:
        """Rows of ``raw`` (at ``path``) and its keys; ``src`` and ``unset`` are the parent's."""
        ref = raw.get("$ref")
        ref_unit = defs[ref.removeprefix("#/$defs/")].get("unit") if ref else None
        node = _resolve(raw, defs)
        src = str(node.get("source", src))
        if path:
            description = " ".join(str(node.get("description", "")).split())
            default = _default(node, need, unset)
            rows.append(
                Row(path, _accepts(node, defs), default, _unit(key, node, ref_unit), description, src, depth)
            )
        unset = str(node.get("unset", "unset"))
        items = node.get("items")
        if node.get("type") == "array" and isinstance(items, dict) and "properties" in _resolve(items, defs):
            item = _resolve(items, defs)  # a list of mappings: its keys as PATH[].KEY
            node, path, src = item, f"{path}[]", str(item.get("source", src))
        required = set(node.get("required", []))
        for name, sub in node.get("properties", {}).items():
            walk(sub, f"{path}.{name}" if path else name, name, name in required, src, unset, depth + 1)
        extra = node.get("additionalProperties")
        if isinstance(extra, dict):
            walk(extra, f"{path}.NAME", "NAME", False, src, unset, depth + 1)

    walk(schema, "", "", False, str(schema.get("source", "")), "unset", 0)
    return rows


HEADER = f"""# Configuration reference

<!-- generated from workflow/schemas/config.schema.yaml by `cdprl config-reference --out config/README.md`;
edit the schema, not this file (tests/test_config_reference.py checks it is current) -->

Every key of the workflow configuration, generated from `workflow/schemas/config.schema.yaml`.  SI
units inside (m, s, rad, N, kg) unless the key's name says otherwise (`_mm`, `_ms`, `_hz`, ...); points
are relative to the robot's home pose.  *default* is the schema's value, filled in when the key is
absent (*required*: no default, the file must set it; *unset*: optional, no value).  *source* is the
paper's section or equation (Chen, Kim, Ko, Kim, "Compensated Motion and Position Estimation of a
Cable-driven Parallel Robot Based on Deep Reinforcement Learning"), or the reason for a key the paper
does not have.  `[]` stands for every item of a list, `NAME` for any key of a mapping.

## Files

* `config.yaml`: the paper-scale configuration, complete.
* `quick.yaml`, `ci.yaml`: profiles holding only what differs from `config.yaml`, which they name with
  `{BASE_KEY}: config.yaml` (a path relative to the file).  A `{BASE_KEY}` file and its own bases are merged
  first, once; `{BASE_KEY}` itself is not a config key.
* `ablations/*.yaml`, `designs/*.yaml`: overlays given after a profile
  (`snakemake --configfile config/quick.yaml config/ablations/NAME.yaml`), each with its own `outdir`.
* `robots/*.yaml`: robot models (`robot`, `lab_robot`), with their own schema (`cdprl.robot`).

Files are merged in order, later over earlier, as Snakemake merges `configfile:` and `--configfile`:
mappings key by key, any other value (a list too) replaced whole; `--config KEY=VALUE` comes last.  The
CLI (`--config FILE`) and the workflow merge through the same function (`cdprl.config.read_layers`),
then fill defaults and validate against the schema (closed: an unknown key is an error).
"""


def _line(r: Row) -> str:
    cells = (f"`{r.path}`", r.accepts, r.default, r.unit, r.description, r.source)
    return "| " + " | ".join(c.replace("|", "\\|") if c else "—" for c in cells) + " |"


TABLE_HEAD = "| key | accepts | default | unit | description | source |\n|---|---|---|---|---|---|"


def config_reference(schema: dict[str, Any] | None = None) -> str:
    """The Markdown reference: the header, the top-level scalar keys, then one table per section."""
    rows = reference_rows(schema)
    sections = {r.path.split(".")[0].split("[")[0] for r in rows if r.depth > 1}
    out = [HEADER, "## Top-level keys\n", TABLE_HEAD]
    out += [_line(r) for r in rows if r.depth == 1 and r.path not in sections]
    for r in rows:
        if r.depth == 1 and r.path in sections:
            out += ["", f"## `{r.path}`\n", TABLE_HEAD]
        if r.depth > 1 or r.path in sections:
            out.append(_line(r))
    return "\n".join(out) + "\n"
