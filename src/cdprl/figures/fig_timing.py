"""Fig. 4-6 (``fig4_6_timing``): the measured timeline of the 40 ms action loop (paper §3.1-3.3, eq. 11).

(a) three consecutive action cycles of one recording: the 2 ms PLC cycle ticks, the observed PLC cycle
(t_o), the ADS read span (t_r), policy + write up to t_c, the action boundary where the PLC starts the
command and the compensation the PLC applied (Scope ``GVL_CDPR.aCompCum[1..3]``, 10 ms samples) with
the ideal 20-segment ramp of each command; (b) histograms of t_r, t_c, t_d1, t_d2 over all cycles of all
episodes, with the paper's bands (ADS read/write 13-17 ms, round trip 26-34 ms, action cycle 40 ms);
(c) t_o per action cycle, with the timing adjustment vs the ``no_timing_adjustment`` ablation.

Inputs of :func:`build`: the recordings' ``<episode>/policy_loop.csv`` (:mod:`cdprl.lab.recordings`) and
at least one ``<episode>/plc_scope.csv`` beside an adjusted one (panel a: the first such episode by path).
An input whose path has a folder whose name contains ``noadj`` (``results/lab/recordings_noadj/...``) is
an ablation recording (group ``noadj``); all others are group ``adjusted``.

Timeline on the PLC clock [ms]: PLC cycle c ends at 2 c; the host reads right after the observed cycle
``plc_cycle`` ends (read start 2 plc_cycle), the command arrives at 2 plc_cycle + t_c; with the adjustment
the PLC starts it at the first action boundary (multiple of 40 ms) at or after its arrival, without it at
the next PLC cycle; it is applied over the 20 segments (40 ms) from there.

Data file (CSV): ``panel,group,series,episode,k,t0_ms,t1_ms,x,y,z,n``; unused cells ``nan``/empty:

* ``timeline`` (group adjusted, one episode), one row per cycle ``k`` and ``series``: ``cycle`` (the
  action cycle of the observation, ``t0_ms..t1_ms``; ``x`` its index g), ``obs`` (the observed PLC
  cycle; ``x`` = t_o, ``n`` = plc_cycle), ``read`` (t_r span), ``compute`` (policy + write, to t_c),
  ``exec`` (the 40 ms over which the command is applied; ``x,y,z`` the increment [mm]); and ``comp``
  rows: ``t0_ms = t1_ms`` the Scope sample time, ``x,y,z`` aCompCum [mm];
* ``hist``: ``series`` t_r / t_c / t_d1 / t_d2, a bin ``t0_ms..t1_ms`` (:data:`BIN_MS` wide, edges shared
  by both groups) and ``n`` the number of cycles in it;
* ``stats``: ``series`` as hist, ``n`` cycles, ``x`` mean, ``y`` min, ``z`` max [ms];
* ``t_o``: per cycle index ``k``, ``x`` mean, ``y`` min, ``z`` max of t_o over ``n`` episodes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from cdprl.errors import CdprlError
from cdprl.figures.datafile import read_csv, write_csv
from cdprl.plotting import COLORS, new_figure

__all__ = ["COLUMNS", "build", "command_start_ms", "group_of", "plot"]

COLUMNS = ("panel", "group", "series", "episode", "k", "t0_ms", "t1_ms", "x", "y", "z", "n")
GROUPS = ("adjusted", "noadj")
QUANTITIES = {"t_r": "t_r_ms", "t_c": "t_c_ms", "t_d1": "t_d1_ms", "t_d2": "t_d2_ms"}
DT_PLC_MS, DT_ACTION_MS = 2.0, 40.0
N_TIMELINE = 3  # action cycles in panel a
BIN_MS = 0.25
# paper §3.1-3.3: one ADS read/write 13-17 ms, read + policy + write 26-34 ms, action cycle 40 ms
BANDS_MS = {"t_r": (13.0, 17.0), "t_c": (26.0, 34.0)}
# what they imply for eq. 11 with t_o = 1: t_d1 = 40 - t_r, t_d2 = 40 - t_c
IMPLIED_MS = {"t_d1": (23.0, 27.0), "t_d2": (6.0, 14.0)}
NAN = float("nan")


def group_of(path: str | os.PathLike) -> str:
    """``noadj`` when a folder of ``path`` has ``noadj`` in its name, else ``adjusted``."""
    return "noadj" if any("noadj" in part for part in Path(path).parent.parts) else "adjusted"


def command_start_ms(arrival_ms: np.ndarray, adjusted: bool) -> np.ndarray:
    """PLC time [ms] at which a command arriving at ``arrival_ms`` starts to be applied (see module doc)."""
    step = DT_ACTION_MS if adjusted else DT_PLC_MS
    return np.ceil(np.asarray(arrival_ms) / step - 1e-9) * step


def _window(act_mm: np.ndarray) -> int:
    """First cycle k0 of the N_TIMELINE cycles whose applied commands (k0-1 .. k0+1) move the most."""
    mag = np.abs(act_mm).sum(axis=1)
    n = len(mag)
    if n < N_TIMELINE + 1:
        return 0
    score = [mag[k - 1 : k + N_TIMELINE - 1].sum() for k in range(1, n - N_TIMELINE + 1)]
    return 1 + int(np.argmax(score))


def _timeline_rows(loop, scope, episode: str) -> list[tuple]:
    """Panel a rows for one adjusted episode (``loop``: LoopLog, ``scope``: PlcLog)."""
    c = loop.cols
    act = loop.actions_m * 1e3
    k0 = _window(act)
    rows: list[tuple] = []
    read0 = DT_PLC_MS * c["plc_cycle"]
    start = command_start_ms(read0 + c["t_c_ms"], adjusted=True)
    for k in range(k0, min(k0 + N_TIMELINE, len(loop))):
        g = (int(c["plc_cycle"][k]) - 1) // 20
        t_r, t_c = float(c["t_r_ms"][k]), float(c["t_c_ms"][k])
        r0 = float(read0[k])
        base = ("timeline", "adjusted")
        kk = int(c["k"][k])
        rows += [
            (*base, "cycle", episode, kk, g * DT_ACTION_MS, (g + 1) * DT_ACTION_MS, g, NAN, NAN, ""),
            (
                *base,
                "obs",
                episode,
                kk,
                r0 - DT_PLC_MS,
                r0,
                int(c["t_o"][k]),
                NAN,
                NAN,
                int(c["plc_cycle"][k]),
            ),
            (*base, "read", episode, kk, r0, r0 + t_r, NAN, NAN, NAN, ""),
            (*base, "compute", episode, kk, r0 + t_r, r0 + t_c, NAN, NAN, NAN, ""),
            (*base, "exec", episode, kk, start[k], start[k] + DT_ACTION_MS, *act[k], ""),
        ]
    if scope.comp_cum_m is None:
        raise CdprlError(f"{episode}: plc_scope.csv has no GVL_CDPR.aCompCum channels")
    lo, hi = rows[0][5], rows[-1][6]  # first action cycle start .. end of the last command's ramp
    t_ms = scope.t_s * 1e3
    for i in np.flatnonzero((t_ms >= lo - 1e-6) & (t_ms <= hi + 1e-6)):
        rows.append(
            ("timeline", "adjusted", "comp", episode, "", t_ms[i], t_ms[i], *(scope.comp_cum_m[i] * 1e3), "")
        )
    return rows


def _hist_rows(values: dict[str, dict[str, np.ndarray]]) -> list[tuple]:
    """Panels hist and stats from group -> quantity -> all cycles' values [ms]."""
    rows: list[tuple] = []
    for q in QUANTITIES:
        allv = np.concatenate([values[g][q] for g in GROUPS if g in values])
        lo = math.floor(allv.min() / BIN_MS) * BIN_MS
        nb = max(1, math.ceil((allv.max() - lo) / BIN_MS + 1e-9))
        edges = lo + BIN_MS * np.arange(nb + 1)
        for g in (g for g in GROUPS if g in values):
            v = values[g][q]
            counts, _ = np.histogram(v, bins=edges)
            rows += [
                ("hist", g, q, "", "", edges[i], edges[i + 1], NAN, NAN, NAN, int(counts[i]))
                for i in range(nb)
            ]
            rows.append(
                ("stats", g, q, "", "", NAN, NAN, float(v.mean()), float(v.min()), float(v.max()), v.size)
            )
    return rows


