"""Flexible (ANCF) cables vs the elastic plant: same commands, same platform motion at high pretension."""

from __future__ import annotations

import copy
from functools import partial

import numpy as np
import pytest

from cdprl.ancf import FlexiblePlant
from cdprl.collect import plant_class
from cdprl.config import load_config
from cdprl.control import Controller
from cdprl.kinematics import inverse_kinematics
from cdprl.reality import true_model
from cdprl.robot import load_robot
from cdprl.rollout import Timing, rollout
from cdprl.trajectory import line_trajectory


@pytest.fixture(scope="module")
def robot():
    return load_robot("ipanema2_caspr")


def test_static_hold_at_home(robot):
    tm = true_model(robot, enabled=False)
    cmd = inverse_kinematics(robot, robot.home)
    plant = FlexiblePlant(robot, tm, 0.002, cmd, np.random.default_rng(0), n_elements=4)
    for _ in range(50):  # 0.5 s
        st = plant.advance(cmd, 0.01)
    assert np.max(np.abs(st.pose[:3] - robot.home[:3])) < 5e-4  # measured 0.09 um
    assert np.all(st.true_tensions > 300.0)  # pretension 450-590 N, cable weight ~1 N


@pytest.mark.parametrize("reality", [False, True])
def test_short_move_agrees_with_elastic_plant(robot, reality):
    """0.24 m quintic move in 1 s, 2 ms steps, 10 ms chunks, 400-600 N (docs/design.md §5: ~0.05 / 0.25 mm).

    Measured: 0.055 mm mean / 0.11 mm max (nominal plant), 0.036 / 0.10 mm with the reality gap on.
    """
    tm = true_model(robot, enabled=reality)
    home = robot.home
    traj = line_trajectory(
        "short", home, home + np.array([0.2, 0.1, 0.1, 0, 0, 0]), 1.0, "linear", "train", {}
    )
    timing = Timing(0.002, 0.01, 0.01, steps=120)
    ctrl = Controller(robot, "open_loop")
    el = rollout(robot, tm, traj, ctrl, None, timing, np.random.default_rng(0))
    fl = rollout(
        robot,
        tm,
        traj,
        ctrl,
        None,
        timing,
        np.random.default_rng(0),
        plant_cls=partial(FlexiblePlant, n_elements=4),
    )
    assert not el.terminated and not fl.terminated
    dev = np.linalg.norm(el.p - fl.p, axis=1)
    assert dev.mean() < 2e-4 and dev.max() < 1e-3
    assert np.max(np.abs(el.tensions - fl.tensions)) < 20.0  # N (cable weight, sag, dynamics)
    # same commands; the flexible plant's winch is kinematic (no drum mass / velocity loop): encoders close
    enc_dev = np.max(np.abs(el.encoders - fl.encoders))
    assert enc_dev < 2e-4, enc_dev
    print(
        f"reality={reality}: mean {dev.mean() * 1e3:.3f} mm, max {dev.max() * 1e3:.3f} mm, "
        f"enc {enc_dev * 1e3:.4f} mm"
    )


def test_plant_mode_selects_the_flexible_plant():
    cfg = load_config("config/ci.yaml")
    assert plant_class(cfg).__name__ == "ElasticPlant"
    flex = copy.deepcopy(cfg)
    flex["plant"]["mode"] = "flexible"
    factory = plant_class(flex)
    assert factory.func is FlexiblePlant and factory.keywords == {"n_elements": cfg["plant"]["ancf_elements"]}
