"""Reference trajectories: quintic point-to-point moves, circular arcs, dwells, multi-part paths.

Every motion in the paper is planned with a fifth-order (quintic) profile (§3.5, §4.1): a segment of
duration T moves along its geometry with the path parameter s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = t/T, so that
position, velocity and acceleration are continuous and velocity and acceleration vanish at both ends.

Poses are 6-D, q = [x, y, z, α, β, γ] (m, rad) as in :mod:`cdprl.kinematics`.  A line interpolates all six
components with the same s(τ) (component-wise, CASPR's ``quintic_spline_trajectory`` per axis); an arc
moves the position on a circle and keeps the orientation fixed.  A :class:`Trajectory` is a sequence of
segments (lines, arcs, dwells); :func:`sample` turns it into arrays at a fixed time step.

:func:`trajectory_sets` builds every named trajectory of the configuration (docs/design.md §3.6, paper
§3.5/§4.1): linear and circular training/validation sets for the simulation, the five experiment paths
and the test line.  All geometry is RELATIVE to the robot's ``home`` pose; every number comes from the config.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any, Literal

import numpy as np

from cdprl.errors import CdprlError

__all__ = [
    "ArcSegment",
    "DwellSegment",
    "LineSegment",
    "Sampled",
    "Segment",
    "Trajectory",
    "circle_trajectory",
    "line_trajectory",
    "path_trajectory",
    "quintic",
    "sample",
    "trajectory_names",
    "trajectory_sets",
]

Kind = Literal["linear", "circular", "experiment", "test"]
SetName = Literal["train", "val", "test", "gen"]


def quintic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its derivatives ds/dτ, d²s/dτ² (τ clipped to [0, 1]).

    s(0) = 0, s(1) = 1, s'(0) = s'(1) = s''(0) = s''(1) = 0; s(½) = ½; max s' = 15/8 at τ = ½, so a move of
    length D in time T peaks at 1.875·D/T.  Divide s' by T and s'' by T² for time derivatives.
    """
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    t2 = t * t
    s = t2 * t * (10.0 - 15.0 * t + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * t + t2)
    dds = 60.0 * t * (1.0 - 3.0 * t + 2.0 * t2)
    return s, ds, dds


@dataclass(frozen=True)
class LineSegment:
    """Quintic point-to-point move from pose ``start`` to pose ``end`` ((6,), m and rad) in ``duration`` s."""

    start: np.ndarray
    end: np.ndarray
    duration: float
    homing: bool = False

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose, velocity, acceleration (n, 6) at segment-local times ``t`` (n,) s."""
        s, ds, dds = quintic(np.asarray(t, dtype=float) / self.duration)
        d = self.end - self.start
        pos = self.start + s[:, None] * d
        vel = (ds / self.duration)[:, None] * d
        acc = (dds / self.duration**2)[:, None] * d
        return pos, vel, acc

    @property
    def end_pose(self) -> np.ndarray:
        return self.end


@dataclass(frozen=True)
class ArcSegment:
    """Circular arc p(θ) = c + r (cos θ·u + sin θ·v), θ = θ0 + sweep·s(t/T), orientation held fixed.

    ``centre`` (3,) m, ``radius`` m, ``start_angle`` θ0 rad, ``sweep`` rad (signed: > 0 turns from u towards
    v, i.e. counter-clockwise seen from +u×v), plane axes ``u``, ``v`` (3,) orthonormal, ``orientation``
    (3,) rad.  Velocity r θ̇ (−sin θ u + cos θ v); acceleration adds the centripetal −r θ̇² (cos θ u + sin θ v).
    """

    centre: np.ndarray
    radius: float
    start_angle: float
    sweep: float
    duration: float
    orientation: np.ndarray
    u: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    v: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    homing: bool = False

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose, velocity, acceleration (n, 6) at segment-local times ``t`` (n,) s."""
        s, ds, dds = quintic(np.asarray(t, dtype=float) / self.duration)
        th = self.start_angle + self.sweep * s
        thd = self.sweep * ds / self.duration
        thdd = self.sweep * dds / self.duration**2
        radial = np.cos(th)[:, None] * self.u + np.sin(th)[:, None] * self.v
        tangent = -np.sin(th)[:, None] * self.u + np.cos(th)[:, None] * self.v
        n = th.shape[0]
        pos = np.zeros((n, 6))
        vel = np.zeros((n, 6))
        acc = np.zeros((n, 6))
        pos[:, :3] = self.centre + self.radius * radial
        pos[:, 3:] = self.orientation
        vel[:, :3] = self.radius * thd[:, None] * tangent
        acc[:, :3] = self.radius * (thdd[:, None] * tangent - (thd**2)[:, None] * radial)
        return pos, vel, acc

    @property
    def end_pose(self) -> np.ndarray:
        pos, _, _ = self.evaluate(np.array([self.duration]))
        return pos[0]


