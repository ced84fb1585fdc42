"""The reality gap: how the plant differs from the nominal model the controllers use (docs/design.md §3.5).

A robot YAML's ``reality`` section lists each difference with its magnitude; every one can be switched off
alone (``enabled: false`` in the YAML, or ``switch_off`` here), which is how the gap table of
docs/deviations.md is measured.  :func:`true_model` turns the section into the concrete numbers the plant
uses (anchor offsets are drawn once from ``seed`` so a robot's "true" geometry is fixed and reproducible).

Gaps (all optional; absent = no gap):

``stiffness``        true axial stiffness EA = ``scale`` x nominal (rope modulus known to ~15-25 %)
``drum_radius``      per-winch relative drum-radius / encoder-scale error ``rel`` (list of 8) -> a cable
                     paid out by Delta l on the encoder really moves (1 + rel_i) Delta l
``anchors``          base / platform anchor calibration error: per-anchor offsets drawn N(0, sigma) [m]
``pulley``           swivelling pulleys of radius ``radius`` [m] at the base anchors: the cable leaves the
                     pulley at a pose-dependent exit point and wraps around it (the nominal model uses a_i)
``payload``          true platform mass = nominal x (1 + ``rel``), COM shifted by ``com_offset`` [m];
                     ``true_model(..., payload_rel=x)`` replaces ``rel`` by x for one evaluation (the
                     generalisation stage's payloads) without touching the robot file
``servo_lag``        the drive's position loop has no velocity feed-forward: following error v / K_v
``sensor_noise``     tension noise ``tension_sigma`` [N] + per-cable bias ``tension_bias_rel``,
                     motion-capture noise ``mocap_sigma`` [m]; encoders are always quantised
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from cdprl.errors import CdprlError
from cdprl.robot import Robot

__all__ = ["GAPS", "TrueModel", "true_model"]

GAPS = ("stiffness", "drum_radius", "anchors", "pulley", "payload", "servo_lag", "sensor_noise")


@dataclass(frozen=True)
class TrueModel:
    """The plant's actual parameters (SI). Arrays have one row per cable."""

    base_anchors: np.ndarray  # (m, 3) m
    platform_anchors: np.ndarray  # (m, 3) m, platform frame
    mass: float  # kg
    com: np.ndarray  # (3,) m, platform frame
    stiffness: float  # EA [N]
    drum_scale: np.ndarray  # (m,) true paid-out length per encoder length (1 + rel)
    pulley_radius: float  # m, 0 = no pulleys
    pulley_axes: np.ndarray  # (m, 3) unit swivel axis, pointing to where the cable comes from
    servo_lag: bool  # True: no velocity feed-forward in the drive position loop
    tension_sigma: float  # N
    tension_bias: np.ndarray  # (m,) relative bias of each tension sensor
    mocap_sigma: float  # m
    enabled: tuple[str, ...]


def _section(reality: dict, name: str, off: set[str]) -> dict | None:
    sec = reality.get(name)
    if sec is None or name in off:
        return None
    if not isinstance(sec, dict):
        raise CdprlError(f"reality.{name}: must be a mapping")
    if not sec.get("enabled", True):
        return None
    return sec


def _num(sec: dict, key: str, name: str, default: float | None = None) -> float:
    if key not in sec:
        if default is None:
            raise CdprlError(f"reality.{name}.{key}: missing")
        return default
    v = sec[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
        raise CdprlError(f"reality.{name}.{key}: must be a finite number, got {v!r}")
    return float(v)


def true_model(
    robot: Robot, switch_off: Iterable[str] = (), enabled: bool = True, payload_rel: float | None = None
) -> TrueModel:
    """The plant's true parameters from ``robot.reality`` with the gaps in ``switch_off`` removed.

    ``enabled=False`` removes every gap (plant = nominal model; encoders still quantised).
    ``payload_rel``: the true payload relative to the nominal mass, replacing ``reality.payload.rel``
    (true mass = nominal x (1 + payload_rel); the file's ``com_offset`` is kept while the payload gap is
    on). It applies even where the payload gap is absent, off or ``enabled=False`` (then the COM is the
    nominal one); the controllers keep the nominal model either way.
    """
    off = set(switch_off)
    unknown = off - set(GAPS)
    if unknown:
        raise CdprlError(f"reality: unknown gap(s) {sorted(unknown)}; known: {list(GAPS)}")
    reality = robot.reality if enabled else {}
    extra = set(reality) - set(GAPS) - {"seed"}
    if extra:
        raise CdprlError(f"{robot.source}: reality: unknown key(s) {sorted(extra)}; known: {list(GAPS)}")
    m = robot.n_cables
    rng = np.random.default_rng(int(reality.get("seed", 0)))
    on: list[str] = []

    a, b = robot.base_anchors.copy(), robot.platform_anchors.copy()
    draws_a, draws_b = rng.normal(size=(m, 3)), rng.normal(size=(m, 3))  # drawn always: stable streams
    if sec := _section(reality, "anchors", off):
        a = a + _num(sec, "base_sigma", "anchors") * draws_a
        b = b + _num(sec, "platform_sigma", "anchors", 0.0) * draws_b
        on.append("anchors")

    ea = robot.cable["stiffness"]
    if sec := _section(reality, "stiffness", off):
        ea *= _num(sec, "scale", "stiffness")
        on.append("stiffness")

    drum = np.ones(m)
    if sec := _section(reality, "drum_radius", off):
        rel = np.asarray(sec.get("rel"), dtype=float)
        if rel.shape != (m,):
            raise CdprlError(f"reality.drum_radius.rel: need {m} values, got shape {rel.shape}")
        drum = 1.0 + rel
        on.append("drum_radius")

    pulley_r, axes = 0.0, np.zeros((m, 3))
    if sec := _section(reality, "pulley", off):
        pulley_r = _num(sec, "radius", "pulley")
        # cables of the upper anchors come down from winches above, lower ones up from below
        up = robot.base_anchors[:, 2] > np.mean(robot.base_anchors[:, 2])
        axes[:, 2] = np.where(up, 1.0, -1.0)
        on.append("pulley")

    mass, com = robot.mass, robot.com.copy()
    if sec := _section(reality, "payload", off):
        mass *= 1.0 + _num(sec, "rel", "payload")
        com = com + np.asarray(sec.get("com_offset", [0.0, 0.0, 0.0]), dtype=float)
        on.append("payload")
    if payload_rel is not None:
        rel = float(payload_rel)
        if not np.isfinite(rel) or rel <= -1.0:
            raise CdprlError(f"payload_rel: must be a finite number > -1, got {payload_rel!r}")
        mass = robot.mass * (1.0 + rel)
        if "payload" not in on:
            on.append("payload")

    lag = _section(reality, "servo_lag", off) is not None
    if lag:
        on.append("servo_lag")

    t_sig, bias, mo_sig = 0.0, np.zeros(m), 0.0
    if sec := _section(reality, "sensor_noise", off):
        t_sig = _num(sec, "tension_sigma", "sensor_noise")
        bias = _num(sec, "tension_bias_rel", "sensor_noise", 0.0) * rng.normal(size=m)
        mo_sig = _num(sec, "mocap_sigma", "sensor_noise", 0.0)
        on.append("sensor_noise")

    return TrueModel(
        base_anchors=a,
        platform_anchors=b,
        mass=mass,
        com=com,
        stiffness=ea,
        drum_scale=drum,
        pulley_radius=pulley_r,
        pulley_axes=axes,
        servo_lag=lag,
        tension_sigma=t_sig,
        tension_bias=bias,
        mocap_sigma=mo_sig,
        enabled=tuple(on),
    )