def _t_o_rows(t_o: dict[str, list[np.ndarray]]) -> list[tuple]:
    rows: list[tuple] = []
    for g in (g for g in GROUPS if g in t_o):
        logs = t_o[g]
        for k in range(max(len(v) for v in logs)):
            v = np.array([x[k] for x in logs if len(x) > k], dtype=float)
            rows.append(("t_o", g, "t_o", "", k, NAN, NAN, v.mean(), v.min(), v.max(), v.size))
    return rows


def build(inputs: Sequence[str | os.PathLike], data_path: str | os.PathLike) -> None:
    """Write the Fig. 4-6 data from recordings' ``policy_loop.csv`` (and ``plc_scope.csv``) files."""
    from cdprl.hardware.replay import read_plc_scope
    from cdprl.lab.recordings import LOOP_FILE, PLC_FILE, episode_dirs, read_loop_log

    paths: list[Path] = []
    for p in sorted(Path(p) for p in inputs):  # recording folders (layout roots) give all their episodes
        dirs = [p / f for f, _, _ in episode_dirs(p)] if p.is_dir() else []
        paths += [d / n for d in dirs for n in (LOOP_FILE, PLC_FILE)] if p.is_dir() else [p]
    loops = [p for p in paths if p.name == "policy_loop.csv"]
    scopes = {p.parent for p in paths if p.name == "plc_scope.csv"}
    other = [p for p in paths if p.name not in ("policy_loop.csv", "plc_scope.csv")]
    if other:
        raise CdprlError(f"{other[0]}: fig4_6_timing takes policy_loop.csv and plc_scope.csv files")
    if not loops:
        raise CdprlError("fig4_6_timing: no policy_loop.csv given")
    values: dict[str, dict[str, list[np.ndarray]]] = {}
    t_o: dict[str, list[np.ndarray]] = {}
    timeline: list[tuple] = []
    for p in loops:
        g = group_of(p)
        log = read_loop_log(p)
        for q, col in QUANTITIES.items():
            values.setdefault(g, {}).setdefault(q, []).append(log.cols[col])
        t_o.setdefault(g, []).append(log.cols["t_o"])
        if not timeline and g == "adjusted" and p.parent in scopes:
            timeline = _timeline_rows(log, read_plc_scope(p.parent / "plc_scope.csv"), p.parent.name)
    if not timeline:
        raise CdprlError("fig4_6_timing: panel (a) needs a plc_scope.csv beside an adjusted policy_loop.csv")
    merged = {g: {q: np.concatenate(v) for q, v in d.items()} for g, d in values.items()}
    write_csv(data_path, COLUMNS, timeline + _hist_rows(merged) + _t_o_rows(t_o))


