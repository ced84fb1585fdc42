"""Robot models: geometry, inertia, cables, winches and the reality gap, loaded from ``config/robots/*.yaml``.

A robot YAML is the single source of every number about a robot; nothing else hard-codes geometry.
SI units throughout (m, kg, N, s, rad).  ``load_robot`` validates shapes, units and limits and raises
:class:`RobotConfigError` with one line naming the file and the field.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np

from cdprl.config import ConfigError, read_yaml
from cdprl.errors import CdprlError

__all__ = ["Robot", "RobotConfigError", "load_robot", "robot_search_dirs"]


class RobotConfigError(CdprlError, ValueError):
    """A robot file is missing, malformed or physically inconsistent."""


@dataclass(frozen=True)
class Robot:
    """A fully constrained CDPR as the controllers (nominal model) know it.

    Arrays: ``base_anchors`` a_i (m, 3) and ``platform_anchors`` b_i (m, 3) in metres, b_i in the platform
    frame whose origin is the pose position; ``com`` (3,) m in the platform frame; ``inertia`` (3, 3) kg m^2
    about the COM.  ``reality`` holds the plant's deviations from this model (see :mod:`cdprl.reality`).
    """

    name: str
    base_anchors: np.ndarray
    platform_anchors: np.ndarray
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    gravity: float
    f_min: float
    f_max: float
    home: np.ndarray
    workspace_lower: np.ndarray
    workspace_upper: np.ndarray
    cable: dict[str, float]
    winch: dict[str, Any]
    reality: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_cables(self) -> int:
        return int(self.base_anchors.shape[0])

    def with_reality(self, reality: dict[str, Any]) -> Robot:
        """A copy whose reality section is replaced (used by ablations such as ``no_reality_gap``)."""
        raw = copy.deepcopy(self.raw)
        raw["reality"] = copy.deepcopy(reality)
        return _from_dict(raw, self.source)

    def to_dict(self) -> dict[str, Any]:
        """The robot as plain data (what provenance sidecars record)."""
        return copy.deepcopy(self.raw)


def robot_search_dirs() -> list[Path]:
    """Folders searched for ``NAME.yaml``: $CDPRL_ROBOTS, ./config/robots, the checkout's config/robots."""
    dirs = []
    if env := os.environ.get("CDPRL_ROBOTS"):
        dirs.append(Path(env))
    dirs.append(Path.cwd() / "config" / "robots")
    dirs.append(Path(__file__).resolve().parents[2] / "config" / "robots")
    return dirs


def _resolve(name_or_path: str | os.PathLike) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise RobotConfigError(f"{p}: robot file not found")
        return p
    for d in robot_search_dirs():
        cand = d / f"{name_or_path}.yaml"
        if cand.is_file():
            return cand
    where = ", ".join(str(d) for d in robot_search_dirs())
    raise RobotConfigError(f"robot '{name_or_path}': no {name_or_path}.yaml in {where}")


def load_robot(name_or_path: str | os.PathLike | dict[str, Any]) -> Robot:
    """Load and validate a robot model by name (``ipanema2_caspr``), by path, or from a parsed dict."""
    if isinstance(name_or_path, dict):
        return _from_dict(copy.deepcopy(name_or_path), "<dict>")
    path = _resolve(name_or_path)
    try:
        data = read_yaml(path)  # duplicate keys rejected
    except ConfigError as exc:
        raise RobotConfigError(str(exc)) from None
    if not isinstance(data, dict):
        raise RobotConfigError(f"{path}: top level must be a mapping")
    return _from_dict(data, str(path))


def _arr(data: dict, key: str, shape: tuple[int | None, ...], src: str) -> np.ndarray:
    if key not in data:
        raise RobotConfigError(f"{src}: missing field '{key}'")
    try:
        a = np.asarray(data[key], dtype=float)
    except (TypeError, ValueError):
        raise RobotConfigError(f"{src}: field '{key}' must be numeric") from None
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape, strict=True)):
        want = "x".join("n" if s is None else str(s) for s in shape)
        raise RobotConfigError(f"{src}: field '{key}' has shape {a.shape}, expected ({want})")
    if not np.all(np.isfinite(a)):
        raise RobotConfigError(f"{src}: field '{key}' contains non-finite values")
    return a


def _pos(data: dict, key: str, src: str, allow_zero: bool = False) -> float:
    if key not in data:
        raise RobotConfigError(f"{src}: missing field '{key}'")
    v = data[key]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise RobotConfigError(f"{src}: field '{key}' must be a number, got {v!r}")
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise RobotConfigError(f"{src}: field '{key}' must be {'>= 0' if allow_zero else '> 0'}, got {v}")
    return float(v)


def _num(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "number"}
    if lo is not None:
        out["exclusiveMinimum" if lo_open else "minimum"] = lo
    if hi is not None:
        out["maximum"] = hi
    return out


def _obj(props: dict[str, Any]) -> dict[str, Any]:
    return {"type": "object", "additionalProperties": False, "properties": props}


