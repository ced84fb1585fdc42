"""Generalisation stage: every controller, without retraining, on held-out trajectories and payloads.

The config's ``generalisation`` section lists held-out trajectories (relative to the evaluated robot's
home, like every trajectory of the config) and true payloads:

* ``lab_lines``: quintic lines with a hold, run on the lab robot through the PLC link and scored from the
  matched Vicon log exactly like the test line (:func:`cdprl.lab.testline.evaluate_testline` with the
  line in the test line's place);
* ``sim_lines`` / ``sim_arcs``: lines (kind ``linear``, the linear timing) and horizontal arcs (kind
  ``circular``, the circular timing) on the simulation robot, scored like the validation trajectories
  (:func:`cdprl.evaluate.evaluate`; the episode lasts as long as the trajectory);
* ``payload_rel``: the true payload relative to the nominal mass; it replaces the evaluated robot's
  ``reality.payload.rel`` in the plant only (:func:`cdprl.reality.true_model`), the controllers keep
  the nominal model.

Entry names: ``name:`` when given, else ``gen_lab_K`` / ``gen_line_K`` / ``gen_arc_K`` (K from 1 in list
order). :func:`check_entries` refuses, with one line naming the entry, a point outside the robot's
workspace box and a trajectory whose tensions are infeasible under ``feasibility.require`` (the dynamic
wrench of the reference at the nominal mass and at every payload's mass, as the ``robot`` rule checks
the configured trajectories). :func:`in_hull` measures whether a trajectory stays inside the convex hull
of the training reference positions of its branch (simulation: the linear and circular training
trajectories; lab: the experiment paths), sampled at the action cycle as the datasets hold them.

Table (:data:`COLUMNS`): one row per (branch, controller, policy, seed, trajectory, payload); a terminated
episode (a guard tripped or the plant failed) has ``terminated`` = 1, NaN errors and the stop's ``reason``,
and is counted, never averaged (:func:`aggregate`).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import tempfile
from collections.abc import Sequence
from typing import Any

import numpy as np

from cdprl.config import ConfigError
from cdprl.errors import CdprlError
from cdprl.figures.datafile import read_csv, write_csv
from cdprl.io import write_text_atomic
from cdprl.robot import Robot
from cdprl.trajectory import Trajectory, circle_trajectory, line_trajectory, sample, trajectory_sets

__all__ = [
    "BRANCHES",
    "COLUMNS",
    "LAB_CONTROLLERS",
    "SIM_CONTROLLERS",
    "Hull",
    "aggregate",
    "check",
    "check_entries",
    "claim_g",
    "entries",
    "hull_flags",
    "in_hull",
    "lab_trajectories",
    "read_hull",
    "read_table",
    "run_lab",
    "run_sim",
    "sim_trajectories",
    "table_markdown",
    "write_table",
]

BRANCHES = ("lab", "sim")
LAB_CONTROLLERS = ("open_loop", "open_loop_tension", "calibrated", "drl")
SIM_CONTROLLERS = ("open_loop", "open_loop_tension", "behaviour_max", "drl")
COLUMNS = (
    "branch",
    "controller",
    "policy",
    "seed",
    "trajectory",
    "payload_rel",
    "in_hull",
    "end_mm",
    "rms_mm",
    "max_mm",
    "terminated",
    "reason",
)
OPTIONAL = ("reason",)  # absent from tables written before it existed: read as ""
ERRORS = ("end_mm", "rms_mm", "max_mm")
NO_POLICY = "-"
HULL_TOL_M = 1e-6  # a reference position this close to the hull counts as inside (rounding only)
# config list key -> (branch, default name prefix)
LISTS = {"lab_lines": ("lab", "gen_lab"), "sim_lines": ("sim", "gen_line"), "sim_arcs": ("sim", "gen_arc")}


def section(cfg: dict[str, Any]) -> dict[str, Any]:
    """The ``generalisation`` section with its defaults (empty lists, payload 0 = nominal mass)."""
    g = cfg.get("generalisation") or {}
    return {
        "payload_rel": list(g.get("payload_rel", [0.0])),
        **{k: list(g.get(k, [])) for k in LISTS},
    }


def entries(cfg: dict[str, Any]) -> list[tuple[str, str, int, dict[str, Any]]]:
    """(name, list key, index, entry) of every held-out trajectory, in config order."""
    g = section(cfg)
    return [
        (e.get("name") or f"{prefix}_{i + 1}", key, i, e)
        for key, (_, prefix) in LISTS.items()
        for i, e in enumerate(g[key])
    ]


def _offset(home: np.ndarray, off: Sequence[float]) -> np.ndarray:
    pose = np.array(home, dtype=float)
    pose[:3] += np.asarray(off, dtype=float)
    return pose


def lab_config(cfg: dict[str, Any], entry: dict[str, Any]) -> dict[str, Any]:
    """``cfg`` with the test line replaced by the lab line ``entry`` (what the lab runs and scores)."""
    out = copy.deepcopy(cfg)
    out["trajectories"]["experiment"]["test_line"] = {
        "start": list(entry.get("start", [0.0, 0.0, 0.0])),
        "end": list(entry["end"]),
        "duration_s": float(entry["duration_s"]),
        "hold_s": float(entry.get("hold_s", 1.0)),
    }
    return out


def lab_trajectories(cfg: dict[str, Any], robot: Robot) -> dict[str, Trajectory]:
    """The lab lines as the lab runs them (line + hold, relative to the lab robot's home), set ``gen``."""
    out = {}
    for name, key, _, e in entries(cfg):
        if key == "lab_lines":
            tl = trajectory_sets(lab_config(cfg, e), robot, ("test",))["test_line"]
            out[name] = dataclasses.replace(tl, name=name, set="gen")
    return out


def sim_trajectories(cfg: dict[str, Any], robot: Robot) -> dict[str, Trajectory]:
    """The simulation lines (kind linear) and arcs (kind circular), relative to the robot's home."""
    home = np.asarray(robot.home, dtype=float)
    out: dict[str, Trajectory] = {}
    for name, key, _, e in entries(cfg):
        if key == "sim_lines":
            start = e.get("start", [0.0, 0.0, 0.0])
            out[name] = line_trajectory(
                name,
                _offset(home, start),
                _offset(home, e["end"]),
                float(e.get("duration_s", 3.0)),
                "linear",
                "gen",
                {"start": list(start), "end": list(e["end"])},
            )
        elif key == "sim_arcs":
            centre = e.get("centre", [0.0, 0.0, 0.0])
            out[name] = circle_trajectory(
                name,
                _offset(home, centre),
                float(e["radius"]),
                float(e.get("start_angle_rad", 0.0)),
                float(e.get("sweep_rad", math.pi)),
                e.get("direction", "ccw"),
                float(e.get("duration_s", 3.0)),
                "gen",
                {"centre": list(centre)},
            )
    return out


# ---- convex hull of the training data ------------------------------------------------------------------
class Hull:
    """The convex hull of training positions (k, 3) [m], for membership tests within ``tol`` [m].

    A degenerate hull (all training points on a plane, a line or one point) is the hull within that
    affine subspace: a point must lie within ``tol`` of the subspace and inside the lower-dimensional hull.
    """

    def __init__(self, hull_points: np.ndarray, tol: float = HULL_TOL_M) -> None:
        hp = np.atleast_2d(np.asarray(hull_points, float))
        if hp.shape[0] == 0:
            raise CdprlError("hull: no training points")
        self.tol, self.centre = float(tol), hp.mean(axis=0)
        x = hp - self.centre
        _, s, vt = np.linalg.svd(x, full_matrices=False)
        rank = int(np.sum(s > 1e-9 * max(float(s[0]), 1e-300)))
        self.basis = vt[:rank]
        zh = x @ self.basis.T
        self.lo, self.hi, self.equations = None, None, None
        if rank == 1:
            self.lo, self.hi = zh[:, 0].min(), zh[:, 0].max()
        elif rank >= 2:
            from scipy.spatial import ConvexHull

            self.equations = ConvexHull(zh).equations  # [unit normal, offset]: inside <=> n . z + b <= 0

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool for points (n, 3) [m]."""
        y = np.atleast_2d(np.asarray(points, float)) - self.centre
        z = y @ self.basis.T
        inside = np.linalg.norm(y - z @ self.basis, axis=1) <= self.tol
        if self.lo is not None:
            inside &= (z[:, 0] >= self.lo - self.tol) & (z[:, 0] <= self.hi + self.tol)
        elif self.equations is not None:
            eq = self.equations
            inside &= np.all(z @ eq[:, :-1].T + eq[:, -1] <= self.tol, axis=1)
        return inside


def in_hull(points: np.ndarray, hull_points: np.ndarray, tol: float = HULL_TOL_M) -> np.ndarray:
    """For points (n, 3) [m]: inside the convex hull of ``hull_points`` (k, 3) within ``tol`` [m]
    (:class:`Hull`)."""
    return Hull(hull_points, tol).contains(points)


def _positions(traj: Trajectory, dt: float) -> np.ndarray:
    return sample(traj, dt).pos[:, :3]


def training_points(cfg: dict[str, Any], robot: Robot, branch: str) -> np.ndarray:
    """Training reference positions [m] of ``branch``: sim = the linear and circular training
    trajectories, lab = the experiment paths; each sampled at its kind's action cycle."""
    col = cfg["collect"]
    if branch == "sim":
        sets = trajectory_sets(cfg, robot, ("linear", "circular"))
        trajs = [(t, col[t.kind]["dt_action"]) for t in sets.values() if t.set == "train"]
    else:
        sets = trajectory_sets(cfg, robot, ("experiment",))
        trajs = [(t, col["experiment"]["dt_action"]) for t in sets.values()]
    return np.vstack([_positions(t, dt) for t, dt in trajs])


def hull_flags(cfg: dict[str, Any], robot: Robot, branch: str) -> dict[str, bool]:
    """name -> whether the held-out trajectory stays inside the training hull of ``branch``."""
    col = cfg["collect"]
    hull = Hull(training_points(cfg, robot, branch))
    if branch == "lab":
        trajs = {n: (t, col["experiment"]["dt_action"]) for n, t in lab_trajectories(cfg, robot).items()}
    else:
        trajs = {n: (t, col[t.kind]["dt_action"]) for n, t in sim_trajectories(cfg, robot).items()}
    return {n: bool(hull.contains(_positions(t, dt)).all()) for n, (t, dt) in trajs.items()}


# ---- checks needing the robots --------------------------------------------------------------------------
def check_entries(cfg: dict[str, Any], robots: dict[str, Robot]) -> None:
    """One-line :class:`ConfigError` naming the entry for a point outside the workspace box or a
    trajectory infeasible under ``feasibility.require`` at the nominal mass or any payload's mass.

    ``robots``: {"lab": lab robot, "sim": simulation robot}.
    """
    from cdprl.commands.robot import trajectory_feasibility

    require = (cfg.get("feasibility") or {}).get("require", "closed_form")
    g, col = section(cfg), cfg["collect"]
    built = {**lab_trajectories(cfg, robots["lab"]), **sim_trajectories(cfg, robots["sim"])}
    for name, key, i, e in entries(cfg):
        robot = robots[LISTS[key][0]]
        where = f"generalisation.{key}[{i}]"
        lo, hi = robot.workspace_lower[:3], robot.workspace_upper[:3]
        traj = built[name]
        for pt in ("start", "end"):
            if pt in e or (pt == "start" and key != "sim_arcs"):
                p = np.asarray(robot.home[:3], float) + np.asarray(e.get(pt, [0.0, 0.0, 0.0]), float)
                if np.any(p < lo) or np.any(p > hi):
                    raise ConfigError(
                        f"{where}.{pt}: outside the workspace of {robot.name} ({_box(lo, hi)})",
                        key=("generalisation", key, i, pt),
                    )
        dt = col["experiment"]["dt_plc"] if key == "lab_lines" else col[traj.kind]["dt_dynamics"]
        s = sample(traj, dt)
        out = np.any((s.pos[:, :3] < lo) | (s.pos[:, :3] > hi), axis=1)
        if out.any():
            raise ConfigError(
                f"{where}: {name} leaves the workspace of {robot.name} at t = {s.t[np.argmax(out)]:.3f} s "
                f"({_box(lo, hi)})",
                key=("generalisation", key, i),
            )
        if require == "none":
            continue
        for rel in [None, *g["payload_rel"]]:
            r = robot if rel is None else dataclasses.replace(robot, mass=robot.mass * (1.0 + rel))
            res = trajectory_feasibility(r, traj, dt)[require]
            if not res["feasible"]:
                v = res["first_violation"]
                f_txt = "singular" if v["tension_n"] is None else f"{v['tension_n']:.1f} N"
                at = "the nominal mass" if rel is None else f"payload_rel {rel:g} ({r.mass:g} kg)"
                raise ConfigError(
                    f"{where}: {name} is {require.replace('_', '-')} infeasible on {robot.name} at {at}: "
                    f"t = {res['first_infeasible_t_s']:.3f} s, cable {v['cable']} {f_txt}, limits "
                    f"[{robot.f_min:g}, {robot.f_max:g}] N",
                    key=("generalisation", key, i),
                )


def _box(lo: np.ndarray, hi: np.ndarray) -> str:
    return "box " + " x ".join(f"[{a:g}, {b:g}]" for a, b in zip(lo, hi, strict=True)) + " m"


def load_robots(cfg: dict[str, Any]) -> dict[str, Robot]:
    from cdprl.robot import load_robot

    return {"lab": load_robot(cfg["lab_robot"]), "sim": load_robot(cfg["robot"])}


# ---- runs -----------------------------------------------------------------------------------------------
def _row(branch, controller, policy, seed, traj, payload, inside, metrics, terminated) -> dict[str, Any]:
    """One table row; ``metrics`` of a finished episode, or of a terminated one (its ``reason`` kept)."""
    errs = {k: (float("nan") if terminated else float(metrics[k])) for k in ERRORS}
    return {
        "branch": branch,
        "controller": controller,
        "policy": policy or NO_POLICY,
        "seed": int(seed),
        "trajectory": traj,
        "payload_rel": float(payload),
        "in_hull": int(inside),
        **errs,
        "terminated": int(terminated),
        "reason": str(metrics.get("reason") or "") if terminated else "",
    }


def _checked(cfg: dict[str, Any], branch: str, hull: dict[str, bool] | None) -> dict[str, bool]:
    """The hull flags of ``branch``'s held-out trajectories: from ``hull`` (the check rule's list, which
    must name exactly these) or checked and measured here."""
    names = [n for n, key, _, _ in entries(cfg) if LISTS[key][0] == branch]
    if not names:
        what = "lab_lines" if branch == "lab" else "sim_lines or sim_arcs"
        raise CdprlError(f"generalise: no generalisation.{what} in the config")
    if hull is None:
        robots = load_robots(cfg)
        check_entries(cfg, robots)
        return hull_flags(cfg, robots[branch], branch)
    missing = [n for n in names if n not in hull]
    if missing:
        raise CdprlError(f"generalise: trajectory list lacks {missing} (rerun 'cdprl generalise check')")
    return {n: hull[n] for n in names}


def check(cfg: dict[str, Any]) -> list[dict[str, Any]]:
    """Check every held-out entry (:func:`check_entries`) and list them: trajectory, branch, kind,
    duration_s, in_hull."""
    robots = load_robots(cfg)
    check_entries(cfg, robots)
    out = []
    for branch, trajs in (
        ("lab", lab_trajectories(cfg, robots["lab"])),
        ("sim", sim_trajectories(cfg, robots["sim"])),
    ):
        flags = hull_flags(cfg, robots[branch], branch) if trajs else {}
        out += [
            {
                "trajectory": n,
                "branch": branch,
                "kind": t.kind,
                "duration_s": t.duration,
                "in_hull": int(flags[n]),
            }
            for n, t in trajs.items()
        ]
    return out


TRAJ_COLUMNS = ("trajectory", "branch", "kind", "duration_s", "in_hull")


def read_hull(path: str | os.PathLike) -> dict[str, bool]:
    """trajectory -> in_hull from the list :func:`check` wrote."""
    return {r["trajectory"]: bool(int(r["in_hull"])) for r in read_csv(path, required=TRAJ_COLUMNS)}


def run_sim(
    cfg: dict[str, Any],
    controller: str,
    policy_dir: str | None,
    policy: str | None,
    seed: int,
    hull: dict[str, bool] | None = None,
) -> list[dict[str, Any]]:
    """Rows of ``controller`` (+ the policy ``policy`` in ``policy_dir`` for drl) on every simulation
    held-out trajectory at every payload (:func:`cdprl.evaluate.evaluate` per payload).

    ``hull``: the checked list's in_hull flags (:func:`check`); None = check and measure here."""
    from cdprl.evaluate import evaluate
    from cdprl.robot import load_robot

    if controller not in SIM_CONTROLLERS:
        raise CdprlError(f"generalise: sim controller '{controller}' unknown (choose from {SIM_CONTROLLERS})")
    inside = _checked(cfg, "sim", hull)
    trajs = sim_trajectories(cfg, load_robot(cfg["robot"]))
    rows = []
    for p in section(cfg)["payload_rel"]:
        got, _ = evaluate(
            cfg, controller, policy_dir, policy or controller, seed, trajectories=trajs, payload_rel=p
        )
        for r in sorted(got, key=lambda r: list(trajs).index(r["trajectory"])):
            t = r["trajectory"]
            rows.append(_row("sim", controller, policy, seed, t, p, inside[t], r, bool(r["terminated"])))
    return rows


def run_lab(
    cfg: dict[str, Any],
    controller: str,
    policy_dir: str | None,
    seed: int,
    dataset: str | None = None,
    policy: str | None = None,
    hull: dict[str, bool] | None = None,
) -> list[dict[str, Any]]:
    """Rows of ``controller`` on every lab line at every payload: each line in the test line's place,
    through the PLC link, scored from the matched Vicon log (:func:`evaluate_testline`; its recordings
    go to a temporary folder). A plant failure is a terminated row. ``hull``: as for :func:`run_sim`."""
    from cdprl.lab.testline import evaluate_testline
    from cdprl.plant import PlantFailure

    if controller not in LAB_CONTROLLERS:
        raise CdprlError(f"generalise: lab controller '{controller}' unknown (choose from {LAB_CONTROLLERS})")
    inside = _checked(cfg, "lab", hull)
    lines = [(n, e) for n, key, _, e in entries(cfg) if key == "lab_lines"]
    rows = []
    for name, e in lines:
        line_cfg = lab_config(cfg, e)
        for p in section(cfg)["payload_rel"]:
            with tempfile.TemporaryDirectory(prefix="cdprl-gen-") as tmp:
                try:
                    m = evaluate_testline(
                        line_cfg, controller, policy_dir, controller, seed, tmp, dataset, payload_rel=p
                    )
                    stop = bool(m["terminated"])
                except PlantFailure as exc:
                    m, stop = {"reason": f"plant failure: {' '.join(str(exc).split())}"}, True
            rows.append(_row("lab", controller, policy, seed, name, p, inside[name], m, stop))
    return rows


# ---- table ----------------------------------------------------------------------------------------------
def write_table(rows: Sequence[dict[str, Any]], path: str | os.PathLike) -> None:
    """Rows as the generalisation CSV (:data:`COLUMNS`, ``%.6g``, NaN for terminated errors)."""
    if not rows:
        raise CdprlError(f"{path}: no generalisation rows to write")
    write_csv(path, COLUMNS, [[r[c] for c in COLUMNS] for r in rows])


def read_table(paths: Sequence[str | os.PathLike]) -> list[dict[str, Any]]:
    """Rows of generalisation CSVs, typed; sorted by branch, controller order, policy, seed, config order
    of the trajectories (first appearance), payload."""
    rows = []
    for p in paths:
        for r in read_csv(p, required=[c for c in COLUMNS if c not in OPTIONAL]):
            rows.append(
                {
                    "reason": "",
                    **r,
                    "seed": int(r["seed"]),
                    "payload_rel": float(r["payload_rel"]),
                    "in_hull": int(r["in_hull"]),
                    "terminated": int(r["terminated"]),
                    **{k: float(r[k]) for k in ERRORS},
                }
            )
    if not rows:
        raise CdprlError("generalisation table: no rows")
    traj_order = {t: i for i, t in enumerate(dict.fromkeys(r["trajectory"] for r in rows))}
    return sorted(
        rows,
        key=lambda r: (
            BRANCHES.index(r["branch"]),
            _ctl_key(label(r)),
            r["seed"],
            traj_order[r["trajectory"]],
            r["payload_rel"],
        ),
    )


_ORDER = ("open_loop", "open_loop_tension", "calibrated", "behaviour_max")


def label(r: dict[str, Any]) -> str:
    """Controller label of a row: the baseline's name, or ``drl_<policy>``."""
    return r["controller"] if r["policy"] == NO_POLICY else f"{r['controller']}_{r['policy']}"


def _ctl_key(lbl: str) -> tuple[int, str]:
    return (_ORDER.index(lbl) if lbl in _ORDER else len(_ORDER), lbl)


def aggregate(rows: Sequence[dict[str, Any]], by: Sequence[str], metric: str = "end_mm") -> dict:
    """Group rows by (branch, label, *by) -> (mean of ``metric`` over finished runs, n runs, n terminated).

    A group whose runs all terminated has mean NaN."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["branch"], label(r), *(r[k] for k in by)), []).append(r)
    out = {}
    for k, rs in groups.items():
        ok = [r[metric] for r in rs if not r["terminated"]]
        out[k] = (float(np.mean(ok)) if ok else float("nan"), len(rs), sum(r["terminated"] for r in rs))
    return out


def _cell(mean: float, n: int, term: int) -> str:
    txt = "-" if math.isnan(mean) else f"{mean:.3g}"
    return f"{txt} ({term}/{n} term.)" if term else txt


def table_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The Markdown table: mean end-point error [mm] per controller and payload (over trajectories and
    seeds, finished runs only; terminated runs counted), then per held-out trajectory."""
    out = [
        "Generalisation: end-point error [mm] on held-out trajectories and payloads, mean over finished runs "
        "(trajectories and seeds); terminated runs have no error and are counted as '(k/n term.)'. "
        "in hull: the trajectory stays inside the convex hull of the training reference positions.",
        "",
    ]
    pay = aggregate(rows, ("payload_rel",))
    per = aggregate(rows, ("trajectory",))
    hull = {(r["branch"], r["trajectory"]): r["in_hull"] for r in rows}
    for branch in BRANCHES:
        sub = [r for r in rows if r["branch"] == branch]
        if not sub:
            continue
        labels = sorted({label(r) for r in sub}, key=_ctl_key)
        pays = sorted({r["payload_rel"] for r in sub})
        trajs = list(dict.fromkeys(r["trajectory"] for r in sub))
        out += [
            f"## {branch}: by payload",
            "",
            "| controller | " + " | ".join(f"{p:+g}" for p in pays) + " |",
        ]
        out.append("|---|" + "---|" * len(pays))
        out += [f"| {c} | " + " | ".join(_cell(*pay[(branch, c, p)]) for p in pays) + " |" for c in labels]
        out += ["", f"## {branch}: by held-out trajectory", ""]
        out.append("| controller | " + " | ".join(trajs) + " |")
        out.append("|---|" + "---|" * len(trajs))
        out.append("| in hull | " + " | ".join("yes" if hull[(branch, t)] else "no" for t in trajs) + " |")
        out += [f"| {c} | " + " | ".join(_cell(*per[(branch, c, t)]) for t in trajs) + " |" for c in labels]
        out.append("")
        out += _terminated_markdown(branch, [r for r in sub if r["terminated"]])
    return "\n".join(out)


def _terminated_markdown(branch: str, dead: Sequence[dict[str, Any]]) -> list[str]:
    """Lines listing ``branch``'s terminated runs with the reason each stopped (none: no lines)."""
    if not dead:
        return []
    out = [f"## {branch}: terminated runs", "", "| controller | seed | trajectory | payload | reason |"]
    out.append("|---|---|---|---|---|")
    for r in dead:
        reason = r["reason"].replace("|", "/") or "?"
        cells = (label(r), r["seed"], r["trajectory"], f"{r['payload_rel']:+g}", reason)
        out.append("| " + " | ".join(str(c) for c in cells) + " |")
    return [*out, ""]


def write_markdown(rows: Sequence[dict[str, Any]], path: str | os.PathLike) -> None:
    write_text_atomic(path, table_markdown(rows))


# ---- claim G --------------------------------------------------------------------------------------------
def _ratios(means: dict[str, tuple[float, int, int]]) -> dict[str, tuple[float, int, int]]:
    """label -> (mean end error / open loop's, n, n terminated)."""
    ol = means.get("open_loop", (float("nan"), 0, 0))[0]
    return {k: (m / ol if ol > 0 else float("nan"), n, t) for k, (m, n, t) in means.items()}


def _ratio_hi(rows: Sequence[dict[str, Any]], branch: str, lbl: str, ratio: float, ol: float) -> float:
    """Upper 95 % bound of ``lbl``'s held-out ratio ``ratio``: plus the Student-t half-width over seeds of
    the per-seed ratios (each seed's mean end_mm over its finished runs / open loop's mean ``ol`` [mm]);
    the ratio itself with one seed; NaN without finished runs or a positive open-loop mean."""
    from cdprl.tables import ci95

    per: dict[int, list[float]] = {}
    for r in rows:
        if r["branch"] == branch and label(r) == lbl and not r["terminated"]:
            per.setdefault(r["seed"], []).append(float(r["end_mm"]))
    if not per or not ol > 0:
        return float("nan")
    half = ci95(np.array([np.mean(v) / ol for v in per.values()]))
    return ratio + (0.0 if math.isnan(half) else half)


def _reference(
    runs: Sequence[tuple[str, float, bool, str]],
) -> tuple[dict[str, tuple[float, int, int]], dict[str, list[str]]]:
    """From (label, end_mm, terminated, where and why) runs: label -> (mean end_mm of the finished runs
    [mm], n runs, n terminated) and label -> the terminated runs' lines. A terminated run is a failure:
    counted, never averaged (whatever number it holds)."""
    done: dict[str, list[float]] = {}
    count: dict[str, list[int]] = {}
    dead: dict[str, list[str]] = {}
    for lbl, end, term, why in runs:
        c = count.setdefault(lbl, [0, 0])
        c[0] += 1
        if term:
            c[1] += 1
            dead.setdefault(lbl, []).append(why)
        else:
            done.setdefault(lbl, []).append(end)
    means = {k: (float(np.mean(done[k])) if k in done else float("nan"), n, t) for k, (n, t) in count.items()}
    return means, dead


def claim_g(
    gen_rows: Sequence[dict[str, Any]],
    sim_eval_rows: Sequence[dict[str, Any]] = (),
    lab_metrics: Sequence[dict[str, Any]] = (),
    margin: float = 0.1,
):
    """Claim G: over the held-out trajectories and payloads, each DRL controller beats open loop (its
    end-error ratio to open loop's below 1 with its 95 % CI over seeds) and that ratio is no worse than on
    the test line (lab) or the validation trajectories (sim) plus ``margin``. Terminated runs, held-out or
    reference, fail the controller's check (a no-op, constant or NaN policy fails it too: a tie with open
    loop is no win, NaN compares false). Returns (Claim, Markdown lines with every controller's ratios)."""
    from cdprl.tables import Claim

    claim = Claim(
        "G",
        "without retraining, on held-out trajectories and payloads, the DRL controller beats open loop and "
        "its DRL/open-loop end-error ratio is no worse than on the test line (lab) or the validation "
        f"trajectories (sim) plus {margin:g}",
        [
            "ratio = a controller's mean end_mm over its finished runs / open loop's mean end_mm over its "
            "finished runs, on the same set (held-out: all trajectories, payloads and seeds)",
            "each DRL controller beats open loop on the held-out set: the ratio plus its 95 % CI half-width "
            "over seeds (Student t, per-seed ratios; one seed: the ratio) below 1",
            f"each DRL controller: held-out ratio <= reference ratio + {margin:g}",
            "none of its held-out or reference runs terminated (a terminated run is a failure, never "
            "averaged)",
        ],
        words=("HOLDS", "DOES NOT HOLD"),
    )
    gen = {b: {} for b in BRANCHES}
    for (b, lbl), v in aggregate(gen_rows, ()).items():
        gen[b][lbl] = v
    gen_dead: dict[tuple[str, str], list[str]] = {}
    for r in gen_rows:
        if r["terminated"]:
            why = f"seed {r['seed']} {r['trajectory']} payload {r['payload_rel']:+g}: {r['reason'] or '?'}"
            gen_dead.setdefault((r["branch"], label(r)), []).append(why)
    sim_runs = [
        (
            r["label"] if r["label"] in _ORDER else f"drl_{r['label']}",
            float(r["end_mm"]),
            bool(r.get("terminated", False)),
            f"seed {r.get('seed', '?')} {r.get('trajectory', '?')}: {r.get('reason') or '?'}",
        )
        for r in sim_eval_rows
    ]
    lab_runs = [
        (
            "drl_experiment" if m["controller"] == "drl" else m["controller"],
            float(m["end_mm"]),
            bool(m.get("terminated", False)),
            f"seed {m.get('seed', '?')}: {m.get('reason') or '?'}",
        )
        for m in lab_metrics
    ]
    ref, ref_dead = {}, {}
    for b, runs in (("sim", sim_runs), ("lab", lab_runs)):
        ref[b], ref_dead[b] = _reference(runs)
    where = {"lab": "test line", "sim": "validation"}
    lines = [
        "### Claim G numbers: mean end-point error and its ratio to open loop's, per controller",
        "",
        "| branch | controller | held-out end [mm] | held-out ratio | terminated | reference end [mm] | "
        "reference ratio | reference set | held-out ratio upper 95 % | reference terminated |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    nan3 = (float("nan"), 0, 0)
    for b in BRANCHES:
        if not gen[b]:
            continue
        if "open_loop" not in gen[b] or "open_loop" not in ref[b]:
            claim.missing.append(f"open loop on the {b} held-out and {where[b]} sets")
            continue
        rg, rr = _ratios(gen[b]), _ratios(ref[b])
        ol, rol = gen[b]["open_loop"][0], ref[b]["open_loop"][0]
        for lbl in sorted(gen[b], key=_ctl_key):
            m, n, t = gen[b][lbl]
            rm, rn, rt = ref[b].get(lbl, nan3)
            a, r0 = rg[lbl][0], rr.get(lbl, nan3)[0]
            hi = _ratio_hi(gen_rows, b, lbl, a, ol)
            lines.append(
                f"| {b} | {lbl} | {m:.3g} | {a:.3g} | {t}/{n} | {rm:.3g} | {r0:.3g} | {where[b]} | "
                f"{hi:.3g} | {rt}/{rn} |"
            )
            if not lbl.startswith("drl_"):
                continue
            if lbl not in ref[b]:
                claim.missing.append(f"{lbl} on the {where[b]} set")
                continue
            name = f"{b}: {lbl}"
            dead = [
                *([f"{lbl} held-out {t}/{n}: " + ", ".join(gen_dead[(b, lbl)])] if t else []),
                *([f"{lbl} on the {where[b]} {rt}/{rn}: " + ", ".join(ref_dead[b][lbl])] if rt else []),
            ]
            if dead:
                claim.terminated[name] = "; ".join(dead)
            ok = not dead and bool(hi < 1.0) and bool(a <= r0 + margin)
            claim.checks.append(
                (
                    name,
                    ok,
                    f"held-out ratio {a:.3g}, upper 95 % {hi:.3g} ({m:.3g} / {ol:.3g} mm) vs {where[b]} "
                    f"{r0:.3g} ({rm:.3g} / {rol:.3g} mm) + {margin:g}; {t}/{n} held-out and {rt}/{rn} "
                    f"{where[b]} runs terminated",
                )
            )
    if not claim.checks and not claim.missing:
        claim.missing.append("DRL rows in the generalisation table")
    return claim, [*lines, ""]
