"""``cdprl lab dataset``: recordings -> timeline matching (paper §4.2) -> the dataset (docs/design.md §4.2).

Per episode folder (layout in :mod:`cdprl.lab.recordings`): the Scope log's reference position and the
Vicon log are matched (:func:`cdprl.hardware.match.match_timelines`: onset c_1 at 0.15 mm, search
[c_1 - 700 ms, c_1 + 300 ms], 1 s window); an episode whose match fails is listed in the report with the
reason and left out. So is an episode whose files are missing, truncated, corrupt or binary, whose
trajectory is not one of the config's experiment paths, or which is not whole (:func:`check_whole`: the
loop log complete with the planned cycle count, the Scope log covering the planned duration without a gap
and every PLC time the loop observed, the Vicon log from before the motion onset): each failure is one row
of the report with its reason, and the rest build. Below ``lab.min_good_fraction`` good episodes the build
fails (after writing the report). Transition k of an episode is (s_k, a_k, r_k, s_{k+1}) from the
policy-loop log: s_k the state the policy saw, a_k the increment sent (in units of the action bound),
and eq. (10) in mm,

    r_k = -||p(t_{k+1}) - p_ref(t_{k+1})|| - c ||act_k^exe||^2,

with t_{k+1} the PLC time of the next observation, p from the Vicon log at the matched time, p_ref from the
Scope log and act^exe the action performed in cycle k (state part 5), as in the simulation
(:mod:`cdprl.rollout`). Transitions whose action completes on the homing part are left out (no behaviour
action there, §4.1); the episode ends with the last transition before it (a timeout); leading
transitions from before the Vicon log starts (the robot at rest) are dropped. Rewards are then mapped
0.04 r + 2.8 (Table 1) once, and recorded.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from cdprl.errors import CdprlError
from cdprl.io import write_text_atomic
from cdprl.lab.recordings import (
    LOOP_FILE,
    MOCAP_FILE,
    PLC_FILE,
    LoopLog,
    episode_dirs,
    episode_files,
    planned_cycles,
    read_loop_log,
)
from cdprl.mdp import reward_mm
from cdprl.rollout import Episode
from cdprl.state import cables, layout

__all__ = [
    "REPORT_COLUMNS",
    "build_dataset",
    "check_whole",
    "episode_from_logs",
    "match_config",
    "planned_episodes",
    "read_matched",
    "vicon_at",
]

REPORT_COLUMNS = (
    "root",
    "episode",
    "trajectory",
    "repeat",
    "ok",
    "offset_ms",
    "cost_mm",
    "transitions",
    "reason",
)


def match_config(cfg: dict[str, Any]):
    """The §4.2 matching parameters of ``lab.match``."""
    from cdprl.hardware.match import MatchConfig

    m = cfg["lab"]["match"]
    return MatchConfig(
        onset_m=float(m["threshold_mm"]) * 1e-3,
        window_before_s=float(m["search_before_ms"]) * 1e-3,
        window_after_s=float(m["search_after_ms"]) * 1e-3,
        span_s=float(m["window_s"]),
        max_cost_mm=float(m["max_cost_mm"]),
    )


def read_matched(folder: str | os.PathLike, mcfg, check: Callable[[Any], None] | None = None):
    """An episode folder's Scope and Vicon logs and their §4.2 match: (PlcLog, MocapLog, MatchResult);
    ``check(plc)`` runs before the match (it raises on a Scope log not fit to match)."""
    from cdprl.hardware.match import match_timelines
    from cdprl.hardware.replay import read_mocap, read_plc_scope

    d = Path(folder)
    plc, mocap = read_plc_scope(d / PLC_FILE), read_mocap(d / MOCAP_FILE)
    if plc.ref_pos_m is None:
        raise CdprlError(f"{d / PLC_FILE}: no GVL_CDPR.aRefPos channels (needed for the match)")
    if check is not None:
        check(plc)
    return plc, mocap, match_timelines(plc.t_s, plc.ref_pos_m, mocap.t_s, mocap.position_m, mcfg)


def planned_episodes(cfg: dict[str, Any]) -> dict[str, tuple[float, int]]:
    """Experiment path name -> (planned duration [s] with the rest before and after, policy-loop cycles)."""
    from cdprl.robot import load_robot
    from cdprl.trajectory import trajectory_sets

    dt, rest = float(cfg["collect"]["experiment"]["dt_action"]), float(cfg["lab"]["rest_s"])
    out = {}
    for name, traj in trajectory_sets(cfg, load_robot(cfg["lab_robot"]), ("experiment",)).items():
        duration = traj.duration + 2 * max(rest, 0.0)  # cdprl.lab.session.with_rest
        out[name] = (duration, planned_cycles(duration, dt))
    return out


def check_whole(
    plc, loop: LoopLog, planned: tuple[float, int], dt_plc: float, name: str, folder: Path
) -> None:
    """Raise :class:`CdprlError` naming the file unless the episode's logs are whole: the loop log complete
    with the planned cycles; the Scope log over the planned duration (within 1.5 sample times), without a
    gap, nCycle increasing, covering every PLC time the loop observed (``np.interp`` would hold the last
    value beyond it)."""
    duration, cycles = planned
    if loop.status != "complete":
        raise CdprlError(f"{loop.path}: the policy loop {loop.status} (a partial recording)")
    if len(loop) != cycles:
        raise CdprlError(f"{loop.path}: {len(loop)} cycles, planned {cycles} for {name} ({duration:g} s)")
    scope, t = folder / PLC_FILE, plc.t_s
    if t.size < 2:
        raise CdprlError(f"{scope}: {t.size} samples, covers none of the planned {duration:g} s of {name}")
    dt = np.diff(t)
    step = float(np.median(dt))
    if t[-1] - t[0] + 1.5 * step < duration:
        span = f"{t[-1] - t[0]:.2f} s ({t[0]:.3f} .. {t[-1]:.3f} s, {t.size} samples)"
        raise CdprlError(f"{scope}: covers {span} of the planned {duration:g} s of {name}: cut short")
    if (dt > 1.5 * step).any():
        i = int(np.argmax(dt > 1.5 * step))
        raise CdprlError(
            f"{scope}: a gap of {dt[i] * 1e3:.0f} ms after t = {t[i]:.3f} s "
            f"(sample time {step * 1e3:.0f} ms): rows missing"
        )
    if (np.diff(plc.cycle) <= 0).any():
        i = int(np.argmax(np.diff(plc.cycle) <= 0)) + 1
        raise CdprlError(f"{scope}: nCycle {plc.cycle[i]} at t = {t[i]:.3f} s after {plc.cycle[i - 1]}")
    t_loop = loop.cols["plc_cycle"] * dt_plc
    out = (t_loop < t[0]) | (t_loop > t[-1])
    if out.any():
        t_out = float(t_loop[np.argmax(out)])
        raise CdprlError(
            f"{scope}: covers {t[0]:.3f} .. {t[-1]:.3f} s, not the PLC time {t_out:.3f} s the policy loop "
            "observed"
        )


def vicon_at(mocap, match, t_plc_s: np.ndarray) -> np.ndarray:
    """Vicon positions (N, 3) [m] at PLC times through the match; NaN where occluded or outside the log
    (gaps longer than 1.5 frames are not bridged)."""
    from cdprl.hardware.match import interp_nan

    return interp_nan(mocap.t_s, mocap.position_m, match.mocap_time(t_plc_s), 1.5 / mocap.rate_hz)


def _interp(t: np.ndarray, ts: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Columns of ``x`` (N, d) sampled at ``ts`` (N,), linearly interpolated at ``t``."""
    return np.stack([np.interp(t, ts, x[:, i]) for i in range(x.shape[1])], axis=1)


