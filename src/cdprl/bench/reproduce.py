"""``cdprl bench reproduce``: projected wall time of ``make reproduce`` on N cores, beside the compute bound.

The jobs and their dependencies are the workflow's own: ``snakemake -n --forceall --dag`` on the config
(default config/config.yaml) is parsed into one node per job (rule + wildcards) and one edge per input.
Every job kind is then measured in this process, on this machine, at the config's sizes:

* ``collect_shard`` — one behaviour episode of each training kind (linear, circular), s per episode;
* ``sim_dataset`` — merging two synthetic raw-reward shards (:func:`cdprl.collect.finalise`), s per
  transition;
* ``train_sim`` / ``train_experiment`` — IQL gradient steps with the ``sim`` / ``experiment`` preset at the
  config's batch, widths, torch threads and policy-update period, s per step;
* ``eval_*``, ``generalise_sim_*`` — one validation episode per trajectory kind (linear, circular) under a
  policy (fresh weights: the cost does not depend on them), s per episode;
* ``lab_evaluate`` — the test line through the emulated PLC link (:func:`cdprl.lab.testline
  .evaluate_testline`); its simulated seconds per wall second (``lab_rtf``) scale the recordings
  (``lab_record``: every experiment path's episode) and ``generalise_lab`` (its lines x payloads);
* ``lab_dataset`` — timeline matching of one synthetic 10 s episode, scaled by the episodes' durations;
* ``generalise_check`` — the check of the config's held-out entries, timed as run (both branches; each
  of the two jobs is given half);
* every job also pays ``job_start_s``: one process importing torch, matplotlib and the command modules.
  Rules with nothing else measured (robot, figures, tables, run index) are projected at ``job_start_s``
  alone and listed in ``startup_only_rules``.

Each job's projected duration (core-seconds, one core per job: training runs ``iql.torch_threads``) is
scheduled on ``cores`` workers by list scheduling (a job starts when its inputs are done and a core is
free; among the ready jobs the one with the longest remaining dependency chain goes first), which gives
``projected_wall_s``. Snakemake's own scheduler may order jobs differently; with one core the makespan is
the serial sum on any order.

Compute bound: the IQL trainings' GEMM FLOPs (:func:`iql_step_gemms`: forward and backward of the actor,
the twin Q and V, the target-Q and V forwards; per step averaged over the policy-update period) at the
fp32 GEMM rate of one core measured in this run at exactly those shapes (``torch.baddbmm``/``bmm``), plus
collection and lab recording core-seconds at their measured rates, divided by ``cores``. Nothing runs
faster on this CPU in fp32 with this work split.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from cdprl.errors import CdprlError

CONFIG = "config/config.yaml"
# benchmark folder of each rule (workflow/rules/*.smk): the stages a results record sums wall time over
STAGE_OF_RULE = {
    "robot": "robot",
    "collect_shard": "collect",
    "sim_dataset": "collect",
    "train_sim": "train",
    "train_experiment": "train",
    "eval_baseline": "evaluate",
    "eval_policy": "evaluate",
    "lab_record": "lab",
    "lab_dataset": "lab",
    "lab_evaluate": "lab",
    "generalise_check": "generalise",
    "generalise_lab": "generalise",
    "generalise_sim_baseline": "generalise",
    "generalise_sim_policy": "generalise",
    "generalise_table": "generalise",
}
NO_JOB_RULES = ("all",)  # the default target: no process


# ---- the GEMMs of one IQL update ----------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Gemm:
    """``members`` batched products (m x k) @ (k x n), done ``per_step`` times per update on average."""

    members: int
    m: int
    k: int
    n: int
    per_step: float

    @property
    def flops(self) -> float:
        """FLOPs per update (multiply + add)."""
        return 2.0 * self.members * self.m * self.k * self.n * self.per_step


def mlp_gemms(sizes: Sequence[int], batch: int, members: int, backward: bool, per_step: float) -> list[Gemm]:
    """GEMMs of an MLP ``sizes`` = [in, hidden..., out] on ``batch`` rows: the forward (x W per layer),
    and with ``backward`` the weight gradients (xᵀ dz per layer) and the input gradients of every layer but
    the first (dz Wᵀ; the network's input needs no gradient)."""
    layers = list(itertools.pairwise(sizes))
    out = [Gemm(members, batch, i, o, per_step) for i, o in layers]
    if backward:
        out += [Gemm(members, i, batch, o, per_step) for i, o in layers]
        out += [Gemm(members, batch, o, i, per_step) for i, o in layers[1:]]
    return out


def iql_step_gemms(
    critic_in: int,
    actor_in: int,
    act_dim: int,
    hidden: Sequence[int],
    actor_hidden: Sequence[int],
    batch: int,
    policy_update_period: int,
    update_order: str = "jax",
) -> list[Gemm]:
    """The GEMMs of one :meth:`cdprl.iql.IQL.update`, averaged over ``policy_update_period`` steps.

    Every step: target twin-Q forward on (s, a); V forward + backward on s; V forward on s' (``jax``
    order: on policy steps V(s) and V(s') in one forward of 2 x batch rows); twin-Q forward + backward.
    Policy steps (1 in ``policy_update_period``): the actor's forward + backward.
    """
    h, hp, p = list(hidden), list(actor_hidden), 1.0 / policy_update_period
    q_sizes, v_sizes = [critic_in + act_dim, *h, 1], [critic_in, *h, 1]
    g = mlp_gemms(q_sizes, batch, 2, False, 1.0)  # Q̄ = min of the target twin
    g += mlp_gemms(v_sizes, batch, 1, True, 1.0)  # V step
    if update_order == "jax":
        g += mlp_gemms(v_sizes, batch, 1, False, 1.0 - p)  # V(s') alone on other steps
        g += mlp_gemms(v_sizes, 2 * batch, 1, False, p)  # [V(s); V(s')] on policy steps
    else:
        g += mlp_gemms(v_sizes, batch, 1, False, 1.0)
    g += mlp_gemms([actor_in, *hp, act_dim], batch, 1, True, p)
    g += mlp_gemms(q_sizes, batch, 2, True, 1.0)  # Q step
    return g


def gemm_flops(gemms: Sequence[Gemm]) -> float:
    """FLOPs per update of a GEMM list."""
    return float(sum(x.flops for x in gemms))


def gemm_rate(gemms: Sequence[Gemm], threads: int, repeats: int) -> float:
    """Measured fp32 FLOP/s of exactly these GEMMs (``torch.baddbmm``/``bmm`` on ``threads`` threads):
    total FLOPs / total time, each shape timed over ``repeats`` calls after a warm-up (best of 3)."""
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        gen = torch.Generator().manual_seed(0)
        total_s = 0.0
        for x in gemms:
            a = torch.randn(x.members, x.m, x.k, generator=gen)
            b = torch.randn(x.members, x.k, x.n, generator=gen)
            c = torch.randn(x.members, 1, x.n, generator=gen)
            for _ in range(3):
                torch.baddbmm(c, a, b)
            best = float("inf")
            for _ in range(3):
                t0 = time.perf_counter()
                for _ in range(repeats):
                    torch.baddbmm(c, a, b)
                best = min(best, (time.perf_counter() - t0) / repeats)
            total_s += best * x.per_step
    finally:
        torch.set_num_threads(old)
    return gemm_flops(gemms) / total_s


# ---- the workflow's DAG and the scheduler -------------------------------------------------------------
@dataclasses.dataclass
class Job:
    """One workflow job: its rule, wildcards and the ids of the jobs it needs."""

    id: str
    rule: str
    wildcards: dict[str, str]
    deps: set[str] = dataclasses.field(default_factory=set)


_NODE = re.compile(r'^\s*(\d+)\s*\[label\s*=\s*"([^"]*)"')
_EDGE = re.compile(r"^\s*(\d+)\s*->\s*(\d+)")


def parse_dag(dot: str) -> dict[str, Job]:
    """Jobs of a ``snakemake --dag`` dot graph: node ``N[label = "rule\\nkey: value..."]``, edge
    ``A -> B`` (A's output is B's input)."""
    jobs: dict[str, Job] = {}
    edges: list[tuple[str, str]] = []
    for line in dot.splitlines():
        if m := _EDGE.match(line):
            edges.append((m.group(1), m.group(2)))
        elif m := _NODE.match(line):
            rule, *rest = m.group(2).split("\\n")
            wc = dict(kv.split(": ", 1) for kv in rest if ": " in kv)
            jobs[m.group(1)] = Job(m.group(1), rule, wc)
    if not jobs:
        raise CdprlError("snakemake --dag: no job nodes in its output (format changed?)")
    for a, b in edges:
        if a not in jobs or b not in jobs:
            raise CdprlError(f"snakemake --dag: edge {a} -> {b} names an unknown job")
        jobs[b].deps.add(a)
    return jobs


def workflow_dag(root: Path, configfile: str) -> dict[str, Job]:
    """The jobs of ``snakemake -n --forceall --dag --configfile configfile`` run in ``root``."""
    cmd = [
        sys.executable,
        "-m",
        "snakemake",
        "-n",
        "--forceall",
        "--nolock",
        "--dag",
        "--configfile",
        configfile,
    ]
    res = subprocess.run(cmd, cwd=root, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise CdprlError(f"{configfile}: snakemake dry run failed: {res.stderr.strip().splitlines()[-1:]}")
    return parse_dag(res.stdout)


def makespan(durations: Mapping[str, float], deps: Mapping[str, set[str]], cores: int) -> float:
    """Finish time [s] of a list schedule of the jobs on ``cores`` workers.

    A job is ready when all its ``deps`` are finished; whenever a worker is free it takes the ready job
    with the longest remaining chain (its duration + the longest chain of its dependants), ties by id.
    """
    if cores < 1:
        raise CdprlError(f"cores: {cores} must be >= 1")
    users: dict[str, list[str]] = {j: [] for j in durations}
    for j, ds in deps.items():
        for d in ds:
            users[d].append(j)
    chain: dict[str, float] = {}

    def level(j: str) -> float:  # iterative longest-chain (the DAG may be deep)
        stack = [j]
        while stack:
            x = stack[-1]
            todo = [u for u in users[x] if u not in chain]
            if todo:
                stack.extend(todo)
                continue
            stack.pop()
            chain[x] = durations[x] + max((chain[u] for u in users[x]), default=0.0)
        return chain[j]

    left = {j: len(deps.get(j, ())) for j in durations}
    ready = [(-level(j), j) for j, n in left.items() if n == 0]
    heapq.heapify(ready)
    running: list[tuple[float, str]] = []
    now, done = 0.0, 0
    while ready or running:
        while ready and len(running) < cores:
            _, j = heapq.heappop(ready)
            heapq.heappush(running, (now + durations[j], j))
        now, j = heapq.heappop(running)
        done += 1
        for u in users[j]:
            left[u] -= 1
            if left[u] == 0:
                heapq.heappush(ready, (-level(u), u))
    if done != len(durations):
        raise CdprlError("makespan: the job graph has a cycle")
    return now


# ---- measurements ------------------------------------------------------------------------------------
def _repo_root() -> Path:
    from cdprl.bench.collect import _ci_config

    return _ci_config().parents[1]


def _timed(fn: Callable[[], Any]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _iql_config(cfg: dict[str, Any], name: str):
    from cdprl.learner_config import iql_config

    return iql_config(cfg, name)


def _iql_rate(data, config, steps: int) -> float:
    """Gradient steps/s of our IQL with ``config`` on ``data`` (threads as training sets them)."""
    import torch

    from cdprl.iql import IQL

    old, det = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(config.threads)
    torch.use_deterministic_algorithms(True)
    try:
        iql = IQL(data.obs_dim, data.act_dim, config, data.obs_mean, data.obs_std)
        gen = torch.Generator().manual_seed(0)

        def run(n: int) -> None:
            for _ in range(n):
                iql.update(data.batch(torch.randint(data.n, (config.batch_size,), generator=gen)))

        run(max(3, steps // 5))  # warm-up
        return steps / _timed(lambda: run(steps))
    finally:
        torch.set_num_threads(old)
        torch.use_deterministic_algorithms(det)


def _measure_iql(cfg: dict[str, Any], tmp: Path, steps: int, gemm_repeats: int) -> dict[str, Any]:
    from cdprl.dataset import read_dataset, synthetic_dataset, write_dataset
    from cdprl.training import Data, tune_malloc

    tune_malloc()  # as cdprl.training does
    arrays, infos, attrs = synthetic_dataset(n_episodes=40, steps=300)
    write_dataset(tmp / "iql.h5", arrays, infos, attrs, compression=None)
    ds = read_dataset(tmp / "iql.h5")
    out: dict[str, Any] = {}
    for name in ("sim", "experiment"):
        c = _iql_config(cfg, name)
        data = Data(ds, c)
        sps = _iql_rate(data, c, steps)
        from cdprl.iql import input_columns

        n_actor = len(input_columns(data.obs_dim, c.actor_exclude_obs))
        n_critic = len(input_columns(data.obs_dim, c.critic_exclude_obs, "critic_exclude_obs"))
        hp = c.hidden if c.actor_hidden is None else c.actor_hidden
        gemms = iql_step_gemms(
            n_critic,
            n_actor,
            data.act_dim,
            c.hidden,
            hp,
            c.batch_size,
            c.policy_update_period,
            c.update_order,
        )
        rate = gemm_rate(gemms, c.threads, gemm_repeats)
        fl = gemm_flops(gemms)
        out[name] = {
            "steps_per_s": sps,
            "gflop_per_step": fl / 1e9,
            "gemm_gflop_per_s": rate / 1e9,
            "gemm_cap_steps_per_s": rate / fl,
            "threads": c.threads,
        }
    return out


def _measure_collect(cfg: dict[str, Any], tmp: Path) -> dict[str, float]:
    """s per behaviour episode of each training kind (one episode, rollout time as the collector reports)."""
    from cdprl.collect import collect_shard, episode_list
    from cdprl.robot import load_robot

    robot = load_robot(cfg["robot"])
    out = {}
    for kind in ("linear", "circular"):
        c = json.loads(json.dumps(cfg))
        c["collect"][kind]["repeats"] = 1
        n = len(episode_list(c, robot, kind))  # one shard per trajectory: shard 0 holds one episode
        s = collect_shard(c, kind, 0, n, tmp / f"collect_{kind}.h5", progress=False)
        out[kind] = s["wall_s"] / s["episodes"]
    return out


def _measure_merge(tmp: Path, transitions: int) -> float:
    """s per transition of :func:`cdprl.collect.finalise` on two synthetic raw-reward shards."""
    from cdprl.collect import finalise
    from cdprl.dataset import synthetic_dataset, write_dataset

    shards = []
    for k in range(2):
        arrays, infos, attrs = synthetic_dataset(n_episodes=max(1, transitions // 600), steps=300, seed=k)
        shards.append(tmp / f"shard{k}.h5")
        write_dataset(shards[-1], arrays, infos, attrs)
        n = int(arrays["rewards"].shape[0])
    return _timed(lambda: finalise(shards, tmp / "merged.h5", "unit")) / (2 * n)


def _policy_dir(cfg: dict[str, Any], tmp: Path) -> str:
    from cdprl.bench.generalise import _policy

    return str(_policy(cfg, tmp / "policy"))


def _measure_eval(cfg: dict[str, Any], pol: str) -> dict[str, float]:
    """s per validation episode under the policy, per trajectory kind (the first of each kind)."""
    from cdprl.evaluate import evaluate
    from cdprl.robot import load_robot
    from cdprl.trajectory import trajectory_sets

    sets = trajectory_sets(cfg, load_robot(cfg["robot"]))
    out = {}
    for kind in ("linear", "circular"):
        name, traj = next((n, t) for n, t in sets.items() if t.kind == kind and t.set == "val")
        out[kind] = _timed(lambda n=name, t=traj: evaluate(cfg, "drl", pol, "drl", 0, trajectories={n: t}))
    return out


def _measure_lab(cfg: dict[str, Any], tmp: Path) -> dict[str, float]:
    """The test line through the emulated lab (s, simulated s, RTF) and matching s per simulated s."""
    from cdprl.bench.lab import _episode
    from cdprl.hardware.match import match_timelines
    from cdprl.lab.record import LabContext
    from cdprl.lab.testline import evaluate_testline

    ctx = LabContext.from_config(cfg)
    sim_s = float(ctx.trajectory("test_line").duration)
    wall = _timed(lambda: evaluate_testline(cfg, "open_loop", None, "open_loop", 0, tmp / "testline"))
    tp, pp, tm, pm = _episode()
    match_s = min(_timed(lambda: match_timelines(tp, pp, tm, pm)) for _ in range(2))
    return {
        "testline_s": wall,
        "testline_sim_s": sim_s,
        "rtf": sim_s / wall,
        "match_s_per_sim_s": match_s / float(tp[-1] - tp[0]),
        "paths_sim_s": {n: float(ctx.trajectory(n).duration) for n in ctx.trajectories if n != "test_line"},
    }


def _job_start_s() -> float:
    """Wall time of one process importing what a job imports (torch, matplotlib, the command modules)."""
    code = "import torch, matplotlib.pyplot, cdprl.cli, cdprl.commands.collect, cdprl.commands.train"
    return min(_timed(lambda: subprocess.run([sys.executable, "-c", code], check=True)) for _ in range(2))


# ---- the cost model ----------------------------------------------------------------------------------
def job_costs(cfg: dict[str, Any], jobs: Mapping[str, Job], m: Mapping[str, Any]) -> dict[str, float]:
    """Projected core-seconds of every job from the measurements ``m`` (keys as :func:`measure` returns)."""
    from cdprl import generalise as g
    from cdprl.collect import episode_list
    from cdprl.robot import load_robot
    from cdprl.trajectory import trajectory_sets

    robot = load_robot(cfg["robot"])
    sets = trajectory_sets(cfg, robot)
    start = m["job_start_s"]
    iql = cfg["iql"]
    steps = int(iql["epochs"]) * int(iql["steps_per_epoch"])
    col = cfg["collect"]

    def shard_episodes(kind: str, shard: int, n_shards: int) -> int:
        return sum(1 for k in range(len(episode_list(cfg, robot, kind))) if k % n_shards == shard)

    val = {k: sum(t.kind == k and t.set in cfg["evaluate"]["sets"] for t in sets.values()) for k in m["eval"]}
    eval_s = int(cfg["evaluate"]["episodes"]) * sum(val[k] * m["eval"][k] for k in val)
    gen = g.section(cfg) if cfg.get("generalisation") else {}
    payloads = len(gen.get("payload_rel", []))
    n_line, n_arc = len(gen.get("sim_lines", [])), len(gen.get("sim_arcs", []))
    gen_sim_s = payloads * (n_line * m["eval"]["linear"] + n_arc * m["eval"]["circular"])
    rest = float(cfg["lab"]["rest_s"])
    lab_lines_sim_s = sum(
        float(e["duration_s"]) + float(e.get("hold_s", 1.0)) + 2 * rest for e in gen.get("lab_lines", [])
    )
    lab = m["lab"]
    reps = int(col["experiment"]["repeats"])
    rec_sim_s = dict(lab["paths_sim_s"])

    def record_s(recset: str, shard: int) -> float:
        r, n_shards = (1, 1) if recset == "recordings_noadj" else (reps, int(col["experiment"]["shards"]))
        eps = [(n, j) for n in sorted(rec_sim_s) for j in range(r)]
        return sum(rec_sim_s[n] for k, (n, _) in enumerate(eps) if k % n_shards == shard) / lab["rtf"]

    out: dict[str, float] = {}
    for jid, job in jobs.items():
        r, wc = job.rule, job.wildcards
        if r in NO_JOB_RULES:
            out[jid] = 0.0
            continue
        if r == "collect_shard":
            kind = wc["kind"]
            cost = shard_episodes(kind, int(wc["shard"]), int(col[kind]["shards"])) * m["collect"][kind]
        elif r == "sim_dataset":
            kinds = ("linear", "circular") if wc["dataset"] == "combined" else (wc["dataset"],)
            n = sum(len(episode_list(cfg, robot, k)) * int(col[k]["steps"]) for k in kinds)
            cost = n * m["merge_s_per_transition"]
        elif r == "train_sim":
            cost = steps / m["iql"]["sim"]["steps_per_s"]
        elif r == "train_experiment":
            cost = steps / m["iql"]["experiment"]["steps_per_s"]
        elif r in ("eval_baseline", "eval_policy"):
            cost = eval_s
        elif r == "lab_record":
            cost = record_s(wc["recset"], int(wc["shard"]))
        elif r == "lab_dataset":
            cost = reps * sum(rec_sim_s.values()) * lab["match_s_per_sim_s"]
        elif r == "lab_evaluate":
            cost = lab["testline_s"]
        elif r == "generalise_check":
            cost = m["generalise_check_s"] / 2
        elif r == "generalise_lab":
            cost = payloads * lab_lines_sim_s / lab["rtf"]
        elif r in ("generalise_sim_baseline", "generalise_sim_policy"):
            cost = gen_sim_s
        else:
            cost = 0.0
        out[jid] = start + cost
    return out


def training_folder(job: Job) -> str | None:
    """The results folder of a training job (as a results record names its trainings), else None."""
    if job.rule == "train_sim":
        return f"sim/policies/{job.wildcards['policy']}/seed{job.wildcards['seed']}"
    if job.rule == "train_experiment":
        return f"lab/policies/experiment/seed{job.wildcards['seed']}"
    return None


def left_by_record(
    cfg: dict[str, Any],
    jobs: Mapping[str, Job],
    cost: Mapping[str, float],
    m: Mapping[str, Any],
    record: Path,
) -> tuple[dict[str, float], dict[str, int]]:
    """The job costs of a run continued from the results record ``record`` (``make record-continue``): a
    finished training costs its first-epoch replay (:mod:`cdprl.adopt`), a carried one the replay and its
    epochs left; every other job is redone (a new machine regenerates the data). Also the counts of
    trainings finished, carried, and the epochs the record holds."""
    from cdprl.record import read_earlier

    rec = read_earlier(record)
    if not rec:
        raise CdprlError(f"--record {record}: no record.json")
    done = set((rec.get("trainings") or {}).get("finished", []))
    carried = (rec.get("trainings") or {}).get("carried") or {}
    epochs, per_epoch = int(cfg["iql"]["epochs"]), int(cfg["iql"]["steps_per_epoch"])
    out, counts = dict(cost), {"finished": 0, "carried": 0, "epochs_recorded": 0}
    for jid, job in jobs.items():
        folder = training_folder(job)
        if folder is None or (folder not in done and folder not in carried):
            continue
        rate = m["iql"]["sim" if job.rule == "train_sim" else "experiment"]["steps_per_s"]
        at = epochs if folder in done else min(int(carried[folder]["epoch"]), epochs)
        out[jid] = m["job_start_s"] + (epochs - at + 1) * per_epoch / rate
        counts["finished" if folder in done else "carried"] += 1
        counts["epochs_recorded"] += at
    return out, counts


def measure(cfg: dict[str, Any], quick: bool = False) -> dict[str, Any]:
    """Every rate the cost model needs, measured now (``quick``: fewer IQL steps and GEMM repeats)."""
    from cdprl import generalise as g

    m: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="cdprl-bench-reproduce-") as d:
        tmp = Path(d)
        m["job_start_s"] = _job_start_s()
        m["iql"] = _measure_iql(cfg, tmp, steps=20 if quick else 60, gemm_repeats=3 if quick else 10)
        m["collect"] = _measure_collect(cfg, tmp)
        m["merge_s_per_transition"] = _measure_merge(tmp, 20_000 if quick else 60_000)
        m["eval"] = _measure_eval(cfg, _policy_dir(cfg, tmp))
        m["lab"] = _measure_lab(cfg, tmp)
        m["generalise_check_s"] = _timed(lambda: g.check(cfg)) if cfg.get("generalisation") else 0.0
    return m


def _round(x: Any) -> Any:
    if isinstance(x, float):
        return float(f"{x:.4g}")
    if isinstance(x, dict):
        return {k: _round(v) for k, v in x.items()}
    return x


def run(
    cores: int = 2, config: str = CONFIG, quick: bool = False, record: str | os.PathLike | None = None
) -> dict[str, Any]:
    """Measure, project and return the figures (see the module docstring); with ``record`` (a results
    record of this config), also the machine time left to finish its run (:func:`left_by_record`)."""
    from cdprl.config import load_config

    if cores < 1:
        raise CdprlError(f"--cores {cores}: must be >= 1")
    t_start = time.perf_counter()
    root = _repo_root()
    cfg_path = root / config if not Path(config).is_absolute() else Path(config)
    if not cfg_path.is_file():
        raise CdprlError(f"{cfg_path}: config file not found")
    cfg = load_config(str(cfg_path))
    if cfg["iql"]["experiment"].get("learner", "cdprl") != "cdprl":
        raise CdprlError(f"{config}: iql.experiment.learner is not 'cdprl': only our IQL's rate is modelled")
    load0 = os.getloadavg()[0]
    jobs = workflow_dag(root, str(cfg_path))
    m = measure(cfg, quick)
    cost = job_costs(cfg, jobs, m)
    deps = {j: job.deps for j, job in jobs.items()}
    stages: dict[str, dict[str, Any]] = {}
    for jid, job in jobs.items():
        if job.rule in NO_JOB_RULES:
            continue
        st = stages.setdefault(
            STAGE_OF_RULE.get(job.rule, "figures"), {"jobs": 0, "core_s": 0.0, "rules": {}}
        )
        st["jobs"] += 1
        st["core_s"] += cost[jid]
        st["rules"][job.rule] = st["rules"].get(job.rule, 0) + 1
    modelled = {r for r in STAGE_OF_RULE if r != "robot"}
    startup_only = sorted({j.rule for j in jobs.values()} - modelled - set(NO_JOB_RULES))
    iql, col, lab = m["iql"], m["collect"], m["lab"]
    steps = int(cfg["iql"]["epochs"]) * int(cfg["iql"]["steps_per_epoch"])
    n_train = {r: sum(j.rule == r for j in jobs.values()) for r in ("train_sim", "train_experiment")}
    iql_flop = (
        steps
        * (
            n_train["train_sim"] * iql["sim"]["gflop_per_step"]
            + n_train["train_experiment"] * iql["experiment"]["gflop_per_step"]
        )
        * 1e9
    )
    iql_bound_core_s = steps * (
        n_train["train_sim"] / iql["sim"]["gemm_cap_steps_per_s"]
        + n_train["train_experiment"] / iql["experiment"]["gemm_cap_steps_per_s"]
    )
    start = m["job_start_s"]
    collect_core_s = sum(cost[j] - start for j, x in jobs.items() if x.rule == "collect_shard")
    record_core_s = sum(cost[j] - start for j, x in jobs.items() if x.rule == "lab_record")
    bound_core_s = iql_bound_core_s + collect_core_s + record_core_s
    wall = makespan(cost, deps, cores)
    serial = sum(cost.values())
    res: dict[str, Any] = {
        "config": config,
        "cores": cores,
        "jobs": sum(j.rule not in NO_JOB_RULES for j in jobs.values()),
        "projected_wall_s": wall,
        "projected_wall_h": wall / 3600,
        "serial_core_s": serial,
        "compute_bound_s": bound_core_s / cores,
        "compute_bound_h": bound_core_s / cores / 3600,
        "projected_over_bound": wall / (bound_core_s / cores),
        "compute_bound_parts_core_s": {
            "iql_at_fp32_gemm_peak": iql_bound_core_s,
            "collect": collect_core_s,
            "lab_record": record_core_s,
        },
        "iql_tflop_total": iql_flop / 1e12,
        "stages": {k: {**v, "projected_wall_s_alone": None} for k, v in sorted(stages.items())},
        "rates": {
            "iql_sim_steps_per_s": iql["sim"]["steps_per_s"],
            "iql_experiment_steps_per_s": iql["experiment"]["steps_per_s"],
            "iql_sim_gflop_per_step": iql["sim"]["gflop_per_step"],
            "iql_experiment_gflop_per_step": iql["experiment"]["gflop_per_step"],
            "fp32_gemm_gflop_per_s_1core": iql["sim"]["gemm_gflop_per_s"],
            "iql_sim_fp32_gemm_cap_steps_per_s": iql["sim"]["gemm_cap_steps_per_s"],
            "iql_experiment_fp32_gemm_cap_steps_per_s": iql["experiment"]["gemm_cap_steps_per_s"],
            "iql_threads_per_job": iql["sim"]["threads"],
            "collect_linear_s_per_episode": col["linear"],
            "collect_circular_s_per_episode": col["circular"],
            "merge_us_per_transition": m["merge_s_per_transition"] * 1e6,
            "eval_linear_s_per_episode": m["eval"]["linear"],
            "eval_circular_s_per_episode": m["eval"]["circular"],
            "lab_rtf": lab["rtf"],
            "lab_testline_s": lab["testline_s"],
            "match_s_per_sim_s": lab["match_s_per_sim_s"],
            "generalise_check_s": m["generalise_check_s"],
            "job_start_s": start,
        },
        "startup_only_rules": startup_only,
        "scheduler": "list scheduling, longest remaining chain first, one core per job",
        "quick": quick,
        "loadavg_1min_start_end": [load0, os.getloadavg()[0]],
        "bench_wall_s": time.perf_counter() - t_start,
    }
    if record is not None:
        left, counts = left_by_record(cfg, jobs, cost, m, Path(record))
        res["record"] = {
            "path": str(record),
            "trainings": sum(training_folder(j) is not None for j in jobs.values()),
            **{f"trainings_{k}" if k != "epochs_recorded" else k: v for k, v in counts.items()},
            "projected_left_wall_s": makespan(left, deps, cores),
            "projected_left_wall_h": makespan(left, deps, cores) / 3600,
        }
    for k, st in res["stages"].items():  # the stage's jobs alone on the cores (its own dependencies only)
        ids = {
            j
            for j, x in jobs.items()
            if STAGE_OF_RULE.get(x.rule, "figures") == k and x.rule not in NO_JOB_RULES
        }
        st["projected_wall_s_alone"] = makespan(
            {j: cost[j] for j in ids}, {j: deps[j] & ids for j in ids}, cores
        )
        st["core_s_per_job"] = st["core_s"] / st["jobs"]
    return _round(res)


__all__ = [
    "Gemm",
    "Job",
    "gemm_flops",
    "iql_step_gemms",
    "job_costs",
    "left_by_record",
    "makespan",
    "measure",
    "mlp_gemms",
    "parse_dag",
    "run",
    "training_folder",
]
