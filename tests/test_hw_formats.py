"""Log formats of the hardware stage: TwinCAT 3 Scope View CSV, Vicon Nexus CSV, C3D.

Hand-written files below are typed out in the real layouts (Beckhoff Scope View "Export to CSV",
cf. pytcs tests/data/tc3_scope_3_4_3145_3-*.csv; Vicon Nexus Trajectories export) — not produced by the
writers under test.
"""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
import pytest

from cdprl.errors import CdprlError
from cdprl.hardware.c3d import read_c3d, read_c3d_marker, write_c3d
from cdprl.hardware.nexus import read_nexus_csv, read_nexus_segment, read_nexus_trajectories, write_nexus_csv
from cdprl.hardware.tc3scope import (
    datetime_to_filetime,
    filetime_to_datetime,
    read_tc3_scope_csv,
    write_tc3_scope_csv,
)

pytestmark = pytest.mark.timeout(60)

FT = 132959733843760000  # 2022-05-02 13:56:24.376 UTC (15:56:24.376 CEST in the export's date column)

_ROWS = [
    ("Name", ("aRefLen[1]", "aRefLen[2]", "nCycle")),
    ("SymbolComment", ("", "", "")),
    ("Data-Type", ("REAL64", "REAL64", "UINT32")),
    ("SampleTime[ms]", ("2", "2", "4")),
    ("VariableSize", ("8", "8", "4")),
    ("SymbolBased", ("True", "True", "True")),
    ("IndexGroup", ("16448", "16448", "16448")),
    ("IndexOffset", ("385000", "385008", "385016")),
    ("SymbolName", ("GVL_CDPR.aRefLen[1]", "GVL_CDPR.aRefLen[2]", "GVL_CDPR.nCycle")),
    ("NetID", ("5.80.201.232.1.1",) * 3),
    ("Port", ("851",) * 3),
    ("Offset", ("0",) * 3),
    ("ScaleFactor", ("1",) * 3),
    ("BitMask", ("0xffffffffffffffff",) * 3),
    ("Unit", ("mm", "mm", "(None)")),
    ("Unit ScaleFactor", ("1",) * 3),
    ("Unit Offset", ("0",) * 3),
]


def scope_text(sep="\t", dec=",", eol="\r\n", eof=True, start=str(FT), rows=_ROWS, data=None) -> str:
    """A German-Windows Scope export typed out cell by cell (not by the writer under test)."""
    head = [
        f"Name{sep}cdpr_run_07",
        f"File{sep}C:\\TwinCAT\\Scope\\cdpr_run_07.csv",
        f"Starttime of export{sep}{start}{sep}Montag, 2. Mai 2022{sep}15:56:24.376",
        f"Endtime of export{sep}132959733843820000{sep}Montag, 2. Mai 2022{sep}15:56:24.382",
        "",
        "",
    ]
    chan = [sep.join(c for v in vals for c in (key, v)) for key, vals in rows]
    if data is None:
        data = [
            ["0", "5099,4933", "0", "5831,2263", "0", "1000"],
            ["2", "5099,5011", "2", "5831,2102", "4", "1002"],
            ["4", "5099,5204", "4", "5831,1875", " ", " "],
            ["6", "5099,55", "6", "5831,15", " ", " "],
        ]
    body = [sep.join(c.replace(",", dec) for c in r) for r in data]
    return eol.join([*head, *chan, "", *body, *(["EOF"] if eof else [])]) + eol


def test_filetime_known_values():
    assert filetime_to_datetime(FT) == datetime(2022, 5, 2, 13, 56, 24, 376000, tzinfo=UTC)
    assert datetime_to_filetime(datetime(2022, 5, 2, 13, 56, 24, 376000, tzinfo=UTC)) == FT
    assert filetime_to_datetime(116444736000000000) == datetime(1970, 1, 1, tzinfo=UTC)  # Unix epoch
    assert filetime_to_datetime(0) == datetime(1601, 1, 1, tzinfo=UTC)
    with pytest.raises(ValueError):
        datetime_to_filetime(datetime(2022, 5, 2))  # naive