# ------------------------------------------------------------------------------------------------ plot


def _num(s: str) -> float:
    return float(s) if s != "" else NAN


def _plot_timeline(ax_t, ax_c, rows: list[dict[str, str]]) -> None:
    cyc = [r for r in rows if r["series"] != "comp"]
    comp = [r for r in rows if r["series"] == "comp"]
    lo = min(_num(r["t0_ms"]) for r in cyc)
    hi = max(_num(r["t1_ms"]) for r in cyc)
    for t in np.arange(lo, hi + 1e-9, DT_PLC_MS):  # PLC cycle ticks
        ax_t.axvline(t, ymin=0.0, ymax=0.06, color="0.6", lw=0.5)
    lanes = {"obs": 3.0, "read": 2.0, "compute": 2.0, "exec": 1.0}
    colors = {"obs": "k", "read": COLORS["circular"], "compute": COLORS["linear"], "exec": COLORS["combined"]}
    labels = {
        "obs": "observed PLC cycle (t_o)",
        "read": "ADS read (t_r)",
        "compute": "policy + write (to t_c)",
        "exec": "command applied (20 segments)",
    }
    seen: set[str] = set()
    for r in cyc:
        t0, t1, s = _num(r["t0_ms"]), _num(r["t1_ms"]), r["series"]
        if s == "cycle":
            ax_t.axvline(t0, color="k", lw=1.0, ls="--")
            ax_t.axvline(t1, color="k", lw=1.0, ls="--")
            ax_t.text((t0 + t1) / 2, 3.65, f"action cycle k={r['k']}", ha="center", fontsize=7)
            continue
        label = labels[s] if s not in seen else None
        seen.add(s)
        if s == "exec":  # the fraction of the increment applied, one step per 2 ms segment
            n_seg = round((t1 - t0) / DT_PLC_MS)
            edges = t0 + DT_PLC_MS * np.arange(n_seg + 1)
            frac = np.arange(1, n_seg + 1) / n_seg
            base = lanes[s] - 0.35
            ax_t.stairs(
                base + 0.7 * frac, edges, baseline=base, fill=True, color=colors[s], alpha=0.75, label=label
            )
            ax_t.text(t0 + 1.0, lanes[s] + 0.2, f"cmd of k={r['k']}", fontsize=7)
            continue
        ax_t.broken_barh([(t0, t1 - t0)], (lanes[s] - 0.3, 0.6), color=colors[s], label=label)
        if s == "obs":
            ax_t.text(t1 + 0.5, lanes[s], f"t_o={int(_num(r['x']))}", fontsize=7, va="center")
    ax_t.set_yticks([1.0, 2.0, 3.0], ["PLC executes", "host (ADS)", "PLC observation"])
    ax_t.set_ylim(0.3, 4.0)
    ax_t.set_xlim(lo - 2.0, hi + 2.0)
    ax_t.legend(loc="upper left", bbox_to_anchor=(0.0, -0.12), ncol=4, fontsize=7)
    ax_t.set_title(
        f"(a) measured loop timeline, {N_TIMELINE} action cycles of {cyc[0]['episode']} (ticks: 2 ms PLC)"
    )
    if comp:
        t = np.array([_num(r["t0_ms"]) for r in comp])
        v = np.array([[_num(r[a]) for a in "xyz"] for r in comp])
        ex = [r for r in cyc if r["series"] == "exec"]
        for i, a in enumerate("xyz"):
            color = ("C0", "C1", "C2")[i]
            ax_c.plot(t, v[:, i] - v[0, i], "o-", ms=3, lw=0.8, color=color, label=f"aCompCum {a} (Scope)")
            for r in ex:  # ideal ramp of each command from its start
                t0 = _num(r["t0_ms"])
                c0 = np.interp(t0, t, v[:, i]) - v[0, i]
                ramp = ([t0, t0 + DT_ACTION_MS], [c0, c0 + _num(r[a])])
                ax_c.plot(*ramp, color="k", lw=0.8, ls=":", zorder=3)
        ax_c.set_xlim(lo - 2.0, hi + 2.0)
        ax_c.legend(loc="upper left", ncol=3, fontsize=7)
    ax_c.set_ylabel("compensation [mm]\n(rel. to window start)")
    ax_c.set_xlabel("PLC time [ms] (dotted: the ideal 20-segment ramp of each command sent)")


