"""``cdprl bench generalise``: cost of the generalisation stage at quick scale, measured per episode type.

Measured on ``config/quick.yaml``'s ``generalisation`` section (one episode each, 2 repeats, the faster
kept): a lab line through the PLC link under open loop and under a policy (``lab_*_s``, the line of the
longest duration), a simulation line and arc under open loop (the scheduled path) and under a policy
(``sim_*_s``), and the start of one job process (``job_start_s``: ``cdprl generalise run --help``'s
imports plus the policy stack). The policy is the project's actor (2 x 256, the configs'
``actor_exclude_obs``) with fresh weights and a last layer scaled by 0.01: a policy's cost does not
depend on its weights, only a trained one is not at hand here.

Estimate: each job of the stage (lab: 3 baselines + the experiment policy per seed; sim: 3 baselines +
every simulation policy per seed) costs ``job_start_s`` + its episodes (lab episodes scaled by simulated
duration from the measured lab RTF), the two trajectory checks are timed as run; the jobs are packed
longest first onto 2 cores (``quick_wall_2cores_s``; ``quick_cpu_s`` the sum). The VM is shared, so the
ratio ``lab_rtf`` (simulated seconds per wall second of a lab episode) is printed too.
"""

from __future__ import annotations

import heapq
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPEATS = 2


def _quick() -> dict[str, Any]:
    from cdprl.bench.collect import _ci_config
    from cdprl.config import load_config

    return load_config(str(_ci_config().with_name("quick.yaml")))


def _policy(cfg: dict[str, Any], out: Path) -> Path:
    """A policy folder of the project's format: actor 2 x 256 with fresh weights (last layer x 0.01)."""
    import torch

    from cdprl.policy import DeterministicActor, save_policy

    torch.manual_seed(0)
    excl = set(cfg["iql"]["sim"].get("actor_exclude_obs", []))
    cols = [c for c in range(30) if c not in excl]
    hidden = tuple(cfg["iql"]["hidden"])
    actor = DeterministicActor(30, 3, hidden, cols)
    with torch.no_grad():
        actor.layers[-1].weight.mul_(0.01)
        actor.layers[-1].bias.zero_()
    state = {f"net.{k}": v for k, v in actor.state_dict().items() if k not in ("obs_mean", "obs_std")}
    state["log_std"] = torch.zeros(3)
    meta = {
        "architecture": {"obs_dim": 30, "act_dim": 3, "hidden": list(hidden), "input_columns": cols},
        "action_scale_m": float(cfg["mdp"]["action_bound_m"]),
        "config": {"note": "bench generalise: fresh weights"},
    }
    return save_policy(out, state, actor.obs_mean, actor.obs_std, meta)


def _best(fn) -> float:
    out = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def _pack(jobs: list[float], cores: int = 2) -> float:
    """Makespan of ``jobs`` [s] packed longest first onto ``cores`` workers."""
    load = [0.0] * cores
    for j in sorted(jobs, reverse=True):
        heapq.heappush(load, heapq.heappop(load) + j)
    return max(load)


def run() -> dict[str, Any]:
    from cdprl import generalise as g
    from cdprl.evaluate import evaluate
    from cdprl.lab.testline import evaluate_testline

    cfg = _quick()
    robots = g.load_robots(cfg)
    t0 = time.perf_counter()
    g.check(cfg)
    check_s = time.perf_counter() - t0
    lab_lines = [(n, e) for n, key, _, e in g.entries(cfg) if key == "lab_lines"]
    sims = g.sim_trajectories(cfg, robots["sim"])
    payloads = g.section(cfg)["payload_rel"]
    rest = float(cfg["lab"]["rest_s"])
    lab_dur = {n: float(e["duration_s"]) + float(e.get("hold_s", 1.0)) + 2 * rest for n, e in lab_lines}
    name, entry = max(lab_lines, key=lambda ne: lab_dur[ne[0]])
    line = next(t for t in sims.values() if t.kind == "linear")
    arc = next(t for t in sims.values() if t.kind == "circular")
    res: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="cdprl-bench-gen-") as tmp:
        pol = str(_policy(cfg, Path(tmp) / "policy"))
        line_cfg = g.lab_config(cfg, entry)
        for key, ctl, pdir in (("lab_open_loop_s", "open_loop", None), ("lab_drl_s", "drl", pol)):
            res[key] = _best(lambda c=ctl, p=pdir: evaluate_testline(line_cfg, c, p, c, 0, Path(tmp) / "tl"))
        for kind, traj in (("line", line), ("arc", arc)):
            one = {traj.name: traj}
            for key, ctl, pdir in (
                (f"sim_{kind}_open_loop_s", "open_loop", None),
                (f"sim_{kind}_drl_s", "drl", pol),
            ):
                res[key] = _best(lambda c=ctl, p=pdir, o=one: evaluate(cfg, c, p, c, 0, trajectories=o))
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", "import torch, cdprl.commands.generalise, cdprl.evaluate, cdprl.lab.testline"],
        check=True,
    )
    res["job_start_s"] = time.perf_counter() - t0
    res["lab_rtf"] = lab_dur[name] / res["lab_open_loop_s"]
    res["check_s"] = check_s
    n_seeds, n_pol = len(cfg["seeds"]), len(cfg["iql"]["policies"])
    lab_sim_s = sum(lab_dur.values()) * len(payloads)  # simulated seconds per lab job

    def lab_job(ctl: str) -> float:
        return res["job_start_s"] + lab_sim_s / lab_dur[name] * res[f"lab_{ctl}_s"]

    n_line = sum(t.kind == "linear" for t in sims.values())
    n_arc = len(sims) - n_line

    def sim_job(ctl: str) -> float:
        return res["job_start_s"] + len(payloads) * (
            n_line * res[f"sim_line_{ctl}_s"] + n_arc * res[f"sim_arc_{ctl}_s"]
        )

    jobs = [lab_job("open_loop")] * 3 + [lab_job("drl")] * n_seeds
    jobs += [sim_job("open_loop")] * 3 + [sim_job("drl")] * (n_pol * n_seeds)
    res.update(
        quick_jobs=len(jobs),
        quick_episodes=len(payloads) * ((3 + n_seeds) * len(lab_lines) + (3 + n_pol * n_seeds) * len(sims)),
        quick_cpu_s=float(sum(jobs) + 2 * check_s),
        quick_wall_2cores_s=float(_pack(jobs) + check_s),
        longest_job_s=float(max(jobs)),
    )
    return {
        k: (round(v, 3) if isinstance(v, float) else v)
        for k, v in res.items()
        if not isinstance(v, np.ndarray)
    }