def episode_from_logs(plc, mocap, loop: LoopLog, match, dt_plc: float, bound: float, c: float) -> Episode:
    """One matched episode as an :class:`~cdprl.rollout.Episode` (see the module docstring)."""
    obs, act = loop.observations, loop.actions_m
    homing = np.flatnonzero(loop.cols["homing"] != 0)
    n = int(homing[0]) if homing.size else len(loop) - 1  # transitions 0..n-1 end before the homing part
    if n < 1:
        raise CdprlError(f"{loop.path}: no transition before the homing part")
    t = loop.cols["plc_cycle"][: n + 1] * dt_plc
    p_ref = _interp(t, plc.t_s, plc.ref_pos_m)
    comp = np.zeros((n + 1, 3)) if plc.comp_cum_m is None else _interp(t, plc.t_s, plc.comp_cum_m)
    p = vicon_at(mocap, match, t)
    bad = np.isnan(p).any(axis=1)
    k0 = int(np.argmin(bad)) if bad.any() else 0  # the Vicon log may start after the Scope log (at rest)
    vicon = Path(loop.path).parent / MOCAP_FILE
    if bad[k0:].any() or n - k0 < 1:
        k = int(np.flatnonzero(bad[k0:])[0]) + k0 if bad[k0:].any() else k0
        raise CdprlError(
            f"{vicon}: no Vicon position at t = {t[k]:.3f} s (PLC clock): occluded or outside the log"
        )
    if k0 and t[k0] > match.c1_s:
        raise CdprlError(
            f"{vicon}: the first Vicon position is at t = {t[k0]:.3f} s (PLC clock), after the motion onset "
            f"at {match.c1_s:.3f} s: the log does not cover the episode"
        )
    sl = slice(k0, n + 1)
    t, p, p_ref, comp, obs, act = t[sl], p[sl], p_ref[sl], comp[sl], obs[sl], act[k0:n]
    n -= k0
    parts = layout(cables(obs.shape[1]))
    exe = obs[:n, parts["action_to_perform"]] * bound
    rewards = reward_mm(p[1:], p_ref[1:], exe, c)
    return Episode(
        t=t,
        observations=obs[: n + 1],
        actions_m=act[:n],
        executed_m=exe,
        rewards=rewards,
        p=p,
        p_ref=p_ref,
        p_cmd=p_ref + comp,
        act_cum=comp,
        encoders=obs[: n + 1, parts["encoders"]],
        tensions=obs[: n + 1, parts["tensions"]],
        homing=np.zeros(n + 1, bool),
    )


