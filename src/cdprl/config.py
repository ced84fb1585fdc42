"""Workflow configuration: load, fill defaults, validate (JSON Schema 2020-12), cross-check.

The schema is ``workflow/schemas/config.schema.yaml`` (docs/design.md §4.1); every object in it is closed,
so a misspelt key is an error, and ``default:`` values are filled in.

A config is a stack of files merged in order, later over earlier, as Snakemake merges ``configfile:`` and
each ``--configfile`` (mappings merged key by key, any other value, lists included, replaced).  A file may
name the file it overlays with a top-level ``base: PATH`` (relative to the naming file): the base and its
own bases are merged first, unless already in the stack.  The profiles are such overlays
(``config/quick.yaml`` says ``base: config.yaml``); the ablation and design overlays name none and are
merged after the profile they are given with.  :func:`load_config` of one file and the Snakefile's
validation of ``config/config.yaml`` + ``--configfile ...`` + ``--config ...`` both merge through
:func:`read_layers`, so a profile means the same to the CLI and the workflow.

Any problem raises
:class:`ConfigError` with ONE line naming the source, the key path and the problem, e.g.::

    config/ci.yaml: collect.linear.repets: unknown key (did you mean 'repeats'?)
    config/ci.yaml: collect.linear.eta: 'abc' is not of type 'number'

The Snakefile validates through :func:`load_config` too, so the CLI and the workflow agree.
"""

from __future__ import annotations

import copy
import difflib
import functools
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jsonschema
import yaml

from cdprl.errors import CdprlError

__all__ = [
    "BASE_KEY",
    "ConfigError",
    "check_consistency",
    "load_config",
    "load_config_files",
    "load_schema",
    "locate_key",
    "merge_config_files",
    "overlay",
    "read_layers",
    "read_yaml",
    "schema_path",
    "subset",
]

_MAX_MSG = 240

#: The PLC program's per-action compensation limit, m per axis (``cdprl.hardware.safety.PLC_LIMITS``, paper
#: §3.4): the upper bound of ``mdp.action_bound_m``, which may only lower it. A copy, not an import, so the
#: hardware package stays out of the code dependencies of every rule; a test holds the two equal.
PLC_MAX_STEP_M = 0.3e-3


class ConfigError(CdprlError, ValueError):
    """The configuration is malformed: unknown key, wrong type, out of range, inconsistent.

    ``key`` is the offending key path as a tuple (``("collect", "linear", "repets")``) when known.
    """

    def __init__(self, message: str, key: tuple[str | int, ...] | None = None) -> None:
        super().__init__(message)
        self.key = key


def schema_path() -> Path:
    """The schema file: $CDPRL_SCHEMA, else ``workflow/schemas/config.schema.yaml`` of this checkout / cwd."""
    if env := os.environ.get("CDPRL_SCHEMA"):
        return Path(env)
    rel = Path("workflow") / "schemas" / "config.schema.yaml"
    for root in (Path(__file__).resolve().parents[2], Path.cwd()):
        if (root / rel).is_file():
            return root / rel
    raise ConfigError(f"{rel}: schema file not found (set CDPRL_SCHEMA)")


def default_config_path() -> Path:
    """The package's default config: ``config/config.yaml`` of the checkout this package is installed from
    (an editable install or ``PYTHONPATH=src``, as for the schema and the robot files)."""
    path = Path(__file__).resolve().parents[2] / "config" / "config.yaml"
    if not path.is_file():
        raise ConfigError(f"{path}: default config not found (needs the checkout's config/; pass a config)")
    return path


def load_schema() -> dict[str, Any]:
    """The parsed schema (cached per file and modification time; treat it as read-only)."""
    path = schema_path()
    return _schema_cached(str(path), path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=4)
def _schema_cached(path: str, mtime_ns: int) -> dict[str, Any]:
    return read_yaml(path)


# libyaml's parser (PyYAML's wheels ship it): ~10x faster than the pure-Python one, the same documents; the
# schema alone costs ~0.25 s per process with the pure-Python parser, in every workflow job
SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _UniqueKeyLoader(SAFE_LOADER):
    """Safe loader that rejects duplicate mapping keys (PyYAML silently keeps the last one)."""


