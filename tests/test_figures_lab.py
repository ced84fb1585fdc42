"""Lab-stage figures (Fig. 10, Fig. 11, Fig. 4-6 timing): data built from small synthetic recordings with
known numbers, plotted deterministically."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from cdprl.errors import CdprlError
from cdprl.figures import build, render
from cdprl.figures.fig_timing import command_start_ms, group_of
from cdprl.hardware.interfaces import PlcLog
from cdprl.lab.recordings import LOOP_COLUMNS, write_plc_scope

AXES = "xyz"
T = np.round(np.arange(0.8, 3.0 + 1e-9, 0.01), 6)  # series: 0.2 s rest, then move and hold [s]
END = np.array([0.5, 1.0, 1.0])


def _ref(t: np.ndarray) -> np.ndarray:
    """A test line from 0 to END between t = 1 and 2.5 s (linear; at rest before and after)."""
    u = np.clip((t - 1.0) / 1.5, 0.0, 1.0)
    return u[:, None] * END


def _write_series(path: Path, t: np.ndarray, **cols: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    names = ["t_s"] + [f"{k}_{a}_m" for k in cols for a in AXES]
    data = np.hstack([t[:, None], *cols.values()])
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(names)
        w.writerows([[repr(float(v)) for v in row] for row in data])
    return path


def _scope(path: Path, t_s: np.ndarray, ref_pos: np.ndarray, comp: np.ndarray | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    n = len(t_s)
    cycle = np.round(t_s / 0.002).astype(np.int64)
    comp = np.zeros((n, 3)) if comp is None else comp
    lengths, tension = np.full((n, 8), 5.0), np.full((n, 8), 100.0)
    log = PlcLog(
        t_s, cycle, lengths, lengths, tension, ref_pos, comp_cum_m=comp, seq_ack=np.zeros(n, np.int64)
    )
    write_plc_scope(path, log, episode=0)
    return path


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _deterministic(name: str, data: Path, tmp: Path) -> None:
    a = render(name, data, tmp / f"{name}_a", dpi=40)
    b = render(name, data, tmp / f"{name}_b", dpi=40)
    assert [p.read_bytes() for p in a] == [p.read_bytes() for p in b]


# ------------------------------------------------------------------------------------------------ Fig. 10

ERR_MM = np.array([1.0, -2.0, 2.0])  # seed s of every controller: error (s + 1) * ERR_MM, |.| = 3 (s + 1)
SEEDS = {"open_loop": (0, 1), "open_loop_tension": (0,), "drl": (0, 1, 2)}


@pytest.fixture
def fig10_inputs(tmp_path) -> list[Path]:
    ref = _ref(T)
    inputs = []
    for ctrl, seeds in SEEDS.items():
        for s in seeds:
            vicon = ref + (s + 1) * ERR_MM * 1e-3
            keep = np.ones(len(T), bool)
            if ctrl == "drl" and s == 1:
                keep[50] = False  # a dropped (occluded) sample: the mean uses the common times
            p = tmp_path / "eval" / ctrl / f"seed{s}" / "series.csv"
            inputs.append(_write_series(p, T[keep], ref=ref[keep], vicon=vicon[keep]))
    ts = np.round(np.arange(1, 201) * 0.01, 6)
    u = np.clip(ts / 2.0, 0, 1)[:, None]
    rec = tmp_path / "recordings" / "shard0"
    inputs.append(_scope(rec / "exp_path_1_r000" / "plc_scope.csv", ts, u * np.array([0.5, 0.0, 1.0])))
    inputs.append(_scope(rec / "exp_path_1_r001" / "plc_scope.csv", ts, u * np.array([9.0, 9.0, 9.0])))
    inputs.append(_scope(rec / "exp_path_2_r003" / "plc_scope.csv", ts, u * np.array([0.0, 1.0, 0.5])))
    return inputs


def test_fig10_data(fig10_inputs, tmp_path):
    data = tmp_path / "f10.csv"
    build("fig10_testline", fig10_inputs, data)
    rows = _rows(data)
    a = [r for r in rows if r["panel"] == "a"]
    assert [r["series"] for r in a][:: len(a) - 1] == ["exp_path_1", "test_line"]
    assert {r["series"] for r in a} == {"exp_path_1", "exp_path_2", "test_line"}
    last_p1 = [r for r in a if r["series"] == "exp_path_1"][-1]  # r000 used, every 5th sample
    assert float(last_p1["x"]) == pytest.approx(0.5 * 0.98) and float(last_p1["t_s"]) == pytest.approx(1.96)
    assert next(r["series"] for r in rows if r["panel"] == "b") == "reference"
    for ctrl, seeds in SEEDS.items():
        c = [r for r in rows if r["panel"] == "c" and r["series"] == ctrl]
        assert c[0]["seeds"] == ";".join(map(str, seeds))
        assert len(c) == len(T) - (ctrl == "drl")  # drl: the dropped time is not common to all seeds
        k = np.mean([s + 1 for s in seeds])
        for i, ax in enumerate(AXES):
            assert float(c[-1][ax]) == pytest.approx(k * ERR_MM[i], abs=1e-6)
            lo, hi = sorted([(min(seeds) + 1) * ERR_MM[i], (max(seeds) + 1) * ERR_MM[i]])
            assert float(c[10][f"{ax}_lo"]) == pytest.approx(lo, abs=1e-6)
            assert float(c[10][f"{ax}_hi"]) == pytest.approx(hi, abs=1e-6)
        (end,) = [r for r in rows if r["panel"] == "end" and r["series"] == ctrl]
        assert float(end["norm"]) == pytest.approx(3.0 * k, abs=1e-6)  # |(s+1) ERR_MM| = 3 (s+1)
        assert float(end["y"]) == pytest.approx(-2.0 * k, abs=1e-6)
    assert [r["series"] for r in rows if r["panel"] == "end"] == list(SEEDS)
    _deterministic("fig10_testline", data, tmp_path)


def test_fig10_rejects_bad_paths(fig10_inputs, tmp_path):
    bad = tmp_path / "eval" / "drl" / "s0" / "series.csv"
    bad.parent.mkdir(parents=True)
    bad.write_text(fig10_inputs[0].read_text())
    with pytest.raises(CdprlError, match="seed<N>"):
        build("fig10_testline", [*fig10_inputs, bad], tmp_path / "x.csv")


# ------------------------------------------------------------------------------------------------ Fig. 11

OFFSETS_MM = {
    "drl": np.array([1.0, 2.0, 3.0]),
    "fk": np.array([4.0, -4.0, 0.5]),
    "fk_elastic": np.array([0.2, 0.3, 0.4]),
}


def test_fig11_data(tmp_path):
    ref = _ref(T)
    moving = np.flatnonzero(np.any(ref != ref[0], axis=1))[0]  # first sample after t = 1 s
    inputs = []
    for s in (0, 1):
        vicon = ref + (s + 1) * np.array([1.0, 2.0, -1.0]) * 1e-3  # command error: (s + 1) (1, 2, 1) mm
        cols = {"ref": ref, "vicon": vicon}
        for name, off in OFFSETS_MM.items():
            est = vicon + (s + 1) * off * 1e-3
            est[: moving - 1] += 0.1  # before the move: not counted in the RMS
            cols[name] = est
        inputs.append(_write_series(tmp_path / "eval" / "drl" / f"seed{s}" / "series.csv", T, **cols))
    ol = _write_series(tmp_path / "eval" / "open_loop" / "seed0" / "series.csv", T, ref=ref, vicon=ref)
    data = tmp_path / "f11.csv"
    build("fig11_estimation", [*inputs, ol], data)
    rows = _rows(data)
    curves = [r for r in rows if r["panel"] == "curve"]
    assert [r["series"] for r in curves][:: len(T)] == ["command", "drl", "fk", "fk_elastic", "vicon"]
    assert {r["seeds"] for r in curves} == {"0"}
    vic = [r for r in curves if r["series"] == "vicon"]
    assert float(vic[-1]["y"]) == pytest.approx(1.0 + 2e-3)
    rms = {r["series"]: r for r in rows if r["panel"] == "rms"}
    assert list(rms) == ["command", "drl", "fk", "fk_elastic"]
    assert rms["drl"]["seeds"] == "0;1"
    for name, off in {"command": np.array([1.0, 2.0, 1.0]), **OFFSETS_MM}.items():
        for i, ax in enumerate(AXES):  # mean over seeds of (s + 1) |off| = 1.5 |off|
            assert float(rms[name][ax]) == pytest.approx(1.5 * abs(off[i]), rel=1e-6)
    _deterministic("fig11_estimation", data, tmp_path)
    with pytest.raises(CdprlError, match="no DRL"):
        build("fig11_estimation", [ol], tmp_path / "x.csv")


# ------------------------------------------------------------------------------------------------ timing

N_CYC = 12


def _loop_log(path: Path, t_o: int, t_r: float, t_c: float, act_mm: np.ndarray) -> Path:
    """``policy_loop.csv``: cycle k observes PLC cycle 20 k + t_o; eq. 11 for t_d1, t_d2."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        f.write("# synthetic policy-loop log\n")
        w = csv.writer(f, lineterminator="\n")
        w.writerow(LOOP_COLUMNS)
        for k in range(len(act_mm)):
            t_d1, t_d2 = 40 - (2 * (t_o - 1) + t_r), 40 - (2 * (t_o - 1) + t_c)
            head = [k, k + 1, 20 * k + t_o, t_o, t_r, t_c, t_d1, t_d2, 0, 0, *(act_mm[k] * 1e-3)]
            w.writerow(head + [0.0] * (len(LOOP_COLUMNS) - len(head)))
        f.write(f"# end: complete; rows {len(act_mm)}\n")
    return path