@dataclass(frozen=True)
class DwellSegment:
    """The robot holds ``pose`` (6,) still for ``duration`` s (the paper's 1 s stop between path parts)."""

    pose: np.ndarray
    duration: float
    homing: bool = False

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = np.asarray(t).shape[0]
        return np.tile(self.pose, (n, 1)), np.zeros((n, 6)), np.zeros((n, 6))

    @property
    def end_pose(self) -> np.ndarray:
        return self.pose


Segment = LineSegment | ArcSegment | DwellSegment


@dataclass(frozen=True)
class Trajectory:
    """A named reference trajectory: consecutive segments, continuous in pose with zero velocity at joins.

    ``kind`` linear | circular | experiment | test; ``set`` train | val | test | gen (held out, the
    generalisation stage); ``meta`` holds the config
    numbers it was built from (end point, radius, direction, …) for figures and provenance.
    """

    name: str
    kind: Kind
    set: SetName
    segments: tuple[Segment, ...]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        """Total duration in s (sum of the segment durations)."""
        return float(sum(s.duration for s in self.segments))

    @property
    def start_pose(self) -> np.ndarray:
        pos, _, _ = self.segments[0].evaluate(np.array([0.0]))
        return pos[0]

    @property
    def end_pose(self) -> np.ndarray:
        return self.segments[-1].end_pose


@dataclass(frozen=True)
class Sampled:
    """A trajectory sampled every ``dt`` s: ``t`` (N,) s, ``pos``/``vel``/``acc`` (N, 6) in m, m/s, m/s² (and
    rad, rad/s, rad/s²), ``segment`` (N,) index into ``Trajectory.segments``, ``homing`` (N,) bool."""

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    segment: np.ndarray
    homing: np.ndarray


def sample(traj: Trajectory, dt: float) -> Sampled:
    """Sample ``traj`` at t = 0, dt, …, T (both ends included, N = T/dt + 1 samples).

    T must be an integer multiple of ``dt`` (to 1e-9 relative); otherwise :class:`CdprlError`.
    A sample on a segment boundary belongs to the segment that starts there (the last one keeps t = T).
    """
    if not dt > 0:
        raise CdprlError(f"trajectory {traj.name}: dt must be > 0, got {dt}")
    total = traj.duration
    n = round(total / dt)
    if n < 1 or abs(n * dt - total) > 1e-9 * max(total, 1.0):
        raise CdprlError(f"trajectory {traj.name}: duration {total:g} s is not a multiple of dt {dt:g} s")
    t = np.arange(n + 1) * dt
    ends = np.cumsum([s.duration for s in traj.segments])
    starts = ends - np.array([s.duration for s in traj.segments])
    # tolerance so that k*dt landing a rounding error below a boundary counts as on it
    idx = np.searchsorted(ends, t + 1e-9 * dt, side="right")
    idx = np.minimum(idx, len(traj.segments) - 1)
    pos = np.empty((n + 1, 6))
    vel = np.empty((n + 1, 6))
    acc = np.empty((n + 1, 6))
    for k, seg in enumerate(traj.segments):
        mask = idx == k
        if np.any(mask):
            local = np.clip(t[mask] - starts[k], 0.0, seg.duration)
            pos[mask], vel[mask], acc[mask] = seg.evaluate(local)
    homing = np.array([traj.segments[k].homing for k in idx], dtype=bool)
    return Sampled(t=t, pos=pos, vel=vel, acc=acc, segment=idx.astype(int), homing=homing)


# ----------------------------------------------------------------------------------------------------------
# builders


def _offset_pose(home: np.ndarray, offset: Any) -> np.ndarray:
    """Pose = home + offset; ``offset`` is (3,) m (orientation kept at home's) or (6,) m and rad."""
    off = np.asarray(offset, dtype=float)
    pose = np.array(home, dtype=float)
    pose[: off.shape[0]] += off
    return pose


def line_trajectory(
    name: str,
    start: np.ndarray,
    end: np.ndarray,
    duration: float,
    kind: Kind,
    set_: SetName,
    meta: dict[str, Any] | None = None,
) -> Trajectory:
    """One quintic point-to-point move start → end (poses (6,)) lasting ``duration`` s."""
    seg = LineSegment(np.asarray(start, float), np.asarray(end, float), float(duration))
    return Trajectory(name, kind, set_, (seg,), dict(meta or {}))


def circle_trajectory(
    name: str,
    centre_pose: np.ndarray,
    radius: float,
    start_angle: float,
    sweep: float,
    direction: Literal["ccw", "cw"],
    duration: float,
    set_: SetName,
    meta: dict[str, Any] | None = None,
) -> Trajectory:
    """Arc in the horizontal (OXY) plane through ``centre_pose`` (6,), starting at rest at angle
    ``start_angle`` and turning ``sweep`` rad counter-clockwise (``ccw``, seen from +z) or clockwise
    (``cw``), with a quintic angle profile."""
    if direction not in ("ccw", "cw"):
        raise CdprlError(f"trajectory {name}: direction must be 'ccw' or 'cw', got {direction!r}")
    sign = 1.0 if direction == "ccw" else -1.0
    centre_pose = np.asarray(centre_pose, dtype=float)
    seg = ArcSegment(
        centre=centre_pose[:3].copy(),
        radius=float(radius),
        start_angle=float(start_angle),
        sweep=sign * float(sweep),
        duration=float(duration),
        orientation=centre_pose[3:].copy(),
    )
    info = {"radius": float(radius), "direction": direction, **(meta or {})}
    return Trajectory(name, "circular", set_, (seg,), info)