def _construct_mapping(loader: Any, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_yaml(path: str | os.PathLike) -> Any:
    """Parse a YAML file (duplicate keys rejected); one-line :class:`ConfigError` on failure."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # a safe loader
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML{where}: {problem}") from None


BASE_KEY = "base"  # top-level key of a config file: the file it overlays (not a config key; removed)


def overlay(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` merged into a deep copy of ``base``: mappings key by key, anything else (lists too) replaced.

    The rule of Snakemake's ``update_config`` for ``configfile:`` / ``--configfile`` / ``--config``.
    """
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, Mapping):
            below = out.get(key)
            out[key] = overlay(below if isinstance(below, dict) else {}, value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def read_layers(files: list[str | os.PathLike] | tuple[str | os.PathLike, ...]) -> list[tuple[str, dict]]:
    """The config files to merge, in order, as ``(path, mapping)`` with ``base:`` resolved and removed.

    Each file in ``files`` comes after its ``base:`` chain (paths relative to the naming file); a base
    already in the stack is not merged again (``config/config.yaml`` + ``--configfile config/quick.yaml``
    is config.yaml then quick.yaml).  Every file is parsed strictly (:func:`read_yaml`: duplicate keys
    rejected).  Raises :class:`ConfigError` naming the file on a missing base, a cycle or a non-mapping.
    """
    out: list[tuple[str, dict]] = []
    merged: set[Path] = set()

    def add(path: str, chain: tuple[Path, ...], explicit: bool) -> None:
        real = Path(path).resolve()
        if real in chain:
            names = " -> ".join([*(str(c) for c in chain), str(real)])
            raise ConfigError(f"{path}: {BASE_KEY}: cycle of base files ({names})", key=(BASE_KEY,))
        if real in merged and not explicit:
            return
        doc = read_yaml(path)
        doc = {} if doc is None else doc
        if not isinstance(doc, dict):
            raise ConfigError(f"{path}: top level must be a mapping, got {type(doc).__name__}")
        base = doc.pop(BASE_KEY, None)
        if base is not None:
            if not isinstance(base, str) or not base.strip():
                raise ConfigError(f"{path}: {BASE_KEY}: must be a file path, got {base!r}", key=(BASE_KEY,))
            below = os.path.normpath(os.path.join(os.path.dirname(path), base))
            if not Path(below).is_file():
                raise ConfigError(f"{path}: {BASE_KEY}: file {below} not found", key=(BASE_KEY,))
            add(below, (*chain, real), explicit=False)
        merged.add(real)
        out.append((path, doc))

    for f in files:
        add(str(f), (), explicit=True)
    return out


def merge_config_files(files: list[str | os.PathLike] | tuple[str | os.PathLike, ...]) -> dict[str, Any]:
    """The raw merged mapping of ``files`` (:func:`read_layers`, then :func:`overlay`), not validated."""
    cfg: dict[str, Any] = {}
    for _, doc in read_layers(files):
        cfg = overlay(cfg, doc)
    return cfg


def load_config_files(
    files: list[str | os.PathLike] | tuple[str | os.PathLike, ...], overrides: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Merge ``files`` (base chains included) and then ``overrides`` (Snakemake's ``--config``), fill
    defaults, validate, cross-check; a :class:`ConfigError` names the file (or ``--config``) that set the
    offending key, else every file of the stack.
    """
    layers = read_layers(files)
    cfg: dict[str, Any] = {}
    for _, doc in layers:
        cfg = overlay(cfg, doc)
    cfg = overlay(cfg, overrides or {})
    try:
        return _validate(cfg, "config", partial=False)
    except ConfigError as exc:
        paths = [p for p, _ in layers]
        src = (
            "--config"
            if _defines(overrides or {}, exc.key)
            else locate_key(paths, exc.key) or " + ".join(paths) or "config"
        )
        raise ConfigError(f"{src}{str(exc).removeprefix('config')}", key=exc.key) from None


def _defines(node: Any, key: tuple[str | int, ...] | None) -> bool:
    """Whether the nested mapping/list ``node`` has the key path ``key``."""
    if not key:
        return False
    for part in key:
        if isinstance(node, Mapping) and part in node:
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and part < len(node):
            node = node[part]
        else:
            return False
    return True


def _with_defaults(cls: type) -> type:
    """A validator class that fills ``default:`` values of missing properties while validating."""
    validate_properties = cls.VALIDATORS["properties"]

    def properties(validator, props, instance, schema):  # type: ignore[no-untyped-def]
        if validator.is_type(instance, "object"):
            for name, sub in props.items():
                if isinstance(sub, dict) and "default" in sub and name not in instance:
                    instance[name] = copy.deepcopy(sub["default"])
        yield from validate_properties(validator, props, instance, schema)

    return jsonschema.validators.extend(cls, {"properties": properties})


_Validator = _with_defaults(jsonschema.Draft202012Validator)


def _key_path(parts: Any) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "<top level>"


def _join(path: str, key: str) -> str:
    return key if path == "<top level>" else f"{path}.{key}"


def _short(text: str) -> str:
    text = " ".join(text.split())
    return text if len(text) <= _MAX_MSG else text[: _MAX_MSG - 3] + "..."


def _error_key(err: jsonschema.ValidationError) -> tuple[str | int, ...]:
    """Key path of an error, including the unknown/missing key for additionalProperties/required."""
    parts = tuple(err.absolute_path)
    if err.validator == "additionalProperties" and isinstance(err.instance, dict):
        known = set((err.schema.get("properties") or {}).keys())
        unknown = sorted(str(k) for k in err.instance if k not in known)
        return parts + tuple(unknown[:1])
    if err.validator == "required" and isinstance(err.instance, dict):
        missing = [k for k in err.validator_value if k not in err.instance]
        return parts + tuple(missing[:1])
    return parts


def _format_error(err: jsonschema.ValidationError) -> str:
    path = _key_path(err.absolute_path)
    if err.validator == "additionalProperties" and isinstance(err.instance, dict):
        known = set((err.schema.get("properties") or {}).keys())
        unknown = sorted(k for k in err.instance if k not in known)
        if unknown and err.schema.get("additionalProperties") is False:
            key = str(unknown[0])
            hint = difflib.get_close_matches(key, sorted(known), n=1)
            tail = f" (did you mean '{hint[0]}'?)" if hint else f" (allowed: {', '.join(sorted(known))})"
            return _short(f"{_join(path, key)}: unknown key{tail}")
    if (
        err.validator == "required"
        and isinstance(err.validator_value, list)
        and isinstance(err.instance, dict)
    ):
        missing = [k for k in err.validator_value if k not in err.instance]
        if missing:
            return f"{_join(path, missing[0])}: missing key"
    if err.validator in ("minItems", "maxItems") and isinstance(err.instance, list):
        bound = "at least" if err.validator == "minItems" else "at most"
        return f"{path}: has {len(err.instance)} items, needs {bound} {err.validator_value}"
    return _short(f"{path}: {err.message}")


def _sort_key(err: jsonschema.ValidationError) -> tuple:
    return (tuple(str(p) for p in err.absolute_path), str(err.validator))


def load_config(
    path_or_dict: str | os.PathLike | dict[str, Any], *, partial: bool = False, source: str | None = None
) -> dict[str, Any]:
    """Load a config file (or take a dict), fill defaults, validate, cross-check; return a new dict.

    A file is merged over its ``base:`` chain first (:func:`read_layers`); an error names the file of
    the stack that set the offending key.  ``partial=True`` accepts a subset of the top-level sections
    (what a rule passes to its CLI command): present sections are validated in full, missing ones are
    not required, cross-checks between sections run only when both are present.  Raises
    :class:`ConfigError` (one line) on any problem.
    """
    if isinstance(path_or_dict, dict):
        return _validate(copy.deepcopy(path_or_dict), source or "config", partial)
    src = source or str(path_or_dict)
    layers = read_layers([path_or_dict])
    cfg: dict[str, Any] = {}
    for _, doc in layers:
        cfg = overlay(cfg, doc)
    try:
        return _validate(cfg, src, partial)
    except ConfigError as exc:
        where = locate_key([p for p, _ in layers], exc.key) if len(layers) > 1 else None
        if where is None or where == src:
            raise
        raise ConfigError(where + str(exc).removeprefix(src), key=exc.key) from None


def _validate(cfg: Any, src: str, partial: bool) -> dict[str, Any]:
    """Fill defaults into ``cfg`` in place, validate it against the schema, cross-check; return it."""
    if not isinstance(cfg, dict):
        raise ConfigError(f"{src}: top level must be a mapping, got {type(cfg).__name__}")
    schema = load_schema()
    if partial:
        # absent sections are neither required nor filled with defaults; unknown keys still fail
        props = {
            k: v if k in cfg else {kk: vv for kk, vv in v.items() if kk != "default"}
            for k, v in schema["properties"].items()
        }
        schema = dict(schema, required=[], properties=props)
    errors = sorted(_Validator(schema).iter_errors(cfg), key=_sort_key)
    if errors:
        raise ConfigError(f"{src}: {_format_error(errors[0])}", key=_error_key(errors[0]))
    check_consistency(cfg, src)
    return cfg


def _multiple(x: float, dt: float) -> bool:
    n = round(x / dt)
    return n >= 1 and math.isclose(n * dt, x, rel_tol=1e-9, abs_tol=1e-12)


def _non_finite(node: Any, key: str = "") -> tuple[str, float] | None:
    """(key, value) of the first NaN or infinite number in a config tree (JSON Schema bounds let NaN
    through: every comparison with it is false), or None."""
    if isinstance(node, float) and not math.isfinite(node):
        return key, node
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        found = _non_finite(v, f"{key}[{k}]" if isinstance(k, int) else f"{key}.{k}" if key else str(k))
        if found:
            return found
    return None


def check_consistency(cfg: dict[str, Any], source: str = "config") -> None:
    """Cross-field rules the schema cannot express; one-line :class:`ConfigError` naming the key."""

    def fail(key: str, msg: str) -> None:
        parts = tuple(int(p) if p.isdigit() else p for p in key.replace("[", ".").replace("]", "").split("."))
        raise ConfigError(f"{source}: {key}: {msg}", key=parts)

    bad = _non_finite(cfg)
    if bad:
        fail(bad[0], f"{bad[1]} is not a finite number")

    bound = (cfg.get("mdp") or {}).get("action_bound_m")
    if bound is not None and bound > PLC_MAX_STEP_M:
        fail(
            "mdp.action_bound_m",
            f"{bound:g} m is above {PLC_MAX_STEP_M:g} m, the PLC program's per-action limit "
            f"({PLC_MAX_STEP_M * 1e3:g} mm per axis); the config may only lower it",
        )

    col = cfg.get("collect")
    if col is not None:
        for kind in ("linear", "circular"):
            c = col[kind]
            if not _multiple(c["dt_action"], c["dt_dynamics"]):
                fail(
                    f"collect.{kind}.dt_action",
                    f"{c['dt_action']} s is not a multiple of dt_dynamics {c['dt_dynamics']} s",
                )
            if c["m_range"][0] > c["m_range"][1]:
                fail(f"collect.{kind}.m_range", f"low {c['m_range'][0]} exceeds high {c['m_range'][1]}")
            if c["m_redraw_cycles"] and c["m_walk_frac"]:
                fail(f"collect.{kind}.m_walk_frac", "set either m_redraw_cycles or m_walk_frac, not both")
        e = col["experiment"]
        if not _multiple(e["dt_action"], e["dt_plc"]):
            fail(
                "collect.experiment.dt_action",
                f"{e['dt_action']} s is not a multiple of dt_plc {e['dt_plc']} s",
            )
        if round(e["dt_action"] / e["dt_plc"]) != e["segments"]:
            fail(
                "collect.experiment.segments",
                f"{e['segments']} != dt_action / dt_plc = "
                f"{round(e['dt_action'] / e['dt_plc'])} (eq. 16: one segment per PLC cycle)",
            )
        if e["m_range"][0] > e["m_range"][1]:
            fail("collect.experiment.m_range", f"low {e['m_range'][0]} exceeds high {e['m_range'][1]}")
        if e["m_redraw_cycles"] and e["m_walk_frac"]:
            fail("collect.experiment.m_walk_frac", "set either m_redraw_cycles or m_walk_frac, not both")
    tr = cfg.get("trajectories")
    if tr is not None and col is not None:
        for kind in ("linear", "circular"):
            want = col[kind]["steps"] * col[kind]["dt_action"]
            got = tr[kind]["duration_s"]
            if not math.isclose(got, want, rel_tol=1e-9):
                fail(
                    f"trajectories.{kind}.duration_s",
                    f"{got} s must equal collect.{kind}.steps x dt_action = {want:g} s (one episode)",
                )
        dt = col["experiment"]["dt_action"]
        ex = tr["experiment"]
        checks = [("trajectories.experiment.dwell_s", ex["dwell_s"])] if ex["dwell_s"] > 0 else []
        for i, p in enumerate(ex["paths"]):
            checks += [
                (f"trajectories.experiment.paths[{i}].parts[{j}].duration_s", q["duration_s"])
                for j, q in enumerate(p["parts"])
            ]
            checks.append((f"trajectories.experiment.paths[{i}].homing_s", p["homing_s"]))
        checks.append(("trajectories.experiment.test_line.duration_s", ex["test_line"]["duration_s"]))
        if ex["test_line"]["hold_s"] > 0:
            checks.append(("trajectories.experiment.test_line.hold_s", ex["test_line"]["hold_s"]))
        for key, val in checks:
            if not _multiple(val, dt):
                fail(key, f"{val} s is not a multiple of collect.experiment.dt_action {dt} s")
    gen = cfg.get("generalisation")
    if gen is not None:
        seen: dict[str, str] = {}
        prefixes = {"lab_lines": "gen_lab", "sim_lines": "gen_line", "sim_arcs": "gen_arc"}
        for key, prefix in prefixes.items():
            for i, e in enumerate(gen.get(key, [])):
                where = f"generalisation.{key}[{i}]"
                name = e.get("name") or f"{prefix}_{i + 1}"
                if name in seen:
                    fail(f"{where}.name" if "name" in e else where, f"name {name!r} is also {seen[name]}")
                seen[name] = where
                if col is None:
                    continue
                kind = {"lab_lines": "experiment", "sim_lines": "linear", "sim_arcs": "circular"}[key]
                dt = col[kind]["dt_action"]
                for dkey in ("duration_s", "hold_s"):
                    val = e.get(dkey)
                    if val and not _multiple(val, dt):
                        fail(
                            f"{where}.{dkey}", f"{val} s is not a multiple of collect.{kind}.dt_action {dt} s"
                        )
    if tr is not None:
        names = [p["name"] for p in tr["experiment"]["paths"]]
        for i, n in enumerate(names):
            if n in names[:i]:
                fail(f"trajectories.experiment.paths[{i}].name", f"duplicate path name {n!r}")
            if n == "test_line" or n.startswith(("linear_", "circular_")):
                fail(f"trajectories.experiment.paths[{i}].name", f"{n!r} is reserved for another set")


def subset(cfg: dict[str, Any], keys: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """The top-level sections ``keys`` of ``cfg`` (deep copy), in the given order (what a rule passes on)."""
    return {k: copy.deepcopy(cfg[k]) for k in keys if k in cfg}


def locate_key(files: list[str | os.PathLike], key: tuple[str | int, ...] | None) -> str | None:
    """The last of ``files`` (later files override earlier ones) whose YAML defines ``key``; else None.

    Names the file to blame when a merged config (Snakemake's ``configfile:`` + ``--configfile``) fails.
    """
    if not key:
        return None
    for f in reversed([str(f) for f in files]):
        try:
            node: Any = read_yaml(f)
        except ConfigError:
            continue
        for part in key:
            if isinstance(node, dict) and part in node:
                node = node[part]
            elif isinstance(node, list) and isinstance(part, int) and part < len(node):
                node = node[part]
            else:
                break
        else:
            return f
    return None
