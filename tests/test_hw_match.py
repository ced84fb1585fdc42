"""Timeline matching (paper §4.2) and ``cdprl lab match``."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdprl import cli
from cdprl.hardware.match import MatchConfig, match_timelines

pytestmark = pytest.mark.timeout(60)

TRANSLATION = np.array([0.512, -0.131, 0.880])  # between the CDPR and Vicon frames, m


def _quintic(t, t0, dur, dp):
    s = np.clip((t - t0) / dur, 0.0, 1.0)
    return (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None] * dp


def path(t: np.ndarray) -> np.ndarray:
    """Moves of 3 s every 5 s from t = 2 s (the test line (0.5, 1, 1) m first), then back and forth."""
    steps = [np.array([0.5, 1.0, 1.0]), np.array([-0.8, -0.6, -0.4]), np.array([0.3, -0.4, -0.6])]
    p = np.zeros((t.size, 3))
    for k, t0 in enumerate(np.arange(2.0, max(t[-1], 2.1), 5.0)):
        p += _quintic(t, t0, 3.0, steps[k % 3])
    return p


def logs(offset_s, duration_s=12.0, noise_m=1e-4, drift_ppm=0.0, rot=None, seed=0):
    """PLC at 500 Hz on its clock; mocap at 100 Hz on its own: t_mocap = offset + (1 + drift) t_plc."""
    rng = np.random.default_rng(seed)
    tp = np.arange(0.0, duration_s, 0.002)
    tm = np.arange(0.0, duration_s, 0.01)
    truth = path((tm - offset_s) / (1 + drift_ppm * 1e-6))
    pm = truth @ (np.eye(3) if rot is None else rot).T + TRANSLATION + rng.normal(0, noise_m, (tm.size, 3))
    return tp, path(tp), tm, pm


def test_recovers_known_offset_with_noise_and_translation():
    tp, pp, tm, pm = logs(-0.2473)
    r = match_timelines(tp, pp, tm, pm)
    assert r.ok and not r.at_edge, r.reason
    assert abs(r.offset_s - (-0.2473)) < 1e-3
    assert abs(r.offset_s - (-0.2473)) < 2e-4  # in practice well below the sample period
    assert r.cost_mm < 0.3
    np.testing.assert_allclose(r.translation_m, -TRANSLATION, atol=1e-3)
    assert abs(r.c1_s - 2.0) < 0.2


def test_offset_outside_window_is_flagged():
    tp, pp, tm, pm = logs(+0.437)
    r = match_timelines(tp, pp, tm, pm)
    assert not r.ok and r.at_edge
    assert "edge" in r.reason and "outside [-700, +300] ms" in r.reason


def test_nan_gaps_are_ignored():
    tp, pp, tm, pm = logs(-0.1181, seed=1)
    rng = np.random.default_rng(2)
    for start in rng.choice(tm.size - 20, 40, replace=False):
        pm[start : start + rng.integers(1, 15)] = np.nan  # occlusions, including in the matched second
    pm[(tm > 2.0) & (tm < 2.15)] = np.nan  # 150 ms gap at the start of the matched second
    assert np.isnan(pm[:, 0]).mean() > 0.1
    r = match_timelines(tp, pp, tm, pm)
    assert r.ok, r.reason
    assert abs(r.offset_s - (-0.1181)) < 1e-3
    assert r.valid_fraction < 1.0


def test_rotated_frames_need_the_rotation_stage():
    rot = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    tp, pp, tm, pm = logs(-0.1234, rot=rot)
    plain = match_timelines(tp, pp, tm, pm)
    assert not plain.ok or abs(plain.offset_s + 0.1234) > 1e-3  # biased or rejected
    r = match_timelines(tp, pp, tm, pm, MatchConfig(rotation=True))
    assert r.ok, r.reason
    assert abs(r.offset_s - (-0.1234)) < 1e-3
    yaw = Rotation.from_matrix(r.rotation).as_euler("xyz", degrees=True)[2]
    assert abs(yaw - (-30.0)) < 0.1  # R maps mocap to PLC: the inverse of the frame rotation


def test_drift_fit_over_a_long_log():
    tp, pp, tm, pm = logs(-0.1813, duration_s=300.0, drift_ppm=40.0, seed=3)
    r = match_timelines(tp, pp, tm, pm, MatchConfig(drift=True))
    assert r.ok, r.reason
    assert abs(r.drift_ppm - 40.0) < 2.0 and r.drift_windows > 20
    assert abs(r.offset_s - (-0.1813 + 40e-6 * r.c1_s)) < 2e-4  # the offset at c1 includes drift * c1
    t_end = 295.0  # at the end the drift (12 ms) is corrected to well below 1 ms
    truth = -0.1813 + 40e-6 * t_end
    assert abs(r.mocap_time(t_end) - t_end - truth) < 5e-4


def test_no_motion_and_mismatch_fail_with_a_reason():
    tp, pp, tm, pm = logs(-0.1)
    r = match_timelines(tp, np.zeros_like(pp), tm, pm)
    assert not r.ok and "no motion" in r.reason
    assert json.loads(json.dumps(r.to_dict(), allow_nan=False))["offset_s"] is None
    r = match_timelines(tp, pp, tm, pm[::-1].copy())
    assert not r.ok and ("exceeds" in r.reason or "edge" in r.reason)


# ------------------------------------------------------------------------------------------- CLI


def _scope_csv(path, t_s, pos_m):
    """A Scope View export typed out in the German layout (tab, ',' decimals, CRLF), not by our writer."""
    syms = [f"GVL_CDPR.aRefPos[{i}]" for i in (1, 2, 3)]
    rows = {
        "Name": [f"aRefPos[{i}]" for i in (1, 2, 3)],
        "SymbolComment": ["", "", ""],
        "Data-Type": ["REAL64"] * 3,
        "SampleTime[ms]": ["2"] * 3,
        "VariableSize": ["8"] * 3,
        "SymbolBased": ["True"] * 3,
        "IndexGroup": ["16448"] * 3,
        "IndexOffset": ["385000", "385008", "385016"],
        "SymbolName": syms,
        "NetID": ["5.80.201.232.1.1"] * 3,
        "Port": ["851"] * 3,
        "Offset": ["0"] * 3,
        "ScaleFactor": ["1"] * 3,
        "BitMask": ["0xffffffffffffffff"] * 3,
        "Unit": ["mm"] * 3,
        "Unit ScaleFactor": ["1"] * 3,
        "Unit Offset": ["0"] * 3,
    }
    out = [
        "Name\tcdpr_run",
        "File\tC:\\scope\\cdpr_run.csv",
        "Starttime of export\t132959733843760000\tMontag, 2. Mai 2022\t15:56:24.376",
        "Endtime of export\t132959733963740000\tMontag, 2. Mai 2022\t15:56:36.374",
        "",
        "",
    ]
    out += ["\t".join(c for v in vals for c in (k, v)) for k, vals in rows.items()]
    out.append("")
    for t, p in zip(t_s, pos_m * 1e3, strict=True):
        cells = [f"{t * 1e3:g}", f"{p[0]:.4f}", f"{t * 1e3:g}", f"{p[1]:.4f}", f"{t * 1e3:g}", f"{p[2]:.4f}"]
        out.append("\t".join(c.replace(".", ",") for c in cells))
    path.write_bytes(("\r\n".join(out) + "\r\n").encode())


def _nexus_csv(path, pos_m):
    out = ["Trajectories", "100", ",,CDPR:Platform,,", "Frame,Sub Frame,X,Y,Z", ",,mm,mm,mm"]
    for k, p in enumerate(pos_m * 1e3):
        xyz = ",,," if np.isnan(p).any() else f"{p[0]:.5f},{p[1]:.5f},{p[2]:.5f}"
        out.append(f"{k + 1},0,{xyz}")
    path.write_bytes(("\r\n".join(out) + "\r\n\r\n").encode())


def test_cli_match_recovers_offset(tmp_path, capsys):
    tp, pp, _tm, pm = logs(-0.2473, seed=4)
    pm[300:320] = np.nan
    _scope_csv(tmp_path / "plc.csv", tp, pp)
    _nexus_csv(tmp_path / "mocap.csv", pm)
    rc = cli.main(
        ["lab", "match", "--plc", str(tmp_path / "plc.csv"), "--mocap", str(tmp_path / "mocap.csv"), "--json"]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and abs(out["offset_s"] - (-0.2473)) < 1e-3 and out["cost_mm"] < 0.3
    assert out["marker"] == "CDPR:Platform"


def test_cli_match_failure_is_one_line_exit_1(tmp_path):
    tp, pp, _tm, pm = logs(+0.437, seed=5)
    _scope_csv(tmp_path / "plc.csv", tp, pp)
    _nexus_csv(tmp_path / "mocap.csv", pm)
    cmd = [sys.executable, "-m", "cdprl.cli", "lab", "match", "--plc", str(tmp_path / "plc.csv")]
    proc = subprocess.run(
        [*cmd, "--mocap", str(tmp_path / "mocap.csv"), "--json"], capture_output=True, text=True
    )
    assert proc.returncode == 1
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cdprl lab: error: ") and "timeline match failed" in err[0]
    assert json.loads(proc.stdout)["at_edge"] is True


def test_cli_bad_file_names_file_and_line(tmp_path, capsys):
    (tmp_path / "plc.csv").write_text("Time;Value\n0;1\n")
    _nexus_csv(tmp_path / "mocap.csv", np.zeros((10, 3)))
    rc = cli.main(
        ["lab", "match", "--plc", str(tmp_path / "plc.csv"), "--mocap", str(tmp_path / "mocap.csv")]
    )
    assert rc == 1
    assert f"{tmp_path / 'plc.csv'}:1: not a TwinCAT Scope CSV" in capsys.readouterr().err
