"""``cdprl bench plant``: plant speed (real-time factor) and the test line's open-loop errors.

Config: config/config.yaml (robot, reality gap on).  Episode: the test line (5 s move + 1 s hold) open loop,
10 ms command chunks (= action cycle), at the two integration steps the paper's simulation uses: 10 ms
(linear datasets, the headline keys) and 2 ms (circular datasets and the PLC cycle, keys ``*_2ms``).
RTF = simulated s per wall s (higher is faster), best of ``REPEATS`` runs after one untimed episode
(first-use costs), one process, Exudyn single-threaded, plant construction (static equilibrium, model
build) included.  ``cpu_rtf_*``: the same
with process CPU time (less sensitive to other processes on the machine; ``load_average_1min`` is
reported alongside).

* ``rtf_elastic``: :func:`cdprl.rollout.rollout`, open loop: every command known before the episode, so
  one solver call (:meth:`ElasticPlant.run_schedule`) with Python at each chunk boundary only for the
  plant's own feedback (drive integral, pulley excess: ~15 us) and the tensions recorded by Exudyn; the
  path of every episode whose compensation does not read the state (open loop, tension form, the
  behaviour policies of data collection);
* ``rtf_elastic_online``: the same episode with the state read and the controller's bookkeeping at every
  chunk (:meth:`ElasticPlant.run`, the path of a learned policy; same bits);
* ``rtf_elastic_chunked``: the same episode through :class:`cdprl.sim.CdprEnv` with zero actions
  (:meth:`ElasticPlant.advance`: one ``SolveSteps`` call per chunk, what a gymnasium agent sees);
* ``rtf_flexible``: :class:`cdprl.ancf.FlexiblePlant`, 4 ANCF elements per cable, same episode;
* ``rtf_bare_solver``: the elastic model with constant commands, one ``SolveSteps`` call, no Python in the
  loop (the ceiling for this model and these solver settings); ``rtf_bare_solver_ramp``: the same with all
  commands ramping by ``BARE_RAMP_M`` over the episode (a moving platform needs more Newton iterations
  per step);
* ``elastic_over_bare_ramp``: ``rtf_elastic / rtf_bare_solver_ramp`` (same run: the share of the solver's
  own speed an episode keeps);
* ``*_end_error_mm``: |p - p_ref| at the test line's end (after the hold), open loop / tension form;
* ``gap_table``: open-loop end error with each reality gap switched off alone (``none``: all gaps on,
  ``all``: the nominal plant).
"""

from __future__ import annotations

import os
import time
from functools import partial
from typing import Any

import numpy as np

from cdprl.ancf import FlexiblePlant
from cdprl.collect import plant_truth
from cdprl.config import load_config
from cdprl.control import Controller
from cdprl.errors import CdprlError
from cdprl.plant import ElasticPlant
from cdprl.reality import GAPS, true_model
from cdprl.robot import load_robot
from cdprl.rollout import Timing, rollout
from cdprl.sim import CdprEnv
from cdprl.trajectory import trajectory_sets

CONFIG = "config/config.yaml"
TIMINGS = {"": Timing(0.01, 0.01, 0.01), "_2ms": Timing(0.002, 0.01, 0.01)}
REPEATS = 15  # best of: the VM has slow spells of ~0.3-1 s (single episodes vary 85-166 RTF in one process)
BARE_RAMP_M = 0.01  # m of cable paid out over the episode by every winch in ``rtf_bare_solver_ramp``


CPU: dict[str, float] = {}  # best process CPU time per measurement [s] (robust to other processes)


def _best(fn: Any, repeats: int = REPEATS, key: str = "") -> tuple[float, Any]:
    best, best_cpu, out = np.inf, np.inf, None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    if key:
        CPU[key] = best_cpu
    return best, out


def _end_error_mm(ep: Any) -> float:
    return float(1e3 * np.linalg.norm(ep.p[-1] - ep.p_ref[-1]))