def _plot_hist(axes, rows: list[dict[str, str]], stats: list[dict[str, str]]) -> None:
    for ax, q in zip(axes, QUANTITIES, strict=True):
        for g in GROUPS:
            rs = [r for r in rows if r["series"] == q and r["group"] == g]
            if not rs:
                continue
            edges = [_num(r["t0_ms"]) for r in rs] + [_num(rs[-1]["t1_ms"])]
            counts = [_num(r["n"]) for r in rs]
            st = next(s for s in stats if s["series"] == q and s["group"] == g)
            label = f"{g}: mean {_num(st['x']):.2f} ms (n={st['n']})"
            if g == "adjusted":
                ax.stairs(counts, edges, fill=True, color=COLORS["drl"], alpha=0.6, label=label)
            else:
                ax.stairs(counts, edges, color=COLORS["open_loop"], lw=1.0, label=label)
        band = BANDS_MS.get(q)
        if band:
            ax.axvspan(*band, color="0.5", alpha=0.15, lw=0, label=f"paper {band[0]:g}-{band[1]:g} ms")
        elif q in IMPLIED_MS:
            lo, hi = IMPLIED_MS[q]
            ax.axvspan(
                lo, hi, color="0.5", alpha=0.1, lw=0, hatch="//", label=f"implied, t_o=1: {lo:g}-{hi:g} ms"
            )
        ax.set_ylim(0.0, 1.6 * max(ax.get_ylim()[1], 1.0))
        if q == "t_c":
            ax.axvline(DT_ACTION_MS, color="k", lw=1.0, ls="--", label="action cycle 40 ms")
        ax.set_xlabel(f"{q} [ms]")
        ax.legend(loc="upper left", fontsize=6)
    axes[0].set_ylabel("cycles")
    axes[0].set_title("(b) distributions over all cycles of all episodes", loc="left")


