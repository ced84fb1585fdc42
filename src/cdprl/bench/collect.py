"""``cdprl bench collect``: collection throughput on one core vs two processes in parallel.

Config: config/ci.yaml (linear training set, 300 steps x 10 ms per episode), cut to ``TRAJECTORIES``
training lines with ``collect.linear.repeats`` = ``SHARD_EPISODES``, so that one process collects
``TRAJECTORIES x SHARD_EPISODES`` episodes and each of two processes one paper-sized shard (the workflow
shards by trajectory: one trajectory's 50 linear episodes of 300 steps, paper §3.5).  The 1-core figure
is one ``cdprl collect`` process with ``--shards 1``; the 2-core figure is two
``cdprl collect --shard k --shards 2`` processes started together (each half the episodes), so the
scaling ratio is measured in the same run; the two settings are run ``ROUNDS`` times interleaved and the
best time of each is kept.

Two figures per setting: ``*_compute`` uses the wall time the collector reports itself (rollouts only,
after imports and robot loading; for two processes the slower one), ``transitions_per_s_*`` uses the
wall time from process launch to exit (what a workflow job sees: interpreter start-up, imports, HDF5
write).  The machine's cores may be shared with other work: ``load_avg_1min`` is recorded before the run.
Circular episodes (2 ms dynamics) are measured on one core only, with fewer episodes.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from cdprl.config import load_config, subset

TRAJECTORIES = 2  # training lines in the benchmark's linear set
SHARD_EPISODES = 50  # episodes per trajectory = per shard of the 2-process run (paper: 50 per line)
EPISODES = TRAJECTORIES * SHARD_EPISODES  # linear episodes collected by the one-core process
ROUNDS = 5  # 1-core and 2-core runs interleaved ROUNDS times; the best of each is reported (as timeit:
# the minimum is the figure least disturbed by the VM's other tenants)
CIRCULAR_EPISODES = 2
_SECTIONS = ("robot", "plant", "mdp", "collect", "trajectories")


def _ci_config() -> Path:
    """config/ci.yaml of the source tree (the bench runs from the repository or an editable install)."""
    here = Path(__file__).resolve()
    for root in (Path.cwd(), *here.parents):
        cand = root / "config" / "ci.yaml"
        if cand.is_file():
            return cand
    raise FileNotFoundError("config/ci.yaml not found (run the benchmark from the repository)")


def bench_config(kind: str, episodes: int, trajectories: int | None = None) -> dict[str, Any]:
    """The ci-scale config with ``repeats`` chosen so that the ``kind`` training set has ``episodes``;
    ``trajectories``: keep only the first that many linear training lines."""
    cfg = load_config(str(_ci_config()))
    if trajectories is not None and kind == "linear":
        lin = cfg["trajectories"]["linear"]
        lin["train_ends"] = lin["train_ends"][:trajectories]
    n_traj = len(cfg["trajectories"]["linear"]["train_ends"]) if kind == "linear" else None
    if n_traj is None:
        n_traj = len(cfg["trajectories"]["circular"]["train_radii"]) * len(
            cfg["trajectories"]["circular"]["directions"]
        )
    cfg["collect"][kind]["repeats"] = max(1, episodes // n_traj)
    return subset(cfg, _SECTIONS)


def _cdprl() -> list[str]:
    return [sys.executable, "-m", "cdprl.cli"]


def _run_parallel(cfg: dict[str, Any], kind: str, n_proc: int, tmp: Path) -> dict[str, float]:
    """Start ``n_proc`` shard processes together; returns transitions, launch-to-exit and compute wall."""
    cfg_s = json.dumps(cfg, sort_keys=True)
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    t0 = time.perf_counter()
    procs = [
        subprocess.Popen(
            [
                *_cdprl(),
                "collect",
                "--config",
                cfg_s,
                "--kind",
                kind,
                "--shard",
                str(k),
                "--shards",
                str(n_proc),
                "--out",
                str(tmp / f"{kind}_{n_proc}_{k}.h5"),
                "--quiet",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for k in range(n_proc)
    ]
    outs = [p.communicate() for p in procs]
    wall = time.perf_counter() - t0
    summaries = []
    for p, (out, err) in zip(procs, outs, strict=True):
        if p.returncode != 0:
            raise RuntimeError(f"bench collect: shard process failed ({p.returncode}): {err.strip()[-400:]}")
        summaries.append(json.loads(out.strip().splitlines()[-1]))
    return {
        "transitions": float(sum(s["transitions"] for s in summaries)),
        "wall_s": wall,
        "compute_s": max(float(s["wall_s"]) for s in summaries),
    }


def run() -> dict[str, Any]:
    """Measure and return the figures (see the module docstring)."""
    load = os.getloadavg()[0]
    res: dict[str, Any] = {
        "episodes": EPISODES,
        "shard_episodes_2cores": SHARD_EPISODES,
        "rounds": ROUNDS,
        "cpus": os.cpu_count(),
        "load_avg_1min": round(load, 2),
    }
    with tempfile.TemporaryDirectory(prefix="cdprl-bench-collect-") as d:
        tmp = Path(d)
        cfg = bench_config("linear", EPISODES, TRAJECTORIES)
        ones, twos = [], []
        for _ in range(ROUNDS):  # interleaved, so a change in the others' load hits both settings
            ones.append(_run_parallel(cfg, "linear", 1, tmp))
            twos.append(_run_parallel(cfg, "linear", 2, tmp))
        one = {
            "transitions": ones[0]["transitions"],
            **{k: min(r[k] for r in ones) for k in ("wall_s", "compute_s")},
        }
        two = {
            "transitions": twos[0]["transitions"],
            **{k: min(r[k] for r in twos) for k in ("wall_s", "compute_s")},
        }
        res["transitions"] = int(one["transitions"])
        res["transitions_per_s_1core"] = round(one["transitions"] / one["wall_s"], 1)
        res["transitions_per_s_2cores"] = round(two["transitions"] / two["wall_s"], 1)
        res["scaling"] = round(res["transitions_per_s_2cores"] / res["transitions_per_s_1core"], 3)
        res["transitions_per_s_1core_compute"] = round(one["transitions"] / one["compute_s"], 1)
        res["transitions_per_s_2cores_compute"] = round(two["transitions"] / two["compute_s"], 1)
        res["scaling_compute"] = round(
            res["transitions_per_s_2cores_compute"] / res["transitions_per_s_1core_compute"], 3
        )
        res["wall_s_1core"] = round(one["wall_s"], 2)
        res["wall_s_2cores"] = round(two["wall_s"], 2)
        circ = _run_parallel(bench_config("circular", CIRCULAR_EPISODES), "circular", 1, tmp)
        res["circular_episodes"] = CIRCULAR_EPISODES
        res["circular_transitions_per_s_1core"] = round(circ["transitions"] / circ["wall_s"], 1)
        res["circular_transitions_per_s_1core_compute"] = round(circ["transitions"] / circ["compute_s"], 1)
    res["load_avg_1min_after"] = round(os.getloadavg()[0], 2)
    return res