def _speeds(cfg: dict, robot: Any, truth: Any, traj: Any, timing: Timing, sfx: str) -> tuple[dict, Any]:
    """RTF figures at one timing (keys with suffix ``sfx``) and the open-loop episode."""
    sim_s = traj.duration
    ol = Controller(robot, "open_loop")

    def episode(**kw: Any) -> Any:
        return rollout(robot, truth, traj, ol, None, timing, np.random.default_rng(0), **kw)

    episode()  # untimed: first-use costs (lazy imports, allocations)
    w_el, ep_el = _best(episode, key="elastic" + sfx)
    w_on, ep_on = _best(partial(episode, scheduled=False), key="elastic_online" + sfx)
    if not np.array_equal(ep_on.p, ep_el.p):
        raise CdprlError("bench plant: the scheduled and the step-by-step rollout differ")

    def chunked() -> np.ndarray:
        env = CdprEnv(cfg, "linear", timing=timing)
        env.reset(seed=0, options={"trajectory": "test_line"})
        done, info = False, {}
        while not done:
            _, _, term, trunc, info = env.step(np.zeros(3))
            done = term or trunc
        return info["p"]

    w_ch, p_ch = _best(chunked, key="elastic_chunked" + sfx)
    flexible = partial(FlexiblePlant, n_elements=4)
    w_fl, ep_fl = _best(lambda: episode(plant_cls=flexible), 1, "flexible" + sfx)
    n_bare = int(round(sim_s / timing.dt_dynamics))

    def bare(ramp: float) -> tuple[float, float]:
        start = ol.commands(traj.start_pose)[0]
        p = ElasticPlant(robot, truth, timing.dt_dynamics, start, np.random.default_rng(0))
        p.start_chunk(start + ramp, sim_s)
        t0, c0 = time.perf_counter(), time.process_time()
        p.solve_steps(sim_s, n_bare)
        return time.perf_counter() - t0, time.process_time() - c0

    out = {}
    for name, ramp in (("bare_solver", 0.0), ("bare_solver_ramp", BARE_RAMP_M)):
        runs = [bare(ramp) for _ in range(REPEATS)]
        out[f"rtf_{name}{sfx}"] = sim_s / min(r[0] for r in runs)
        CPU[name + sfx] = min(r[1] for r in runs)
    out.update(
        {
            f"rtf_elastic{sfx}": sim_s / w_el,
            f"rtf_elastic_online{sfx}": sim_s / w_on,
            # the share of the solver's own speed the episode keeps (the rest: Python, construction)
            f"elastic_over_bare_ramp{sfx}": sim_s / w_el / out[f"rtf_bare_solver_ramp{sfx}"],
            f"rtf_elastic_chunked{sfx}": sim_s / w_ch,
            f"rtf_flexible{sfx}": sim_s / w_fl,
            f"us_per_step_elastic{sfx}": 1e6 * w_el / n_bare,
            f"us_per_step_flexible{sfx}": 1e6 * w_fl / n_bare,
            f"chunked_vs_run_end_diff_mm{sfx}": float(1e3 * np.linalg.norm(p_ch - ep_el.p[-1])),
            f"flexible_vs_elastic_end_diff_mm{sfx}": float(1e3 * np.linalg.norm(ep_fl.p[-1] - ep_el.p[-1])),
        }
    )
    return out, ep_el


def run() -> dict[str, Any]:
    cfg = load_config(CONFIG)
    robot = load_robot(cfg["robot"])
    truth = plant_truth(cfg, robot)
    traj = trajectory_sets(cfg, robot)["test_line"]
    res: dict[str, Any] = {"config": CONFIG}
    episodes = {}
    for sfx, timing in TIMINGS.items():
        res[f"episode{sfx}"] = (
            f"test_line {traj.duration:g} s, dt {timing.dt_dynamics} s, chunk {timing.chunk} s, open loop"
        )
        figures, episodes[sfx] = _speeds(cfg, robot, truth, traj, timing, sfx)
        res.update(figures)
    ep_el = episodes[""]  # the error figures below are at the headline timing
    ol = Controller(robot, "open_loop")

    def episode(true: Any = truth, ctrl: Controller = ol) -> Any:
        return rollout(robot, true, traj, ctrl, None, TIMINGS[""], np.random.default_rng(0))

    gap_table = {"none": _end_error_mm(ep_el)}
    for gap in GAPS:
        gap_table[gap] = _end_error_mm(episode(true_model(robot, switch_off=(gap,))))
    gap_table["all"] = _end_error_mm(episode(true_model(robot, enabled=False)))
    ep_tf = episode(ctrl=Controller(robot, "open_loop_tension"))
    res.update(
        {
            **{f"cpu_rtf_{k}": traj.duration / v for k, v in CPU.items()},
            "load_average_1min": os.getloadavg()[0],
            "openloop_test_line_end_error_mm": _end_error_mm(ep_el),
            "tensionform_test_line_end_error_mm": _end_error_mm(ep_tf),
            "gap_table": gap_table,
        }
    )
    return res