_GAP = {"enabled": {"type": "boolean"}}
#: The robot file's closed schema: names and signs/ranges (shapes and cross-checks follow in _from_dict).
ROBOT_SCHEMA: dict[str, Any] = _obj(
    {
        "name": {"type": "string", "minLength": 1},
        "description": {"type": "string"},
        "base_anchors": {"type": "array"},
        "platform_anchors": {"type": "array"},
        "mass": _num(0, lo_open=True),
        "com": {"type": "array"},
        "inertia": {"type": "array"},
        "gravity": _num(0, lo_open=True),
        "f_min": _num(0),
        "f_max": _num(0, lo_open=True),
        "home": {"type": "array"},
        "workspace": _obj({"lower": {"type": "array"}, "upper": {"type": "array"}}),
        "cable": _obj(
            {
                "stiffness": _num(0, lo_open=True),
                "damping_ratio": _num(0),
                "linear_density": _num(0),
                "bending_stiffness": _num(0),
            }
        ),
        "winch": _obj(
            {
                "drum_radius": _num(0, lo_open=True),
                "reflected_mass": _num(0, lo_open=True),
                "encoder_counts_per_rev": {"type": "integer", "minimum": 1},
                "control_period": _num(0, lo_open=True),
                "servo": _obj(
                    {
                        "position_gain": _num(0, lo_open=True),
                        "velocity_gain": _num(0, lo_open=True),
                        "integral_time": _num(0, lo_open=True),
                    }
                ),
            }
        ),
        "reality": _obj(
            {
                "seed": {"type": "integer", "minimum": 0},
                "stiffness": _obj({**_GAP, "scale": _num(0, 10, lo_open=True)}),
                # a drum radius / encoder scale error beyond +-20 % is a wrong unit, not a calibration error
                "drum_radius": _obj({**_GAP, "rel": {"type": "array", "items": _num(-0.2, 0.2)}}),
                "anchors": _obj({**_GAP, "base_sigma": _num(0, 0.1), "platform_sigma": _num(0, 0.1)}),
                "pulley": _obj({**_GAP, "radius": _num(0, 0.5)}),
                "payload": _obj(
                    {**_GAP, "rel": _num(-0.5, 1.0), "com_offset": {"type": "array", "items": _num(-1, 1)}}
                ),
                "servo_lag": _obj(_GAP),
                "sensor_noise": _obj(
                    {
                        **_GAP,
                        "tension_sigma": _num(0),
                        "tension_bias_rel": _num(0, 0.5),
                        "mocap_sigma": _num(0, 0.01),
                    }
                ),
            }
        ),
    }
)
ROBOT_SCHEMA["required"] = ["name", "base_anchors", "platform_anchors", "mass", "com", "inertia"]


def _check_schema(data: dict[str, Any], src: str) -> None:
    """One-line :class:`RobotConfigError` naming the file and key of the first schema violation."""
    from cdprl.config import _format_error, _sort_key

    errs = sorted(jsonschema.Draft202012Validator(ROBOT_SCHEMA).iter_errors(data), key=_sort_key)
    if errs:
        raise RobotConfigError(f"{src}: {_format_error(errs[0])}")


def _from_dict(data: dict[str, Any], src: str) -> Robot:
    _check_schema(data, src)
    a = _arr(data, "base_anchors", (None, 3), src)
    m_cables = a.shape[0]
    b = _arr(data, "platform_anchors", (m_cables, 3), src)
    if m_cables < 7:
        raise RobotConfigError(
            f"{src}: field 'base_anchors' has {m_cables} cables; a fully constrained "
            "spatial robot needs at least 7"
        )
    inertia = _arr(data, "inertia", (3, 3), src)
    if not np.allclose(inertia, inertia.T) or np.any(np.linalg.eigvalsh(inertia) <= 0):
        raise RobotConfigError(f"{src}: field 'inertia' must be symmetric positive definite [kg m^2]")
    f_min = _pos(data, "f_min", src, allow_zero=True)
    f_max = _pos(data, "f_max", src)
    if f_max <= f_min:
        raise RobotConfigError(f"{src}: field 'f_max' ({f_max} N) must exceed 'f_min' ({f_min} N)")
    ws = data.get("workspace")
    if not isinstance(ws, dict):
        raise RobotConfigError(f"{src}: missing field 'workspace' (mapping with 'lower' and 'upper')")
    lo = _arr(ws, "lower", (6,), f"{src} [workspace]")
    hi = _arr(ws, "upper", (6,), f"{src} [workspace]")
    if np.any(hi <= lo):
        raise RobotConfigError(f"{src}: field 'workspace': every upper bound must exceed its lower bound")
    home = _arr(data, "home", (6,), src)
    if np.any(home < lo) or np.any(home > hi):
        raise RobotConfigError(f"{src}: field 'home' {home.tolist()} lies outside the workspace box")
    cable = data.get("cable")
    if not isinstance(cable, dict):
        raise RobotConfigError(f"{src}: missing field 'cable'")
    for k in ("stiffness", "damping_ratio", "linear_density", "bending_stiffness"):
        _pos(cable, k, f"{src} [cable]", allow_zero=k != "stiffness")
    winch = data.get("winch")
    if not isinstance(winch, dict):
        raise RobotConfigError(f"{src}: missing field 'winch'")
    for k in ("drum_radius", "reflected_mass", "encoder_counts_per_rev", "control_period"):
        _pos(winch, k, f"{src} [winch]")
    servo = winch.get("servo")
    if not isinstance(servo, dict):
        raise RobotConfigError(f"{src}: missing field 'winch.servo'")
    for k in ("position_gain", "velocity_gain", "integral_time"):
        _pos(servo, k, f"{src} [winch.servo]")
    reality = data.get("reality", {}) or {}
    if not isinstance(reality, dict):
        raise RobotConfigError(f"{src}: field 'reality' must be a mapping")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise RobotConfigError(f"{src}: missing field 'name'")
    return Robot(
        name=name,
        base_anchors=a,
        platform_anchors=b,
        mass=_pos(data, "mass", src),
        com=_arr(data, "com", (3,), src),
        inertia=inertia,
        gravity=_pos(data, "gravity", src),
        f_min=f_min,
        f_max=f_max,
        home=home,
        workspace_lower=lo,
        workspace_upper=hi,
        cable={k: float(v) for k, v in cable.items()},
        winch=copy.deepcopy(winch),
        reality=copy.deepcopy(reality),
        source=src,
        raw=data,
    )