@pytest.mark.parametrize(("sep", "dec", "eol"), [("\t", ",", "\r\n"), (";", ",", "\r\n"), ("\t", ".", "\n")])
def test_scope_handwritten_variants(tmp_path, sep, dec, eol):
    p = tmp_path / "scope.csv"
    p.write_bytes(scope_text(sep, dec, eol).encode("utf-8"))
    log = read_tc3_scope_csv(p)
    assert log.name == "cdpr_run_07"
    assert log.start_filetime == FT
    assert log.start_utc == datetime(2022, 5, 2, 13, 56, 24, 376000, tzinfo=UTC)
    assert list(log.channels) == ["GVL_CDPR.aRefLen[1]", "GVL_CDPR.aRefLen[2]", "GVL_CDPR.nCycle"]
    c1 = log.channels["GVL_CDPR.aRefLen[1]"]
    np.testing.assert_array_equal(c1.t_ms, [0, 2, 4, 6])
    np.testing.assert_array_equal(c1.values, [5099.4933, 5099.5011, 5099.5204, 5099.55])
    assert c1.name == "aRefLen[1]" and c1.unit == "mm" and c1.sample_time_ms == 2.0
    cyc = log.channels["GVL_CDPR.nCycle"]  # blank-padded shorter channel
    np.testing.assert_array_equal(cyc.t_ms, [0, 4])
    np.testing.assert_array_equal(cyc.values, [1000, 1002])
    assert cyc.unit == ""


def test_scope_shared_timeline_variant(tmp_path):
    """'Timelines: for each sample time': one time column for several value columns."""
    rows = [(k, v) for k, v in _ROWS]
    sep = "\t"
    lines = scope_text(rows=rows).split("\r\n")
    chan = []
    for key, vals in rows:
        chan.append(sep.join([key, vals[0], vals[1], key, vals[2]]))
    body = [
        "0\t5099,4933\t5831,2263\t0\t1000",
        "2\t5099,5011\t5831,2102\t4\t1002",
        "4\t5099,5204\t5831,1875\t \t ",
    ]
    text = "\r\n".join([*lines[:6], *chan, "", *body]) + "\r\n"
    p = tmp_path / "shared.csv"
    p.write_text(text, encoding="utf-8", newline="")
    log = read_tc3_scope_csv(p)
    np.testing.assert_array_equal(log.channels["GVL_CDPR.aRefLen[2]"].t_ms, [0, 2, 4])
    np.testing.assert_array_equal(
        log.channels["GVL_CDPR.aRefLen[2]"].values, [5831.2263, 5831.2102, 5831.1875]
    )
    np.testing.assert_array_equal(log.channels["GVL_CDPR.nCycle"].t_ms, [0, 4])


def _bad_rows(key: str, vals: tuple[str, ...]):
    return [(k, vals if k == key else v) for k, v in _ROWS]


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("Time;Value\r\n0;1\r\n", 1, "not a TwinCAT Scope CSV"),
        (scope_text(start="13295973384376000x"), 3, "bad FILETIME"),
        (scope_text(start="-5"), 3, "bad FILETIME"),
        (scope_text(rows=[r for r in _ROWS if r[0] != "SymbolName"]), 7, "no 'SymbolName' row"),
        (
            scope_text(rows=_bad_rows("SymbolName", ("GVL_CDPR.aRefLen[1]", " ", "GVL_CDPR.nCycle"))),
            15,
            "no SymbolName",
        ),
        (scope_text(rows=_bad_rows("Unit", ("mm", "mm"))), 21, "has 4 fields"),
        (
            scope_text(
                data=[["0", "5099,4933", "0", "1", "0", "1000"], ["2", "5099,4x11", "2", "2", "4", "1002"]]
            ),
            26,
            "non-numeric value '5099,4x11'",
        ),
        (scope_text(data=[["0", "1", "0", "1", "0", "1000"], ["2", "2", "2", "2", "4"]]), 26, "has 5 fields"),
        (
            scope_text(
                data=[
                    ["0", "1", "0", "1", "0", "7"],
                    ["2", " ", "2", "2", "4", "8"],
                    ["4", "3", "4", "3", " ", " "],
                ]
            ),
            26,
            "empty cell before the end",
        ),
        (
            scope_text(data=[["0", "1", "0", "1", "0", "7"], ["2", "2", "2", "2", "0", "8"]]),
            26,
            "not increasing",
        ),
    ],
)
def test_scope_malformed_one_line_error(tmp_path, text, line, words):
    p = tmp_path / "bad.csv"
    p.write_text(text, encoding="utf-8", newline="")
    with pytest.raises(CdprlError) as e:
        read_tc3_scope_csv(p)
    msg = str(e.value)
    assert msg.startswith(f"{p}:{line}: "), msg
    assert words in msg and "\n" not in msg


