"""``cdprl robot``: tension feasibility of every configured trajectory; data for Fig. 2 and Fig. 7.

For each trajectory on the robot that runs it — simulation robot (``robot``): the linear and circular sets,
sampled at their ``collect.<kind>.dt_dynamics``; lab robot (``lab_robot``): the experiment paths and the
test line, sampled at ``collect.experiment.dt_plc`` — the external wrench of the reference motion
(:func:`cdprl.tension.dynamic_wrench`: inertia, Coriolis and gravity, docs/design.md §3.3) is distributed
with the closed form (eq. 2-5) and the improved closed form at every sample, within the robot's
[f_min, f_max].

Writes ``OUT/feasibility.json`` (per robot, per trajectory and method: feasible, number of infeasible
samples, first infeasible time, min/max tension and where) and ``OUT/feasibility.prov.json``; with
``--figdir`` also ``fig2_robot.json`` and ``fig7_trajectories.csv`` there.  Exits 1 with one line if any
trajectory is infeasible under the method ``feasibility.require`` names (details then go to
``OUT/feasibility.failed.json`` and stdout; ``feasibility.json`` is not written).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from cdprl.commands.common import check_outputs
from cdprl.config import ConfigError, load_config, subset
from cdprl.errors import CdprlError
from cdprl.io import write_json_atomic
from cdprl.robot import Robot, load_robot
from cdprl.trajectory import Trajectory, sample, trajectory_sets

__all__ = ["CONFIG_KEYS", "METHODS", "add_arguments", "feasibility_report", "main", "trajectory_feasibility"]

CONFIG_KEYS = ("robot", "lab_robot", "trajectories", "collect", "feasibility")
METHODS = ("closed_form", "improved_closed_form")
ROLE_KINDS = {"simulation": ("linear", "circular"), "lab": ("experiment", "test")}
FIG7_DT = 0.05  # s, sample interval of the Fig. 7 data (drawing only)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        required=True,
        help="config YAML file, or the rule's config subset as inline JSON ('{...}')",
    )
    p.add_argument("--out", required=True, help="output folder (feasibility.json, feasibility.prov.json)")
    p.add_argument("--figdir", default=None, help="also write the Fig. 2 / Fig. 7 data files here")


def read_cli_config(spec: str) -> dict[str, Any]:
    """A config from ``--config``: a YAML path (validated in full) or inline JSON (a validated subset)."""
    if spec.lstrip().startswith("{"):
        try:
            obj = json.loads(spec)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"--config: inline JSON is malformed ({exc.msg} at char {exc.pos})") from None
        return load_config(obj, partial=True, source="--config")
    return load_config(spec)


def _r(x: float) -> float:
    return round(float(x), 6)


def _method_summary(t: np.ndarray, f: np.ndarray, ok: np.ndarray, robot: Robot) -> dict[str, Any]:
    bad = np.flatnonzero(~ok)
    fin = np.where(np.isfinite(f), f, np.nan)
    k_min, k_max = np.unravel_index(np.nanargmin(fin), f.shape), np.unravel_index(np.nanargmax(fin), f.shape)
    out: dict[str, Any] = {
        "feasible": bool(bad.size == 0),
        "n_infeasible": int(bad.size),
        "first_infeasible_t_s": None,
        "first_violation": None,
        "min_tension_n": _r(fin[k_min]),
        "min_tension_at": {"t_s": _r(t[k_min[0]]), "cable": int(k_min[1]) + 1},
        "max_tension_n": _r(fin[k_max]),
        "max_tension_at": {"t_s": _r(t[k_max[0]]), "cable": int(k_max[1]) + 1},
    }
    if bad.size:
        j = int(bad[0])
        excess = np.maximum(robot.f_min - f[j], f[j] - robot.f_max)
        excess = np.where(np.isnan(excess), np.inf, excess)
        c = int(np.argmax(excess))
        out["first_infeasible_t_s"] = _r(t[j])
        out["first_violation"] = {
            "cable": c + 1,
            "tension_n": None if not np.isfinite(f[j, c]) else _r(f[j, c]),
        }
    return out


def trajectory_feasibility(robot: Robot, traj: Trajectory, dt: float) -> dict[str, Any]:
    """CF and ICF feasibility of ``traj`` on ``robot`` at every sample (dt s) under the dynamic wrench."""
    from cdprl.tension import closed_form, dynamic_wrench, improved_closed_form

    s = sample(traj, dt)
    w = dynamic_wrench(robot, s.pos, s.vel, s.acc)
    rec: dict[str, Any] = {
        "kind": traj.kind,
        "set": traj.set,
        "duration_s": _r(traj.duration),
        "dt_s": dt,
        "n_samples": int(s.t.size),
        "peak_speed_mps": _r(np.linalg.norm(s.vel[:, :3], axis=1).max()),
        "peak_acc_mps2": _r(np.linalg.norm(s.acc[:, :3], axis=1).max()),
    }
    for name, fn in (("closed_form", closed_form), ("improved_closed_form", improved_closed_form)):
        f, ok = fn(robot, s.pos, w, robot.f_min, robot.f_max)
        rec[name] = _method_summary(s.t, np.asarray(f), np.asarray(ok, dtype=bool), robot)
    return rec


def _sample_dt(cfg: dict[str, Any], kind: str) -> float:
    col = cfg["collect"]
    return col[kind]["dt_dynamics"] if kind in ("linear", "circular") else col["experiment"]["dt_plc"]


def feasibility_report(cfg: dict[str, Any], robots: dict[str, Robot]) -> dict[str, Any]:
    """The feasibility.json content for ``robots`` = {"simulation": Robot, "lab": Robot}."""
    require = cfg.get("feasibility", {}).get("require", "closed_form")
    report: dict[str, Any] = {"robots": {}, "summary": {}}
    failures: list[str] = []
    n_total = 0
    for role, robot in robots.items():
        trajs = trajectory_sets(cfg, robot, kinds=ROLE_KINDS[role])
        entries = {
            name: trajectory_feasibility(robot, tr, _sample_dt(cfg, tr.kind)) for name, tr in trajs.items()
        }
        n_total += len(entries)
        agg: dict[str, Any] = {}
        for m in METHODS:
            agg[m] = {
                "all_feasible": all(e[m]["feasible"] for e in entries.values()),
                "infeasible": [n for n, e in entries.items() if not e[m]["feasible"]],
                "min_tension_n": min(e[m]["min_tension_n"] for e in entries.values()),
                "max_tension_n": max(e[m]["max_tension_n"] for e in entries.values()),
            }
        report["robots"][role] = {
            "name": robot.name,
            "source": Path(robot.source).name,
            "mass_kg": robot.mass,
            "f_min_n": robot.f_min,
            "f_max_n": robot.f_max,
            "home": [float(v) for v in robot.home],
            "kinds": list(ROLE_KINDS[role]),
            "summary": agg,
            "trajectories": entries,
        }
        if require != "none":
            failures += [f"{n} on {robot.name} ({role})" for n in agg[require]["infeasible"]]
    report["summary"] = {
        "require": require,
        "n_trajectories": n_total,
        "ok": not failures,
        "failures": failures,
    }
    return report


def _table(report: dict[str, Any]) -> str:
    lines = [
        f"{'robot':<16} {'trajectory':<20} {'CF':>4} {'ICF':>4} {'CF min N':>9} {'CF max N':>9} "
        f"{'v max':>6} {'first CF-infeasible t':>22}"
    ]
    for role in report["robots"].values():
        for name, e in role["trajectories"].items():
            cf, icf = e["closed_form"], e["improved_closed_form"]
            first = "-" if cf["first_infeasible_t_s"] is None else f"{cf['first_infeasible_t_s']:.3f} s"
            lines.append(
                f"{role['name']:<16} {name:<20} {'ok' if cf['feasible'] else 'NO':>4} "
                f"{'ok' if icf['feasible'] else 'NO':>4} {cf['min_tension_n']:9.1f} "
                f"{cf['max_tension_n']:9.1f} {e['peak_speed_mps']:6.2f} {first:>22}"
            )
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    from cdprl.provenance import write_sidecar

    cfg = read_cli_config(args.config)
    missing = [k for k in ("robot", "lab_robot", "trajectories", "collect") if k not in cfg]
    if missing:
        raise ConfigError(f"--config: missing section(s) {', '.join(missing)} needed by cdprl robot")
    check_outputs(folders=[args.out, *([args.figdir] if args.figdir else [])])
    robots = {"simulation": load_robot(cfg["robot"]), "lab": load_robot(cfg["lab_robot"])}
    out = Path(args.out)
    report = feasibility_report(cfg, robots)
    print(_table(report), flush=True)
    params = subset(cfg, CONFIG_KEYS)
    inputs = [r.source for r in robots.values()]
    if not report["summary"]["ok"]:
        write_json_atomic(out / "feasibility.failed.json", report)
        first = report["summary"]["failures"][0]
        role = "simulation" if first.endswith("(simulation)") else "lab"
        name = first.split(" on ")[0]
        e = report["robots"][role]["trajectories"][name][report["summary"]["require"]]
        r = robots[role]
        viol = e["first_violation"]
        f_txt = "singular" if viol["tension_n"] is None else f"{viol['tension_n']:.1f} N"
        raise CdprlError(
            f"trajectory {first} is {report['summary']['require'].replace('_', '-')} infeasible at "
            f"t = {e['first_infeasible_t_s']:.3f} s (cable {viol['cable']}: {f_txt}, limits "
            f"[{r.f_min:g}, {r.f_max:g}] N); {len(report['summary']['failures'])} of "
            f"{report['summary']['n_trajectories']} trajectories infeasible (details: "
            f"{out / 'feasibility.failed.json'})"
        )
    write_json_atomic(out / "feasibility.json", report)
    outputs = [out / "feasibility.json"]
    if args.figdir:
        from cdprl.figures import fig2_robot, fig7_trajectories

        figdir = Path(args.figdir)
        write_json_atomic(
            figdir / "fig2_robot.json", fig2_robot.robot_data([(role, r) for role, r in robots.items()])
        )
        fig7_trajectories.write_data(
            figdir / "fig7_trajectories.csv",
            trajectory_sets(cfg, robots["simulation"], kinds=("linear", "circular")),
            FIG7_DT,
        )
        outputs += [figdir / "fig2_robot.json", figdir / "fig7_trajectories.csv"]
    write_sidecar(
        out / "feasibility.prov.json",
        "robot",
        params,
        inputs=inputs,
        extra={"outputs": [str(p) for p in outputs], "fig7_dt_s": FIG7_DT},
    )
    s = report["summary"]
    print(
        f"cdprl robot: {s['n_trajectories']} trajectories feasible ({s['require']}); wrote "
        f"{', '.join(str(p) for p in outputs)}"
    )
    return 0