def path_trajectory(
    name: str,
    start: np.ndarray,
    waypoints: list[np.ndarray],
    durations: list[float],
    dwell: float,
    homing_last: bool,
    kind: Kind,
    set_: SetName,
    meta: dict[str, Any] | None = None,
) -> Trajectory:
    """Multi-part path start → waypoints[0] → … with a quintic move per part and a ``dwell`` s stop between
    consecutive parts (none after the last).  ``homing_last`` flags the last part as homing (no behaviour
    policy acts on it, paper §4.1)."""
    if len(waypoints) != len(durations) or not waypoints:
        raise CdprlError(
            f"trajectory {name}: need one duration per waypoint (got {len(durations)} for {len(waypoints)})"
        )
    segs: list[Segment] = []
    here = np.asarray(start, dtype=float)
    for k, (wp, dur) in enumerate(zip(waypoints, durations, strict=True)):
        if k > 0 and dwell > 0:
            segs.append(DwellSegment(here, float(dwell)))
        last = k == len(waypoints) - 1
        wp = np.asarray(wp, dtype=float)
        segs.append(LineSegment(here, wp, float(dur), homing=homing_last and last))
        here = wp
    return Trajectory(name, kind, set_, tuple(segs), dict(meta or {}))


def trajectory_sets(
    cfg: dict[str, Any], robot: Any, kinds: tuple[str, ...] | None = None
) -> dict[str, Trajectory]:
    """Every named trajectory of ``cfg["trajectories"]``, relative to ``robot.home`` (6,), in config order.

    Names: ``linear_train_NN``, ``linear_val_NN``, ``circular_train_NN``, ``circular_val_NN`` (NN from 00),
    the experiment path names of the config, and ``test_line``.  ``kinds`` filters by Trajectory.kind.
    """
    tc = cfg["trajectories"]
    home = np.asarray(robot.home, dtype=float)
    out: dict[str, Trajectory] = {}

    lin = tc["linear"]
    start = _offset_pose(home, lin["start"])
    for set_, key in (("train", "train_ends"), ("val", "val_ends")):
        for k, end in enumerate(lin[key]):
            name = f"linear_{set_}_{k:02d}"
            out[name] = line_trajectory(
                name,
                start,
                _offset_pose(home, end),
                lin["duration_s"],
                "linear",
                set_,
                {"start": list(lin["start"]), "end": list(end)},
            )

    circ = tc["circular"]
    centre = _offset_pose(home, circ["centre"])
    for set_, rkey, dkey in (("train", "train_radii", "directions"), ("val", "val_radii", "val_directions")):
        k = 0
        for r in circ[rkey]:
            for d in circ[dkey]:
                name = f"circular_{set_}_{k:02d}"
                out[name] = circle_trajectory(
                    name,
                    centre,
                    r,
                    circ["start_angle_rad"],
                    circ["sweep_rad"],
                    d,
                    circ["duration_s"],
                    set_,
                    {"centre": list(circ["centre"])},
                )
                k += 1

    exp = tc["experiment"]
    start = _offset_pose(home, exp["start"])
    for path in exp["paths"]:
        wps = [_offset_pose(home, p["to"]) for p in path["parts"]]
        durs = [p["duration_s"] for p in path["parts"]]
        wps.append(home.copy())  # the last part homes the robot (paper §4.1)
        durs.append(path["homing_s"])
        out[path["name"]] = path_trajectory(
            path["name"],
            start,
            wps,
            durs,
            exp["dwell_s"],
            True,
            "experiment",
            "train",
            {"waypoints": [list(p["to"]) for p in path["parts"]]},
        )

    tl = exp["test_line"]
    a, b = _offset_pose(home, tl["start"]), _offset_pose(home, tl["end"])
    segs: list[Segment] = [LineSegment(a, b, float(tl["duration_s"]))]
    if tl["hold_s"] > 0:
        segs.append(DwellSegment(b, float(tl["hold_s"])))
    out["test_line"] = Trajectory(
        "test_line", "test", "test", tuple(segs), {"start": list(tl["start"]), "end": list(tl["end"])}
    )

    if kinds is not None:
        out = {k: v for k, v in out.items() if v.kind in kinds}
    return out


def trajectory_names(cfg: dict[str, Any], kinds: tuple[str, ...] | None = None) -> dict[str, tuple[str, str]]:
    """name -> (kind, set) of every configured trajectory, without a robot (names do not depend on it)."""
    origin = SimpleNamespace(home=np.zeros(6))
    return {n: (t.kind, t.set) for n, t in trajectory_sets(cfg, origin, kinds).items()}