def _plot_t_o(ax, rows: list[dict[str, str]]) -> None:
    for g in GROUPS:
        rs = [r for r in rows if r["group"] == g]
        if not rs:
            continue
        k = np.array([_num(r["k"]) for r in rs])
        m, lo, hi = (np.array([_num(r[c]) for r in rs]) for c in "xyz")
        color = COLORS["drl"] if g == "adjusted" else COLORS["open_loop"]
        name = "timing adjustment" if g == "adjusted" else "no_timing_adjustment"
        ax.fill_between(k, lo, hi, step="mid", color=color, alpha=0.2, lw=0)
        ax.step(
            k, m, where="mid", color=color, lw=1.0, label=f"{name} (mean, band min-max over {rs[0]['n']} ep.)"
        )
    ax.set_ylim(0.0, 21.0)
    ax.set_xlabel("action cycle k")
    ax.set_ylabel("t_o [PLC cycle]")
    ax.set_title("(c) observation cycle t_o per action cycle")
    ax.legend(loc="upper right", fontsize=7)


def plot(data_path: Path) -> Figure:
    """Fig. 4-6 from its data file: (a) timeline + applied compensation, (b) histograms, (c) t_o."""
    rows = read_csv(data_path, required=COLUMNS)
    if not rows:
        raise CdprlError(f"{data_path}: empty fig4_6_timing data file")
    by: dict[str, list[dict[str, str]]] = {}
    for r in rows:
        by.setdefault(r["panel"], []).append(r)
    fig = new_figure(figsize=(11.0, 9.5))
    gs = fig.add_gridspec(4, 4, height_ratios=(1.1, 0.9, 1.0, 0.9), hspace=0.55, wspace=0.25)
    ax_t = fig.add_subplot(gs[0, :])
    ax_c = fig.add_subplot(gs[1, :], sharex=ax_t)
    if "timeline" in by:
        _plot_timeline(ax_t, ax_c, by["timeline"])
    _plot_hist([fig.add_subplot(gs[2, i]) for i in range(4)], by.get("hist", []), by.get("stats", []))
    _plot_t_o(fig.add_subplot(gs[3, :]), by.get("t_o", []))
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.05, top=0.96)
    return fig
