"""The lab robot (config/robots/ipanema2_lab.yaml): WireX geometry, 35 kg payload, its own reality gap.

Run as a script to print the measurements quoted in the YAML header (test-line end errors per controller,
the per-gap table, the experiment paths' part ends, wall times):

    .venv/bin/python tests/test_lab_robot.py
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from cdprl.config import load_config
from cdprl.hardware.plant_stepper import ExudynStepper
from cdprl.reality import GAPS, true_model
from cdprl.robot import load_robot
from cdprl.tension import closed_form, dynamic_wrench
from cdprl.trajectory import DwellSegment, LineSegment, Trajectory, sample, trajectory_sets

ROOT = Path(__file__).resolve().parents[1]
DT = 0.002  # s, PLC cycle
TEST_LINE_DX = np.array([0.5, 1.0, 1.0])  # m, test line displacement (paper §4.3)


@pytest.fixture(scope="module")
def lab():
    return load_robot("ipanema2_lab")


@pytest.fixture(scope="module")
def cfg():
    return load_config(ROOT / "config" / "config.yaml")


def move(robot, delta, duration: float, hold: float) -> Trajectory:
    """Quintic move home -> home + delta (3,) m in ``duration`` s, then hold ``hold`` s."""
    a = np.asarray(robot.home, float)
    b = a.copy()
    b[:3] += delta
    return Trajectory("move", "test", "test", (LineSegment(a, b, duration), DwellSegment(b, hold)))


def run(robot, true, traj: Trajectory, controller: str = "open_loop") -> tuple[np.ndarray, float]:
    """Position error (true - reference) (n, 3) m every PLC cycle through ExudynStepper, and the wall time."""
    st = ExudynStepper(robot, true, traj, controller=controller, dt_s=DT, seed=0)
    n = round(traj.duration / DT)
    err = np.empty((n, 3))
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        out = st.step(k * DT, np.zeros(3))
        err[k - 1] = out.pose[:3] - out.ref_pos_m
    return err, time.perf_counter() - t0


def test_lab_robot_has_the_wirex_geometry(lab):
    wx = load_robot("ipanema2_wirex")
    assert lab.name == "ipanema2_lab" and lab.n_cables == 8
    for key in ("base_anchors", "platform_anchors", "com", "home", "workspace_lower", "workspace_upper"):
        np.testing.assert_array_equal(getattr(lab, key), getattr(wx, key), err_msg=key)
    assert (lab.gravity, lab.f_min, lab.f_max) == (wx.gravity, wx.f_min, wx.f_max) == (9.81, 40.0, 1000.0)
    assert lab.cable == wx.cable and lab.winch == wx.winch


def test_payload_is_heavier_than_the_simulation_robot(lab):
    caspr, wx = load_robot("ipanema2_caspr"), load_robot("ipanema2_wirex")
    assert lab.mass == 35.0 and lab.mass > caspr.mass == wx.mass
    # inertia scaled with the mass: same radius of gyration as the 25 kg platform
    np.testing.assert_allclose(lab.inertia / lab.mass, wx.inertia / wx.mass, rtol=1e-12)


def test_reality_gap_is_its_own_and_static(lab):
    caspr = load_robot("ipanema2_caspr")
    assert lab.reality and lab.reality != caspr.reality
    tm, nominal = true_model(lab), true_model(lab, enabled=False)
    assert set(tm.enabled) == {"stiffness", "drum_radius", "anchors", "pulley", "payload", "sensor_noise"}
    assert not tm.servo_lag  # drives with velocity feed-forward: no following error at the end point
    assert tm.stiffness == pytest.approx(0.5 * lab.cable["stiffness"])
    assert tm.drum_scale.mean() == pytest.approx(0.992, abs=1e-12) and np.all(tm.drum_scale < 1.0)
    assert tm.mass == pytest.approx(1.04 * lab.mass) and tm.pulley_radius == 0.035
    # anchor offsets: drawn with 8 mm / 1.5 mm sigma, so none beyond ~4 sigma
    assert 0 < np.abs(tm.base_anchors - lab.base_anchors).max() < 4 * 0.008
    assert 0 < np.abs(tm.platform_anchors - lab.platform_anchors).max() < 4 * 0.0015
    assert nominal.enabled == () and nominal.stiffness == lab.cable["stiffness"]
    assert lab.reality["seed"] != caspr.reality["seed"]  # its own anchor / sensor-bias realisation


def test_closed_form_feasible_with_margin_on_test_line_and_experiment_paths(lab, cfg):
    trajs = trajectory_sets(cfg, lab, kinds=("experiment", "test"))
    assert set(trajs) == {"test_line"} | {p["name"] for p in cfg["trajectories"]["experiment"]["paths"]}
    lows = {}
    for name, traj in trajs.items():
        s = sample(traj, DT)
        f, ok = closed_form(lab, s.pos, dynamic_wrench(lab, s.pos, s.vel, s.acc), lab.f_min, lab.f_max)
        assert np.all(ok), name
        assert f.max() < lab.f_max - 100.0, name
        lows[name] = f.min()
    # measured: 67.2 N on the test line, 45.6 N at the top of exp_path_2 (the binding point)
    assert lows["test_line"] > lab.f_min + 20.0
    assert min(lows.values()) > lab.f_min + 4.0


def test_short_move_nominal_plant_submillimetre_gap_several_mm(lab):
    traj = move(lab, [0.15, 0.3, 0.3], 1.5, 0.5)
    nominal, gap = true_model(lab, enabled=False), true_model(lab)
    e_nom = np.linalg.norm(run(lab, nominal, traj)[0][-1])  # measured 0.69 mm (nominal cable elasticity)
    e_gap = np.linalg.norm(run(lab, gap, traj)[0][-1])  # measured 4.76 mm
    assert e_nom < 1.0e-3
    assert e_gap > 3.5e-3
    # the tension form compensates the nominal elasticity exactly on the nominal plant
    assert np.linalg.norm(run(lab, nominal, traj, "open_loop_tension")[0][-1]) < 0.05e-3


def test_test_line_end_error_in_the_papers_range(lab, cfg):
    traj = trajectory_sets(cfg, lab, kinds=("test",))["test_line"]
    assert traj.duration == pytest.approx(6.0)
    np.testing.assert_allclose(traj.end_pose[:3] - lab.home[:3], TEST_LINE_DX)
    err_ol, _ = run(lab, true_model(lab), traj)
    err_tf, _ = run(lab, true_model(lab), traj, "open_loop_tension")
    e_ol, e_tf = err_ol[-1], err_tf[-1]
    # measured: open loop (-4.0, -12.5, -8.1) mm, 15.4 mm; tension form (-4.2, -11.5, -6.0) mm, 13.6 mm
    assert 12e-3 < np.linalg.norm(e_ol) < 20e-3
    assert np.all(np.abs(e_ol) / TEST_LINE_DX < 0.015)  # representable by m dx, |m| <= 0.02 (eq. 15)
    assert 5e-3 < np.linalg.norm(e_tf) < np.linalg.norm(e_ol) - 0.5e-3  # better, but not perfect
    # static: the error at the end of the hold equals the error at the end of the move (t = 5 s)
    np.testing.assert_allclose(err_ol[round(5.0 / DT) - 1], e_ol, atol=0.2e-3)


def test_drum_radius_scale_is_the_largest_single_gap(lab):
    traj = move(lab, [0.25, 0.5, 0.5], 2.0, 0.5)
    full = np.linalg.norm(run(lab, true_model(lab), traj)[0][-1])  # measured 7.8 mm
    no_drum = np.linalg.norm(run(lab, true_model(lab, switch_off=["drum_radius"]), traj)[0][-1])
    assert no_drum < 0.5 * full


def main() -> None:  # pragma: no cover - measurement script for the YAML header
    robot = load_robot("ipanema2_lab")
    cfg = load_config(ROOT / "config" / "config.yaml")
    trajs = trajectory_sets(cfg, robot, kinds=("experiment", "test"))
    tl = trajs["test_line"]
    present = [g for g in GAPS if g in robot.reality]
    print(f"test line ({DT * 1e3:g} ms PLC cycle): end error = true - reference at t = {tl.duration} s [mm]")
    for c in ("open_loop", "open_loop_tension"):
        cases = [("all gaps", true_model(robot)), ("no gap", true_model(robot, enabled=False))]
        cases += [(f"without {g}", true_model(robot, switch_off=[g])) for g in present]
        cases += [(f"only {g}", true_model(robot, switch_off=[x for x in GAPS if x != g])) for g in present]
        for label, tm in cases:
            err, wall = run(robot, tm, tl, c)
            e = 1e3 * err[-1]
            rel = 100 * np.abs(err[-1]) / TEST_LINE_DX
            print(
                f"  {c:18s} {label:22s} e = ({e[0]:6.2f}, {e[1]:6.2f}, {e[2]:6.2f}) |e| = "
                f"{np.linalg.norm(e):5.2f}  (% of dx: {rel.round(2).tolist()})  wall {wall:.2f} s"
            )
    print("experiment paths, open loop, error at the end of each part [mm]")
    for name, traj in trajs.items():
        if name == "test_line":
            continue
        err, wall = run(robot, true_model(robot), traj)
        t_end = np.cumsum([s.duration for s in traj.segments])
        for seg, te in zip(traj.segments, t_end, strict=True):
            if isinstance(seg, LineSegment):
                e = 1e3 * err[round(te / DT) - 1]
                dx = seg.end[:3] - robot.home[:3]
                print(f"  {name} -> {dx.round(2).tolist()}{' (homing)' * seg.homing}: {e.round(2).tolist()}")
        print(f"  {name}: wall {wall:.2f} s")


if __name__ == "__main__":
    main()
