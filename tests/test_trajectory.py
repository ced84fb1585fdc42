"""Trajectories: quintic profile, arcs, dwells, the configured sets (docs/design.md §3.6, paper §3.5/§4.1)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cdprl.config import load_config
from cdprl.errors import CdprlError
from cdprl.robot import load_robot
from cdprl.trajectory import (
    circle_trajectory,
    line_trajectory,
    path_trajectory,
    quintic,
    sample,
    trajectory_names,
    trajectory_sets,
)

ROOT = Path(__file__).resolve().parents[1]
HOME = np.array([0.0, 0.0, 2.5, 0.0, 0.0, 0.0])


def at(x: float, y: float, z: float) -> np.ndarray:
    """Pose home + (x, y, z), orientation of home."""
    return HOME + np.array([x, y, z, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def paper_sets():
    cfg = load_config(ROOT / "config" / "config.yaml")
    return cfg, trajectory_sets(cfg, load_robot("ipanema2_caspr"))


def test_quintic_boundary_values():
    s, ds, dds = quintic(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0], atol=1e-15)
    np.testing.assert_allclose(ds[[0, 2]], 0.0, atol=1e-15)
    np.testing.assert_allclose(dds[[0, 2]], 0.0, atol=1e-15)
    assert ds[1] == pytest.approx(1.875)
    assert dds[1] == pytest.approx(0.0, abs=1e-12)


def test_quintic_derivatives_match_finite_differences():
    tau = np.linspace(0.05, 0.95, 19)
    h = 1e-6
    s_p, s_m = quintic(tau + h)[0], quintic(tau - h)[0]
    np.testing.assert_allclose((s_p - s_m) / (2 * h), quintic(tau)[1], rtol=1e-7)
    d_p, d_m = quintic(tau + h)[1], quintic(tau - h)[1]
    np.testing.assert_allclose((d_p - d_m) / (2 * h), quintic(tau)[2], rtol=1e-6, atol=1e-8)


def test_line_boundary_conditions_and_peak_speed():
    end = at(0.6, -0.8, 0.0)  # D = 1.0 m
    tr = line_trajectory("l", HOME, end, 3.0, "linear", "train")
    s = sample(tr, 0.01)
    assert s.t.shape == (301,) and s.pos.shape == (301, 6)
    np.testing.assert_allclose(s.pos[0], HOME)
    np.testing.assert_allclose(s.pos[-1], end)
    for arr in (s.vel, s.acc):
        np.testing.assert_allclose(arr[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(s.pos[150], 0.5 * (HOME + end))
    speed = np.linalg.norm(s.vel[:, :3], axis=1)
    assert speed.max() == pytest.approx(1.875 * 1.0 / 3.0)
    assert int(np.argmax(speed)) == 150
    # velocity is the derivative of position (central differences)
    np.testing.assert_allclose(np.gradient(s.pos, s.t, axis=0)[1:-1], s.vel[1:-1], atol=2e-4)


def test_sample_rejects_non_multiple_dt():
    tr = line_trajectory("l", HOME, HOME + 0.1, 1.0, "linear", "train")
    with pytest.raises(CdprlError, match="not a multiple"):
        sample(tr, 0.3)


@pytest.mark.parametrize("direction, sign", [("ccw", 1.0), ("cw", -1.0)])
def test_circle_radius_plane_and_rest(direction, sign):
    tr = circle_trajectory("c", HOME, 0.8, 0.0, np.pi, direction, 3.0, "train")
    s = sample(tr, 0.002)
    r = np.linalg.norm(s.pos[:, :2] - HOME[:2], axis=1)
    np.testing.assert_allclose(r, 0.8, atol=1e-12)
    np.testing.assert_allclose(s.pos[:, 2], HOME[2])  # OXY plane at home height
    np.testing.assert_allclose(s.pos[:, 3:], 0.0)
    np.testing.assert_allclose(s.pos[0, :3], at(0.8, 0, 0)[:3])  # starts at its start point ...
    np.testing.assert_allclose(s.vel[[0, -1]], 0.0, atol=1e-12)  # ... at rest, and ends at rest
    np.testing.assert_allclose(s.acc[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(s.pos[-1, :3], at(-0.8, 0, 0)[:3], atol=1e-12)
    quarter = s.pos[len(s.t) // 2, :2] - HOME[:2]  # half-way through a half circle: 90 deg
    np.testing.assert_allclose(quarter, [0.0, sign * 0.8], atol=1e-12)
    assert np.linalg.norm(s.vel[:, :3], axis=1).max() == pytest.approx(1.875 * np.pi * 0.8 / 3.0)


def test_circle_acceleration_is_derivative_of_velocity():
    tr = circle_trajectory("c", HOME, 1.0, 0.3, np.pi, "ccw", 3.0, "train")
    s = sample(tr, 0.001)
    np.testing.assert_allclose(np.gradient(s.vel, s.t, axis=0)[2:-2], s.acc[2:-2], atol=5e-5)


def test_path_dwell_holds_still_and_homing_flag_on_last_part():
    wps = [at(0.5, 0, 1), at(0.5, 1, 1), HOME]
    tr = path_trajectory("p", HOME, wps, [4.0, 3.0, 5.0], 1.0, True, "experiment", "train")
    assert tr.duration == pytest.approx(14.0)
    kinds = [type(seg).__name__ for seg in tr.segments]
    assert kinds == ["LineSegment", "DwellSegment", "LineSegment", "DwellSegment", "LineSegment"]
    s = sample(tr, 0.002)
    for k in (1, 3):  # the two stops: constant pose, zero velocity and acceleration, 1 s long
        m = s.segment == k
        assert m.sum() == pytest.approx(1.0 / 0.002, abs=1)
        np.testing.assert_allclose(s.pos[m], np.broadcast_to(s.pos[m][0], s.pos[m].shape))
        np.testing.assert_allclose(s.vel[m], 0.0)
        np.testing.assert_allclose(s.acc[m], 0.0)
    np.testing.assert_allclose(s.pos[s.segment == 1][0], wps[0])
    assert np.array_equal(s.homing, s.segment == 4)  # only the last part homes
    assert s.homing[-1] and not s.homing[: np.argmax(s.segment == 4)].any()
    np.testing.assert_allclose(s.pos[-1], HOME)


def test_paper_sets_sizes_and_sets(paper_sets):
    _, ts = paper_sets
    by = {}
    for t in ts.values():
        by.setdefault((t.kind, t.set), []).append(t)
    assert len(by["linear", "train"]) == 16
    assert len(by["circular", "train"]) == 10
    assert len(by["linear", "val"]) >= 1 and len(by["circular", "val"]) >= 1
    assert len(by["experiment", "train"]) == 5
    assert [t.name for t in by["test", "test"]] == ["test_line"]


def test_paper_sets_relative_to_home_and_validation_differs(paper_sets):
    _, ts = paper_sets
    home = load_robot("ipanema2_caspr").home
    train_ends = {
        tuple(np.round(t.end_pose[:3] - home[:3], 6))
        for t in ts.values()
        if t.name.startswith("linear_train")
    }
    val_ends = {
        tuple(np.round(t.end_pose[:3] - home[:3], 6)) for t in ts.values() if t.name.startswith("linear_val")
    }
    assert len(train_ends) == 16 and not (train_ends & val_ends)
    for t in ts.values():
        if t.kind == "linear":
            np.testing.assert_allclose(t.start_pose, home)  # one start point: home
    radii_train = {t.meta["radius"] for t in ts.values() if t.kind == "circular" and t.set == "train"}
    radii_val = {t.meta["radius"] for t in ts.values() if t.kind == "circular" and t.set == "val"}
    assert sorted(radii_train) == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0])  # 1.0 - 0.2 k, eq. (13)
    assert not (radii_train & radii_val)
    tl = ts["test_line"]
    np.testing.assert_allclose(tl.start_pose[:3] - home[:3], [0, 0, 0])
    np.testing.assert_allclose(tl.segments[0].end[:3] - home[:3], [0.5, 1.0, 1.0])


def test_paper_sets_episode_length_and_speeds(paper_sets):
    cfg, ts = paper_sets
    for t in ts.values():
        if t.kind in ("linear", "circular"):
            c = cfg["collect"][t.kind]
            assert t.duration == pytest.approx(c["steps"] * c["dt_action"]) == pytest.approx(3.0)
            s = sample(t, c["dt_dynamics"])
            assert np.linalg.norm(s.vel[:, :3], axis=1).max() < 2.0  # realistic speeds
        if t.kind == "experiment":
            s = sample(t, cfg["collect"]["experiment"]["dt_action"])
            assert s.homing[-1] and not s.homing[0]
            np.testing.assert_allclose(t.end_pose, t.start_pose)  # homes back


def test_names_without_robot_match(paper_sets):
    cfg, ts = paper_sets
    names = trajectory_names(cfg)
    assert list(names) == list(ts)
    assert names["circular_val_00"] == ("circular", "val")
