"""Timeline matching between the PLC log and the motion-capture log (paper §3.3/§4.2).

The two logs run on different computers' clocks. The paper's method (numbers as measured, docs/design.md
§6):

1. c1 = first PLC time with |p - p0| > 0.15 mm; the reference is the PLC position on a 2 ms grid over
   [c1, c1 + 1 s].
2. For every mocap start v in [c1 - 700 ms, c1 + 300 ms] (1 ms steps): interpolate the mocap position at
   v + tau, remove the mean difference (the unknown translation between the frames), cost = mean |d|.
3. argmin, parabolic refinement below the step; offset = v* - c1, i.e. **t_mocap = t_plc + offset_s**.

A failure is flagged (``ok=False`` with a reason), never returned as a silent wrong result: an optimum on
the window edge (the true offset lies outside), a cost above ``max_cost_mm`` (default 1 mm), no motion, or
not enough mocap samples. NaN (occluded) mocap samples and gaps longer than 1.5 frames are ignored.

Extensions (off by default): ``rotation`` — a coarse offset from the cross-correlation of the speeds
(frame invariant) and a Kabsch fit of the rotation between the frames before the window search (a 30 deg
yaw otherwise biases the result); ``drift`` — re-match in windows along the whole log and fit
offset(t) = a + b t (40 ppm over 10 min is 24 ms, about 2 mm at 100 mm/s).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cdprl.errors import CdprlError


@dataclass(frozen=True)
class MatchConfig:
    """Parameters of :func:`match_timelines` (defaults: the paper's values)."""

    onset_m: float = 0.15e-3  # motion threshold for c1
    window_before_s: float = 0.7  # search mocap starts from c1 - this ...
    window_after_s: float = 0.3  # ... to c1 + this
    step_s: float = 1e-3  # search step
    span_s: float = 1.0  # compared duration after each start
    grid_dt_s: float = 2e-3  # reference grid (the PLC cycle)
    max_cost_mm: float = 1.0  # above this the match is rejected
    min_valid_fraction: float = 0.5  # of the compared samples that must be unoccluded
    max_gap_frames: float = 1.5  # mocap gaps longer than this many frame periods are not interpolated
    rotation: bool = False  # estimate the rotation between the frames first (speed xcorr + Kabsch)
    drift: bool = False  # fit clock drift over the whole log
    drift_every_s: float = 5.0  # spacing of the drift windows
    drift_search_s: float = 0.05  # +- search around the predicted offset in each window
    drift_step_s: float = 0.5e-3


@dataclass(frozen=True)
class MatchResult:
    """Outcome of :func:`match_timelines`; ``t_mocap = t_plc + offset_s + drift_ppm*1e-6*(t_plc - c1_s)``."""

    offset_s: float
    cost_mm: float
    c1_s: float
    at_edge: bool
    ok: bool
    reason: str = ""
    valid_fraction: float = 0.0
    translation_m: np.ndarray | None = None  # (3,) p_plc ~ R p_mocap + translation
    rotation: np.ndarray | None = None  # (3, 3) R, when estimated
    drift_ppm: float | None = None
    drift_windows: int = 0
    costs_mm: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)  # cost per start

    def mocap_time(self, t_plc_s: np.ndarray | float) -> np.ndarray:
        """PLC time -> mocap time."""
        b = 0.0 if self.drift_ppm is None else self.drift_ppm * 1e-6
        t = np.asarray(t_plc_s, dtype=float)
        return t + self.offset_s + b * (t - self.c1_s)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary (times in s and ms, costs in mm; NaN/inf -> None)."""

        def num(x: float | None) -> float | None:
            return None if x is None or not np.isfinite(x) else float(x)

        out: dict[str, object] = {
            "ok": self.ok,
            "reason": self.reason,
            "offset_s": num(self.offset_s),
            "offset_ms": num(self.offset_s * 1e3),
            "cost_mm": num(self.cost_mm),
            "c1_s": num(self.c1_s),
            "at_edge": self.at_edge,
            "valid_fraction": num(self.valid_fraction),
            "drift_ppm": num(self.drift_ppm),
            "drift_windows": self.drift_windows,
        }
        if self.translation_m is not None:
            out["translation_m"] = [float(v) for v in self.translation_m]
        if self.rotation is not None:
            out["rotation"] = [[float(v) for v in row] for row in self.rotation]
        return out


def interp_nan(t: np.ndarray, p: np.ndarray, x: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Linear interpolation of ``p`` (n, d) at ``x`` (...); NaN outside [t0, tn], across gaps longer than
    ``max_gap_s`` and next to NaN samples."""
    x = np.asarray(x, dtype=float)
    n = t.shape[0]
    out = np.full((*x.shape, p.shape[1]), np.nan)
    if n < 2:
        return out
    i = np.clip(np.searchsorted(t, x, side="right") - 1, 0, n - 2)
    t0, t1 = t[i], t[i + 1]
    ok = (x >= t[0]) & (x <= t[-1]) & (t1 - t0 <= max_gap_s)
    w = ((x - t0) / np.where(t1 > t0, t1 - t0, 1.0))[..., None]
    val = p[i] * (1.0 - w) + p[i + 1] * w
    out[ok] = val[ok]
    return out