@pytest.mark.parametrize(("sep", "dec", "eol", "eof"), [("\t", ",", "\r\n", True), (";", ".", "\n", False)])
def test_scope_round_trip(tmp_path, sep, dec, eol, eof):
    rng = np.random.default_rng(3)
    t = np.arange(500) * 2.0
    chans = {
        "GVL_CDPR.aRefLen[1]": (t, 5000 + rng.normal(0, 100, t.size)),
        "GVL_CDPR.aTension[1]": (t[:200], rng.uniform(40, 1000, 200)),
        "GVL_CDPR.nCycle": (t, np.arange(t.size, dtype=np.int64) + 4_000_000_000),
        "MAIN.fTiny": (t[:3], np.array([1e-5, -2.5e-12, 0.0])),
    }
    p = tmp_path / "rt.csv"
    write_tc3_scope_csv(
        p, chans, FT, decimal=dec, sep=sep, eof=eof, line_end=eol, units={"GVL_CDPR.aRefLen[1]": "mm"}
    )
    raw = p.read_bytes().decode()
    assert raw.count("\r\n") == (raw.count("\n") if eol == "\r\n" else 0)
    assert raw.splitlines()[2].split(sep)[:3] == ["Starttime of export", str(FT), "Montag, 2. Mai 2022"]
    log = read_tc3_scope_csv(p)
    assert log.start_filetime == FT and list(log.channels) == list(chans)
    for k, (tt, v) in chans.items():
        np.testing.assert_array_equal(log.channels[k].t_ms, tt)
        np.testing.assert_array_equal(log.channels[k].values, v)  # shortest repr: exact
    assert log.channels["GVL_CDPR.aRefLen[1]"].unit == "mm"


NEXUS = (
    "Devices\r\n"
    "1000\r\n"
    ",,Force Plate 1,,\r\n"
    "Frame,Sub Frame,Fx,Fy,Fz\r\n"
    ",,N,N,N\r\n"
    "1,0,0.1,0.2,0.3\r\n"
    "\r\n"
    "Segments\r\n"
    "100\r\n"
    ",,CDPR:Platform,,,,,\r\n"
    "Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ\r\n"
    ",,deg,deg,deg,mm,mm,mm\r\n"
    "1,0,0.5,-0.25,30,512.25,-131.5,880.125\r\n"
    "2,0,,,,,,\r\n"
    "3,0,0.5,-0.25,30,513.5,-131.25,880.5\r\n"
    "\r\n"
    "Trajectories\r\n"
    "100\r\n"
    ",,CDPR:P1,,,CDPR:P2,,\r\n"
    "Frame,Sub Frame,X,Y,Z,X,Y,Z\r\n"
    ",,mm,mm,mm,mm,mm,mm\r\n"
    "1,0,512.25,-131.5,880.125,600,-100,900\r\n"
    "2,0,,,,601,-101,901\r\n"
    "3,0,513.5,-131.25,880.5,,,\r\n"
    "\r\n"
)


def test_nexus_handwritten(tmp_path):
    p = tmp_path / "take.csv"
    p.write_text(NEXUS, encoding="utf-8", newline="")
    log = read_nexus_trajectories(p, "P1")
    assert log.name == "CDPR:P1" and log.rate_hz == 100.0
    np.testing.assert_array_equal(log.frame, [1, 2, 3])
    np.testing.assert_allclose(log.t_s, [0.0, 0.01, 0.02])
    np.testing.assert_allclose(log.position_m[0], [0.51225, -0.1315, 0.880125])
    assert np.isnan(log.position_m[1]).all()  # occluded: empty fields
    cen = read_nexus_trajectories(p, "centroid").position_m
    np.testing.assert_allclose(cen[0], [(0.51225 + 0.6) / 2, (-0.1315 - 0.1) / 2, (0.880125 + 0.9) / 2])
    assert np.isnan(cen[1:]).all()
    seg = read_nexus_segment(p)
    np.testing.assert_allclose(seg.position_m[2], [0.5135, -0.13125, 0.8805])
    assert read_nexus_csv(p, "Devices").rate_hz == 1000.0
    with pytest.raises(CdprlError, match="2 entities"):
        read_nexus_trajectories(p)


