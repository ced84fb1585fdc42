"""The Exudyn plant behind the emulated PLC, driven over loopback ADS."""

from __future__ import annotations

import numpy as np
import pytest

from cdprl.config import load_config
from cdprl.control import Controller
from cdprl.hardware.ads_link import AdsPlcLink
from cdprl.hardware.emulated_plc import EmulatedPlc
from cdprl.hardware.plant_stepper import ExudynStepper
from cdprl.reality import true_model
from cdprl.robot import load_robot
from cdprl.rollout import Timing, rollout
from cdprl.trajectory import trajectory_sets


@pytest.fixture(scope="module")
def setup():
    cfg = load_config("config/ci.yaml")
    robot = load_robot(cfg["robot"])
    traj = next(t for t in trajectory_sets(cfg, robot).values() if t.kind == "test")
    return robot, true_model(robot), traj


@pytest.mark.timeout(120)
def test_emulated_plc_runs_the_exudyn_plant_like_the_rollout(setup):
    robot, tm, traj = setup
    n = 100  # 0.2 s of 2 ms PLC cycles
    with EmulatedPlc(ExudynStepper(robot, tm, traj), realtime=False) as plc:
        plc.run_cycles(n)
        _, poses = plc.history()
    ref = rollout(
        robot,
        tm,
        traj,
        Controller(robot, "open_loop"),
        None,
        Timing(0.002, 0.002, 0.002, steps=n),
        np.random.default_rng(0),
    )
    # same plant, same commands: the PLC path reproduces the rollout's positions (solver-call granularity)
    np.testing.assert_allclose(poses[n - 1, :3], ref.p[n], atol=1e-8)


@pytest.mark.timeout(120)
def test_compensation_written_over_ads_moves_the_plant(setup):
    robot, tm, traj = setup
    ends = []
    for comp in (np.zeros(3), np.array([2e-4, 0.0, 0.0])):
        with (
            EmulatedPlc(ExudynStepper(robot, tm, traj), realtime=False) as plc,
            AdsPlcLink(plc.net_id, plc.ip, timeout_ms=50) as link,
        ):
            plc.run_cycles(5)
            link.write_compensation(comp, seq=1)
            plc.run_cycles(60)  # the 20-segment ramp (40 ms), then 80 ms at the full offset
            s = link.read_state()
            _, poses = plc.history()
            np.testing.assert_allclose(s.comp_cum_m, comp, atol=1e-12)
            ends.append(poses[-1, :3])
    shift = ends[1] - ends[0]
    assert 1.0e-4 < shift[0] < 3.0e-4  # ~0.2 mm commanded, through the servo lag and elasticity
    assert np.all(np.abs(shift[1:]) < 0.5e-4)