def _window_costs(m: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For mocap samples ``m`` (S, K, 3) against the reference ``ref`` (K, 3): mean |d - mean d| (m) per
    start, the valid (unoccluded) fraction, and the mean difference ref - mocap (the frame translation)."""
    d = ref[None] - m
    valid = ~np.isnan(d).any(axis=2)
    nv = valid.sum(axis=1)
    d0 = np.where(valid[..., None], d, 0.0)
    mean = d0.sum(axis=1) / np.maximum(nv, 1)[:, None]
    e = np.linalg.norm(d0 - mean[:, None, :], axis=2) * valid
    cost = np.where(nv > 0, e.sum(axis=1) / np.maximum(nv, 1), np.inf)
    return cost, nv / ref.shape[0], mean


def _sample_starts(mt, mp, starts: np.ndarray, tau: np.ndarray, step: float, gap: float) -> np.ndarray:
    """Mocap at starts[:, None] + tau[None, :] -> (S, K, 3). When tau is on a multiple of the start step
    (2 ms vs 1 ms) every time lies on one lattice: interpolate ~S + 2K points once and gather."""
    r = (tau[1] - tau[0]) / step if tau.size > 1 else 0.0
    taus_on_grid = tau.size > 1 and abs(r - round(r)) < 1e-9 and np.allclose(np.diff(tau), tau[1] - tau[0])
    if not taus_on_grid or round(r) < 1 or abs(tau[0] / step - round(tau[0] / step)) > 1e-9:
        return interp_nan(mt, mp, starts[:, None] + tau[None, :], gap)
    r, k0 = int(round(r)), int(round(tau[0] / step))
    lattice = starts[0] + step * np.arange(starts.size + k0 + r * (tau.size - 1))
    values = interp_nan(mt, mp, lattice, gap)
    return values[np.arange(starts.size)[:, None] + k0 + r * np.arange(tau.size)[None, :]]


def _onset(t: np.ndarray, p: np.ndarray, threshold: float) -> float | None:
    moved = np.linalg.norm(p - p[0], axis=1) > threshold
    return float(t[np.argmax(moved)]) if moved.any() else None


def _search(
    plc_t, plc_p, mt, mp, t0: float, lo: float, hi: float, step: float, cfg: MatchConfig, gap: float
) -> tuple[float, float, float, bool, np.ndarray, np.ndarray]:
    """Best mocap start v in [lo, hi] for the PLC stretch [t0, t0 + span].

    Returns (v, cost, valid fraction, on edge, mean difference, cost per start)."""
    tau = np.arange(0.0, cfg.span_s + 1e-12, cfg.grid_dt_s)
    ref = interp_nan(plc_t, plc_p, t0 + tau, np.inf)
    keep = ~np.isnan(ref).any(axis=1)
    tau, ref = tau[keep], ref[keep]
    starts = lo + step * np.arange(int(round((hi - lo) / step)) + 1)
    cost, frac, _ = _window_costs(_sample_starts(mt, mp, starts, tau, step, gap), ref)
    cost = np.where(frac >= cfg.min_valid_fraction, cost, np.inf)
    k = int(np.argmin(cost))
    edge = k in (0, starts.size - 1)
    v = float(starts[k])
    if not edge and np.all(np.isfinite(cost[k - 1 : k + 2])):
        c0, c1, c2 = cost[k - 1 : k + 2]
        den = c0 - 2 * c1 + c2
        if den > 0:
            v += float(np.clip(0.5 * (c0 - c2) / den, -0.5, 0.5)) * step
    c, f, mean = _window_costs(interp_nan(mt, mp, v + tau[None, :], gap), ref)
    return v, float(c[0]), float(f[0]), edge, mean[0], cost


def _speed(
    t: np.ndarray, p: np.ndarray, dt: float, gap: float, smooth_s: float = 0.02
) -> tuple[float, np.ndarray]:
    """Speed (m/s) on a uniform grid from t[0]: moving-average smoothed, 0 where unknown, floor removed."""
    g = np.arange(t[0], t[-1], dt)
    q = interp_nan(t, p, g, gap)
    k = max(1, int(round(smooth_s / dt)))
    kernel = np.ones(k) / k
    bad = np.isnan(q).any(axis=1)
    q = np.where(bad[:, None], 0.0, q)
    w = np.convolve((~bad).astype(float), kernel, mode="same")
    qs = (
        np.stack([np.convolve(q[:, j], kernel, mode="same") for j in range(3)], 1)
        / np.maximum(w, 1e-9)[:, None]
    )
    s = np.linalg.norm(np.gradient(qs, dt, axis=0), axis=1)
    s[(w < 0.99) | bad] = 0.0
    floor = np.percentile(s[s > 0], 20) if np.any(s > 0) else 0.0
    return float(g[0]), np.maximum(s - floor, 0.0)


def coarse_offset_xcorr(plc_t, plc_p, mocap_t, mocap_p, dt: float = 2e-3, gap: float = 0.015) -> float:
    """Offset (t_mocap - t_plc, s) maximising the cross-correlation of the speeds (frame invariant)."""
    from scipy.signal import correlate, correlation_lags

    p0, sp = _speed(plc_t, plc_p, dt, np.inf)
    m0, sm = _speed(mocap_t, mocap_p, dt, gap)
    xc = correlate(sm, sp, mode="full", method="fft")
    lags = correlation_lags(sm.size, sp.size, mode="full")
    return m0 - p0 + float(lags[int(np.argmax(xc))]) * dt


def kabsch_rotation(plc_t, plc_p, mocap_t, mocap_p, offset_s: float, gap: float) -> np.ndarray:
    """Rotation R (3, 3) with p_plc - mean ~ R (p_mocap - mean) at the given offset (least squares)."""
    from scipy.spatial.transform import Rotation

    m = interp_nan(mocap_t, mocap_p, plc_t + offset_s, gap)
    ok = ~np.isnan(m).any(axis=1)
    if ok.sum() < 3:
        raise CdprlError("rotation fit: fewer than 3 overlapping samples")
    a, b = plc_p[ok] - plc_p[ok].mean(axis=0), m[ok] - m[ok].mean(axis=0)
    rot, _ = Rotation.align_vectors(a, b)
    return rot.as_matrix()


def _check(name: str, t: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t, p = np.asarray(t, dtype=float), np.asarray(p, dtype=float)
    if t.ndim != 1 or p.shape != (t.size, 3):
        raise CdprlError(f"{name}: need t (N,) and positions (N, 3), got {t.shape} and {p.shape}")
    if t.size < 2 or not np.all(np.diff(t) > 0):
        raise CdprlError(f"{name}: times must be strictly increasing with at least 2 samples")
    return t, p


def match_timelines(
    plc_t_s: np.ndarray,
    plc_pos_m: np.ndarray,
    mocap_t_s: np.ndarray,
    mocap_pos_m: np.ndarray,
    cfg: MatchConfig | None = None,
) -> MatchResult:
    """Match the PLC (N,) / (N, 3) and mocap (M,) / (M, 3) trajectories; see the module docstring."""
    cfg = cfg or MatchConfig()
    plc_t, plc_p = _check("PLC log", plc_t_s, plc_pos_m)
    mt, mp = _check("mocap log", mocap_t_s, mocap_pos_m)
    if np.isnan(plc_p).any():
        raise CdprlError("PLC log: positions contain NaN")
    gap = cfg.max_gap_frames * float(np.median(np.diff(mt)))
    c1 = _onset(plc_t, plc_p, cfg.onset_m)
    if c1 is None:
        return MatchResult(
            np.nan, np.inf, np.nan, False, False, f"no motion above {cfg.onset_m * 1e3} mm in the PLC log"
        )
    if c1 + cfg.span_s > plc_t[-1]:
        return MatchResult(
            np.nan, np.inf, c1, False, False, "PLC log ends less than span_s after the motion onset"
        )
    rot = None
    if cfg.rotation:
        coarse = coarse_offset_xcorr(plc_t, plc_p, mt, mp, cfg.grid_dt_s, gap)
        rot = kabsch_rotation(plc_t, plc_p, mt, mp, coarse, gap)
        mp = mp @ rot.T
    lo, hi = c1 - cfg.window_before_s, c1 + cfg.window_after_s
    v, cost, frac, edge, mean, costs = _search(plc_t, plc_p, mt, mp, c1, lo, hi, cfg.step_s, cfg, gap)
    offset, cost_mm = v - c1, cost * 1e3
    base = dict(c1_s=c1, valid_fraction=frac, rotation=rot, costs_mm=costs * 1e3)
    if not np.isfinite(cost):
        why = (
            f"the mocap log has too few unoccluded samples in "
            f"[c1 - {cfg.window_before_s}, c1 + {cfg.window_after_s} + {cfg.span_s}] s"
        )
        return MatchResult(np.nan, np.inf, at_edge=False, ok=False, reason=why, **base)
    result = dict(offset_s=offset, cost_mm=cost_mm, at_edge=edge, translation_m=mean, **base)
    if edge:
        why = (
            f"optimum on the search-window edge (offset {offset * 1e3:.1f} ms, cost {cost_mm:.2f} mm): "
            f"the true offset is probably outside "
            f"[-{cfg.window_before_s * 1e3:.0f}, +{cfg.window_after_s * 1e3:.0f}] ms"
        )
        return MatchResult(ok=False, reason=why, **result)
    if cost_mm > cfg.max_cost_mm:
        why = f"cost {cost_mm:.2f} mm exceeds {cfg.max_cost_mm} mm: the trajectories do not match"
        return MatchResult(ok=False, reason=why, **result)
    if cfg.drift:
        offset, drift_ppm, n_win = _fit_drift(plc_t, plc_p, mt, mp, c1, offset, cfg, gap)
        result.update(offset_s=offset, drift_ppm=drift_ppm, drift_windows=n_win)
    return MatchResult(ok=True, **result)


def _fit_drift(plc_t, plc_p, mt, mp, c1, offset, cfg: MatchConfig, gap) -> tuple[float, float | None, int]:
    """Re-match windows every ``drift_every_s`` along the log; fit offset(t) = a + b (t - c1)."""
    ts, offs = [c1], [offset]
    b = 0.0
    for t0 in np.arange(c1 + cfg.drift_every_s, plc_t[-1] - cfg.span_s, cfg.drift_every_s):
        seg = (plc_t >= t0) & (plc_t <= t0 + cfg.span_s)
        if np.ptp(plc_p[seg], axis=0).max(initial=0.0) < 10 * cfg.onset_m:
            continue  # no motion in this window: the offset is not observable
        pred = offset + b * (t0 - c1)
        lo, hi = t0 + pred - cfg.drift_search_s, t0 + pred + cfg.drift_search_s
        v, cost, _, edge, _, _ = _search(plc_t, plc_p, mt, mp, t0, lo, hi, cfg.drift_step_s, cfg, gap)
        if edge or not cost * 1e3 <= cfg.max_cost_mm:
            continue
        ts.append(t0)
        offs.append(v - t0)
        if len(ts) >= 3:
            b = float(np.polyfit(np.array(ts) - c1, offs, 1)[0])
    if len(ts) < 3:
        return offset, None, len(ts)
    slope, intercept = np.polyfit(np.array(ts) - c1, offs, 1)
    return float(intercept), float(slope) * 1e6, len(ts)