@pytest.mark.parametrize(
    ("edit", "line", "words"),
    [
        (("Frame,Sub Frame,X,Y,Z,X,Y,Z", "Frame,X,Y,Z,X,Y,Z"), 20, "expected 'Frame,Sub Frame"),
        (("1,0,512.25,-131.5", "1,0,51x.25,-131.5"), 22, "non-numeric value '51x.25'"),
        (("2,0,,,,601,-101,901", "2,0,,,,601,-101"), 23, "has 7 fields"),
        (("Trajectories\r\n100", "Trajectories\r\nfast"), 18, "bad frame rate"),
        (("Trajectories", "Trajectorys"), 1, "no 'Trajectories' section"),
    ],
)
def test_nexus_malformed(tmp_path, edit, line, words):
    p = tmp_path / "bad.csv"
    p.write_text(NEXUS.replace(*edit), encoding="utf-8", newline="")
    with pytest.raises(CdprlError) as e:
        read_nexus_trajectories(p, "P1")
    assert str(e.value).startswith(f"{p}:{line}: ") and words in str(e.value), str(e.value)


def test_nexus_round_trip(tmp_path):
    rng = np.random.default_rng(5)
    m1 = rng.uniform(-2, 2, (300, 3))
    m1[10:14] = np.nan
    m2 = rng.uniform(-2, 2, (300, 3))
    seg = np.c_[rng.uniform(-90, 90, (300, 3)), m1]
    p = tmp_path / "rt.csv"
    write_nexus_csv(p, {"CDPR:M1": m1, "CDPR:M2": m2}, 100.0, first_frame=37, segments={"CDPR:Platform": seg})
    assert p.read_bytes().startswith(
        b"Segments\r\n100\r\n,,CDPR:Platform,,,,,\r\nFrame,Sub Frame,RX,RY,RZ,TX"
    )
    log = read_nexus_trajectories(p, "CDPR:M1")
    np.testing.assert_array_equal(log.frame, np.arange(37, 337))
    np.testing.assert_allclose(log.position_m, m1, atol=1e-9)  # 6 decimals of mm
    assert np.isnan(log.position_m[10:14]).all()
    np.testing.assert_allclose(read_nexus_segment(p).position_m, m1, atol=1e-9)


def test_c3d_round_trip_and_residual_mask(tmp_path):
    rng = np.random.default_rng(7)
    pos = rng.uniform(-2, 2, (50, 2, 3))
    pos[5, 0] = np.nan
    invalid = np.zeros((50, 2), bool)
    invalid[20:23, 1] = True  # residual -1 with a stale coordinate kept in the file
    p = tmp_path / "take.c3d"
    write_c3d(p, ["CDPR:P1", "CDPR:P2"], pos, 100.0, first_frame=12, invalid=invalid, stale_invalid=True)
    pts = read_c3d(p)
    assert pts.labels == ["CDPR:P1", "CDPR:P2"] and pts.rate_hz == 100.0 and pts.first_frame == 12
    ok = ~np.isnan(pos).any(axis=2) & ~invalid
    np.testing.assert_allclose(pts.positions_m[ok], pos[ok], atol=1e-6)  # float32 in the file
    assert np.isnan(pts.positions_m[~ok]).all()
    log = read_c3d_marker(p, "P2")
    assert log.frame[0] == 12 and np.isnan(log.position_m[20:23]).all()


def test_c3d_malformed(tmp_path):
    p = tmp_path / "junk.c3d"
    p.write_bytes(b"this is not a c3d file" * 10)
    with pytest.raises(CdprlError, match=r"junk\.c3d: not a readable C3D file"):
        read_c3d(p)


def test_scope_full_timestamp_time_column(tmp_path):
    """'Full Timestamp' export option: the time cells are FILETIME ticks instead of ms from the start."""
    data = [
        ["132959733843760000", "5099,4933", "132959733843760000", "1", "132959733843760000", "7"],
        ["132959733843780000", "5099,5011", "132959733843780000", "2", "132959733843800000", "8"],
    ]
    p = tmp_path / "full.csv"
    p.write_text(scope_text(data=data), encoding="utf-8", newline="")
    log = read_tc3_scope_csv(p)
    np.testing.assert_allclose(log.channels["GVL_CDPR.aRefLen[1]"].t_ms, [0.0, 2.0], atol=2e-3)
    np.testing.assert_allclose(log.channels["GVL_CDPR.nCycle"].t_ms, [0.0, 4.0], atol=2e-3)
