"""``cdprl bench stacked``: the stacked trainer (:mod:`cdprl.stacked`) against separate trainings.

At the paper's simulation preset (2 x 256 networks, batch 512, policy update every 3 steps) on a synthetic
30-value dataset, in training-steps/s summed over trainings:

* ``two_processes``: two 1-thread ``cdprl train``-style loops in two processes at once (the workflow's
  way on 2 cores), their rates summed;
* ``stacked_K``: K trainings stacked in one process on ``threads`` threads (K = 2, 4, 8);
* ``ratio_K`` = stacked_K / two_processes: the stacked trainer is kept for the CPU where it is >= 1.

Run it on an otherwise idle machine: another process on the cores lowers both, not equally.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

STEPS = 150
_SINGLE = """
import sys, time, torch
from cdprl.dataset import read_dataset
from cdprl.iql import preset
from cdprl.training import open_run, tune_malloc
tune_malloc(); torch.set_num_threads(1); torch.use_deterministic_algorithms(True)
ds = read_dataset(sys.argv[1])
run = open_run(ds, __import__("pathlib").Path(sys.argv[2]), preset("sim", seed=int(sys.argv[3])), False)
for _ in range(10):
    run.iql.update(run.sample())
t = time.perf_counter()
for _ in range(int(sys.argv[4])):
    run.iql.update(run.sample())
print(int(sys.argv[4]) / (time.perf_counter() - t))
"""


def _dataset(tmp: Path) -> Path:
    from cdprl.dataset import synthetic_dataset, write_dataset

    path = tmp / "bench.h5"
    write_dataset(path, *synthetic_dataset(n_episodes=40, steps=300, reward_transform=(0.04, 2.8)))
    return path


def _two_processes(path: Path, tmp: Path, steps: int) -> float:
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _SINGLE, str(path), str(tmp / f"p{i}"), str(i), str(steps)],
            stdout=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    return sum(float(p.communicate()[0].strip().splitlines()[-1]) for p in procs)


def _stacked(path: Path, tmp: Path, k: int, threads: int, steps: int) -> float:
    import torch

    from cdprl.dataset import read_dataset
    from cdprl.iql import preset
    from cdprl.stacked import StackedIQL, _batches
    from cdprl.training import open_run, tune_malloc

    tune_malloc()
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        ds = read_dataset(path)
        runs = [open_run(ds, tmp / f"s{k}_{i}", preset("sim", seed=i), False) for i in range(k)]
        stack = StackedIQL([r.iql for r in runs])
        for _ in range(10):
            stack.update(*_batches(runs))
        t = time.perf_counter()
        for _ in range(steps):
            stack.update(*_batches(runs))
        return k * steps / (time.perf_counter() - t)
    finally:
        torch.set_num_threads(old)


def run(threads: int = 2, steps: int = STEPS) -> dict[str, Any]:
    """Measure and return the rates and ratios (see the module docstring)."""
    import os

    with tempfile.TemporaryDirectory(prefix="cdprl-bench-stacked-") as d:
        tmp = Path(d)
        path = _dataset(tmp)
        load0 = os.getloadavg()[0]
        base = _two_processes(path, tmp, steps)
        out: dict[str, Any] = {"two_processes_steps_per_s": round(base, 1), "threads": threads}
        for k in (2, 4, 8):
            rate = _stacked(path, tmp, k, threads, max(steps // k * 2, 40))
            out[f"stacked_{k}_steps_per_s"] = round(rate, 1)
            out[f"ratio_{k}"] = round(rate / base, 3)
        out["loadavg_1min_start_end"] = [load0, os.getloadavg()[0]]
    return out


if __name__ == "__main__":
    print(json.dumps(run()))