def test_timing_rules():
    assert command_start_ms(np.array([2.0 + 30.0, 40.0, 40.5]), adjusted=True).tolist() == [40.0, 40.0, 80.0]
    assert command_start_ms(np.array([32.3, 34.0]), adjusted=False).tolist() == [34.0, 34.0]
    assert group_of("/r/lab/recordings_noadj/shard0/e_r000/policy_loop.csv") == "noadj"
    assert group_of("/r/lab/recordings/shard0/e_r000/policy_loop.csv") == "adjusted"


def test_timing_data(tmp_path):
    act = np.tile([0.01, -0.02, 0.0], (N_CYC, 1))
    act[5] = [0.2, 0.1, -0.3]  # the largest command: the timeline shows the cycles k = 4, 5, 6
    rec = tmp_path / "recordings" / "shard0"
    adj = [_loop_log(rec / f"p_r00{i}" / "policy_loop.csv", 1, 14.0 + i, 30.0, act) for i in range(2)]
    ts = np.round(np.arange(1, 60) * 0.01, 6)
    comp = np.cumsum(np.tile([1e-6, 0.0, 0.0], (len(ts), 1)), axis=0)  # 1 um per 10 ms on x
    scope = _scope(rec / "p_r000" / "plc_scope.csv", ts, np.zeros((len(ts), 3)), comp)
    noadj = _loop_log(
        tmp_path / "recordings_noadj" / "shard0" / "p_r000" / "policy_loop.csv", 7, 15.0, 28.0, act[:8]
    )
    data = tmp_path / "ft.csv"
    build("fig4_6_timing", [*adj, scope, noadj], data)
    rows = _rows(data)
    tl = [r for r in rows if r["panel"] == "timeline"]
    assert {r["episode"] for r in tl} == {"p_r000"}
    assert sorted({int(r["k"]) for r in tl if r["k"]}) == [4, 5, 6]
    ex = {int(r["k"]): r for r in tl if r["series"] == "exec"}
    for k, r in ex.items():  # read starts at 2 ms x (20 k + 1); arrival + t_c; next 40 ms boundary
        assert float(r["t0_ms"]) == 40.0 * (k + 1) and float(r["t1_ms"]) == 40.0 * (k + 2)
    assert [float(ex[5][a]) for a in AXES] == pytest.approx([0.2, 0.1, -0.3])
    (read5,) = [r for r in tl if r["series"] == "read" and r["k"] == "5"]
    assert float(read5["t0_ms"]) == 2.0 * 101 and float(read5["t1_ms"]) == pytest.approx(2.0 * 101 + 14.0)
    cp = [r for r in tl if r["series"] == "comp"]
    assert float(cp[0]["t0_ms"]) == 160.0 and float(cp[-1]["t0_ms"]) == 320.0  # cycle 4 start .. ramp end
    assert float(cp[0]["x"]) == pytest.approx(16e-3)  # aCompCum in mm
    stats = {(r["group"], r["series"]): r for r in rows if r["panel"] == "stats"}
    assert float(stats["adjusted", "t_r"]["x"]) == pytest.approx(14.5)
    assert int(stats["adjusted", "t_r"]["n"]) == 2 * N_CYC and int(stats["noadj", "t_r"]["n"]) == 8
    assert float(stats["noadj", "t_d2"]["x"]) == pytest.approx(40 - 12 - 28.0)
    for (g, q), st in stats.items():
        counts = [int(r["n"]) for r in rows if r["panel"] == "hist" and r["group"] == g and r["series"] == q]
        assert sum(counts) == int(st["n"])
    t_o = [r for r in rows if r["panel"] == "t_o"]
    assert {float(r["x"]) for r in t_o if r["group"] == "adjusted"} == {1.0}
    assert {float(r["x"]) for r in t_o if r["group"] == "noadj"} == {7.0}
    assert len([r for r in t_o if r["group"] == "noadj"]) == 8
    _deterministic("fig4_6_timing", data, tmp_path)
    with pytest.raises(CdprlError, match="panel \\(a\\)"):
        build("fig4_6_timing", [noadj, *adj], tmp_path / "x.csv")