def _failure(exc: BaseException) -> str:
    """One-line reason for a failed episode (the message of an expected error, else type and message)."""
    text = " ".join(str(exc).split())
    return text if isinstance(exc, CdprlError) else f"{type(exc).__name__}: {text}"


def build_dataset(
    cfg: dict[str, Any], roots: list[str | os.PathLike], out: str | os.PathLike, report: str | os.PathLike
) -> dict[str, Any]:
    """Match every episode under ``roots`` and write the experiment dataset ``out`` and the match report."""
    from cdprl.collect import episodes_to_arrays
    from cdprl.dataset import provenance_attrs, write_dataset
    from cdprl.iql import PRESETS

    bound = float(cfg["mdp"]["action_bound_m"])
    c = float(cfg["mdp"]["reward_action_weight"])
    dt = float(cfg["collect"]["experiment"]["dt_plc"])
    mcfg = match_config(cfg)
    episodes, rows = [], []
    found = sorted(
        (traj, rep, folder, str(root))
        for root in roots
        for folder, traj, rep in episode_dirs(root, check_files=False)
    )
    known = [p["name"] for p in cfg["trajectories"]["experiment"]["paths"]]
    planned = planned_episodes(cfg)
    folders = [f for _, _, f, _ in found]
    if len(set(folders)) != len(folders):
        raise CdprlError(f"lab dataset: an episode folder name occurs twice in {list(map(str, roots))}")
    for traj, rep, folder, root in found:  # canonical order: the dataset does not depend on sharding
        d = Path(root) / folder
        row = {"root": str(root), "episode": folder, "trajectory": traj, "repeat": rep}
        try:  # one broken episode is a report row, never the end of the build
            if traj not in known:
                raise CdprlError(f"{d}: trajectory {traj!r} is not an experiment path of the config {known}")
            episode_files(d)
            loop = read_loop_log(d / LOOP_FILE)
            whole = partial(check_whole, loop=loop, planned=planned[traj], dt_plc=dt, name=traj, folder=d)
            plc, mocap, res = read_matched(d, mcfg, whole)
        except (CdprlError, OSError, ValueError, KeyError, IndexError) as exc:
            row.update(ok=0, offset_ms="", cost_mm="", transitions=0, reason=_failure(exc))
            rows.append(row)
            continue
        row.update(offset_ms=res.offset_s * 1e3, cost_mm=res.cost_mm)
        if res.ok:
            try:
                ep = episode_from_logs(plc, mocap, loop, res, dt, bound, c)
            except (CdprlError, ValueError, IndexError) as exc:
                row.update(ok=0, transitions=0, reason=_failure(exc))
            else:
                episodes.append(ep)
                row.update(ok=1, transitions=ep.actions_m.shape[0], reason="")
        else:
            row.update(ok=0, transitions=0, reason=res.reason)
        rows.append(row)
    _write_report(report, rows)
    if not episodes:
        raise CdprlError(f"lab dataset: no episode matched (see {report})")
    need = float(cfg["lab"]["min_good_fraction"])
    if len(episodes) < need * len(rows):
        raise CdprlError(
            f"lab dataset: {len(episodes)} of {len(rows)} episodes good, below lab.min_good_fraction "
            f"{need:g} (reasons in {report})"
        )
    arrays, infos = episodes_to_arrays(episodes, bound)
    scale, shift = PRESETS["experiment"]["reward_transform"]
    arrays["rewards"] = (scale * arrays["rewards"] + shift).astype(np.float32)
    attrs = {
        "config": {
            "collect": {"experiment": cfg["collect"]["experiment"], "seed": cfg["collect"]["seed"]},
            "mdp": cfg["mdp"],
            # the threshold decides whether the dataset is written, not what is in it
            "lab": {k: v for k, v in cfg["lab"].items() if k != "min_good_fraction"},
            "lab_robot": cfg["lab_robot"],
            "kind": "experiment",
            "episodes": [r["episode"] for r in rows if r["ok"]],
        },
        "seed": int(cfg["collect"]["seed"]),
        "reward_transform": {"scale": float(scale), "shift": float(shift)},
        "action_scale_m": bound,
        **provenance_attrs(),
    }
    digest = write_dataset(out, arrays, infos, attrs)
    return {
        "episodes": len(rows),
        "matched": len(episodes),
        "failed": [f"{r['episode']}: {r['reason']}" for r in rows if not r["ok"]],
        "transitions": int(arrays["rewards"].shape[0]),
        "content_hash": digest,
    }


def _write_report(path: str | os.PathLike, rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=REPORT_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.3f}" if isinstance(v, float) else v) for k, v in r.items()})
    write_text_atomic(path, buf.getvalue())
