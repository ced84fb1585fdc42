"""Property-based fuzzing of every reader of the project's inputs (hypothesis).

Each reader gets a small valid file from the project's own writer and random damage: truncations (at a byte
or a row boundary), duplicated / swapped / dropped rows, NaN / infinite / garbage cells, wrong units, extra
columns. The property: a one-line :class:`CdprlError`, or a correct result; never another exception, never
an incoherent result (damage that moves or loses rows gives exactly rows of the original, or an error). The
lab build over a damaged recording gives a failed report row or the undamaged episode's very numbers (a
dropped or blank Vicon frame is a real log's gap: the same episode, to 0.5 mm). Bounded: derandomised
examples, a few seconds per reader (the whole file about 20 s on 2 busy cores).
"""

from __future__ import annotations

import copy
import csv
import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.strategies import DataObject

from cdprl.errors import CdprlError

pytestmark = pytest.mark.timeout(120)


def fuzz(n: int):
    """``n`` derandomised examples, no deadline, no example database (bounded, repeatable)."""
    return settings(
        max_examples=n,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )


def outcome(call: Callable[[], Any]) -> Any:
    """The reader's result, or None for a clear error (one line); any other exception fails the test."""
    try:
        return call()
    except CdprlError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg, repr(msg)
        return None


CELLS = ("nan", "NaN", "inf", "-inf", "1e999", "", " ", "x", "0x1f", "--1", "1.5", "-3", "0", "7e-3")
STRUCTURAL = ("cut", "cut_row", "duplicate", "swap", "drop")
KINDS = (*STRUCTURAL, "cell", "extra_column", "extra_cell")


def damage(
    data: DataObject,
    text: str,
    first: int,
    sep: str,
    eol: str,
    kinds: tuple[str, ...] = KINDS,
    cells: tuple[str, ...] = CELLS,
    last: int | None = None,
    head: int | None = None,
) -> tuple[str, str]:
    """(kind, damaged text) of a line-based file whose data rows are lines ``first`` .. ``last``; an extra
    column goes on each non-blank line from ``head`` (the table's first header line; ``first`` - 1)."""
    lines = text.split(eol)
    tail = [] if lines[-1] else [lines.pop()]  # the empty string after the final line end
    last = len(lines) - 1 if last is None else last
    kind = data.draw(st.sampled_from(kinds), label="kind")
    rows = list(range(first, last + 1))
    i = data.draw(st.sampled_from(rows), label="row")
    if kind == "cut":
        return kind, text[: data.draw(st.integers(len(eol.join(lines[:first])), len(text) - 1), label="at")]
    if kind == "cut_row":
        return kind, eol.join(lines[:i]) + eol
    if kind == "duplicate":
        lines.insert(i, lines[i])
    elif kind == "swap":
        j = data.draw(st.sampled_from([r for r in rows if lines[r] != lines[i]]), label="other")
        lines[i], lines[j] = lines[j], lines[i]
    elif kind == "drop":
        del lines[i]
    elif kind == "cell":
        cellv = lines[i].split(sep)
        cellv[data.draw(st.integers(0, len(cellv) - 1), label="col")] = data.draw(st.sampled_from(cells))
        lines[i] = sep.join(cellv)
    elif kind == "extra_column":
        h = first - 1 if head is None else head
        lines = [ln + sep + "7" if k >= h and ln.strip() and k <= last else ln for k, ln in enumerate(lines)]
    elif kind == "extra_cell":
        lines[i] += sep + "7"
    return kind, eol.join(lines + tail)


def subsequence(t_got: np.ndarray, t_ref: np.ndarray) -> np.ndarray:
    """Indices of ``t_got`` in ``t_ref`` (asserting every time is one of the original's, in order)."""
    idx = np.searchsorted(t_ref, t_got)
    assert np.all(idx < t_ref.size) and np.array_equal(t_ref[idx], t_got) and np.all(np.diff(idx) > 0)
    return idx


def same(a: Any, b: Any) -> bool:
    """Equal arrays (NaN equal to NaN), or both None."""
    if a is None or b is None:
        return a is None and b is None
    return np.array_equal(a, b, equal_nan=True)


def _read(path: Path) -> str:
    return path.read_bytes().decode("utf-8")


def _write(path: Path, text: str) -> None:
    path.write_bytes(text.encode("utf-8"))


# ---- TwinCAT Scope CSV (the project's PLC convention, read_plc_scope) -----------------------------------
def _plc_log(n: int = 24):
    from cdprl.hardware.interfaces import PlcLog

    rng = np.random.default_rng(1)
    t = np.round((np.arange(n) + 1) * 0.01, 6)
    lengths = 5.0 + rng.normal(scale=1e-3, size=(n, 8))
    pos = np.cumsum(rng.normal(scale=1e-3, size=(n, 3)), axis=0)
    return PlcLog(
        t_s=t,
        cycle=np.round(t / 0.002).astype(np.int64),
        ref_len_m=lengths,
        enc_len_m=lengths + 1e-4,
        tension_n=100.0 + rng.normal(size=(n, 8)),
        ref_pos_m=pos,
        comp_cum_m=np.cumsum(rng.uniform(1e-5, 1e-4, size=(n, 3)), axis=0),
        seq_ack=np.arange(n, dtype=np.int64),
    )


PLC_FIELDS = ("cycle", "ref_len_m", "enc_len_m", "tension_n", "ref_pos_m", "comp_cum_m", "seq_ack")


@fuzz(70)
@given(data=st.data())
@pytest.mark.parametrize("units", [False, True])
def test_fuzz_scope_csv(tmp_path, data, units):
    from cdprl.hardware.replay import read_plc_scope
    from cdprl.lab.recordings import write_plc_scope

    path = tmp_path / "plc_scope.csv"
    write_plc_scope(path, _plc_log(), episode=0)
    orig = read_plc_scope(path)  # mm in the file: the undamaged file's reading is the reference
    text = _read(path)
    lines = text.split("\r\n")
    first = next(i for i, ln in enumerate(lines) if ln[:1].isdigit())
    if units:
        kind, unit = "unit", data.draw(st.sampled_from(["m", "cm", "µm", "in", "", "N", "(None)"]))
        u = next(i for i, ln in enumerate(lines) if ln.startswith("Unit\t"))
        cellv = lines[u].split("\t")
        cellv[data.draw(st.sampled_from(range(1, len(cellv), 2)))] = unit
        lines[u] = "\t".join(cellv)
        bad = "\r\n".join(lines)
    else:
        head = next(i for i, ln in enumerate(lines) if ln.startswith("SymbolComment")) - 1
        kind, bad = damage(data, text, first, "\t", "\r\n", head=head)
    _write(path, bad)
    got = outcome(lambda: read_plc_scope(path))
    event(f"{kind}: {'error' if got is None else 'read'}")
    if got is None:
        return
    assert np.all(np.isfinite(got.t_s)) and np.all(np.diff(got.t_s) > 0)
    for f in PLC_FIELDS:
        assert np.all(np.isfinite(getattr(got, f))), f
    if kind in STRUCTURAL:
        assert kind not in ("duplicate", "swap"), "rows out of time order accepted"
        idx = subsequence(got.t_s, orig.t_s)
        assert all(same(getattr(got, f), getattr(orig, f)[idx]) for f in PLC_FIELDS)
    elif kind in ("extra_column", "extra_cell"):
        assert np.array_equal(got.t_s, orig.t_s)
        assert all(same(getattr(got, f), getattr(orig, f)) for f in PLC_FIELDS)
    elif kind == "unit":  # a length channel in another length unit is read in that unit
        assert np.array_equal(got.t_s, orig.t_s)
        for f in PLC_FIELDS:
            a, b = getattr(got, f), getattr(orig, f)
            if a.ndim == 2:
                ratio = [np.unique(np.round(np.log10(a[:, j] / b[:, j]), 9)) for j in range(a.shape[1])]
                assert all(r.size == 1 and float(r[0]).is_integer() for r in ratio), (f, ratio)
    else:  # one cell: at most one value differs
        assert np.array_equal(got.t_s, orig.t_s) or got.t_s.size == orig.t_s.size
        diff = sum(int(np.sum(getattr(got, f) != getattr(orig, f))) for f in PLC_FIELDS)
        assert diff + int(np.sum(got.t_s != orig.t_s)) <= 1


# ---- Vicon Nexus CSV ------------------------------------------------------------------------------------
def _nexus(path: Path) -> None:
    from cdprl.hardware.nexus import write_nexus_csv

    rng = np.random.default_rng(2)
    pos = 1.0 + np.cumsum(rng.normal(scale=1e-3, size=(30, 3)), axis=0)
    pos[[5, 6, 20]] = np.nan  # occluded frames
    write_nexus_csv(path, {"CDPR:Platform": pos}, 100.0)


@fuzz(70)
@given(data=st.data())
@pytest.mark.parametrize("units", [False, True])
def test_fuzz_nexus_csv(tmp_path, data, units):
    from cdprl.hardware.nexus import read_nexus_trajectories

    path = tmp_path / "vicon.csv"
    _nexus(path)
    pos = read_nexus_trajectories(path).position_m  # mm in the file: the undamaged reading is the reference
    text = _read(path)
    if units:
        kind, unit = "unit", data.draw(st.sampled_from(["m", "cm", "in", "", "deg", "mm"]))
        lines = text.split("\r\n")
        cellv = lines[4].split(",")
        cellv[data.draw(st.integers(2, 4))] = unit
        lines[4] = ",".join(cellv)
        bad = "\r\n".join(lines)
    else:
        kind, bad = damage(data, text, 5, ",", "\r\n", head=2)
    _write(path, bad)
    got = outcome(lambda: read_nexus_trajectories(path))
    event(f"{kind}: {'error' if got is None else 'read'}")
    if got is None:
        return
    frames = np.arange(1, 31)
    assert got.rate_hz == 100.0 and np.all(np.diff(got.frame) > 0)
    np.testing.assert_array_equal(got.t_s, (got.frame - got.frame[0]) / 100.0)
    nan = np.isnan(got.position_m)
    assert np.all(nan.all(axis=1) == nan.any(axis=1)) and np.all(np.isfinite(got.position_m[~nan]))
    if kind in STRUCTURAL:
        assert kind not in ("duplicate", "swap"), "frames out of order accepted"
        idx = subsequence(got.frame, frames)
        np.testing.assert_array_equal(got.position_m, pos[idx])
    elif kind in ("extra_column", "extra_cell"):
        np.testing.assert_array_equal(got.position_m, pos)
    elif kind == "unit":
        assert got.frame.size == 30
        ok = ~np.isnan(pos[:, 0])
        ratio = np.unique(np.round(np.log10(got.position_m[ok] / pos[ok]), 9))
        assert all(float(r).is_integer() for r in ratio), ratio
    else:  # one cell: that row differs (a value, or occluded when emptied), or a frame number
        assert got.frame.size == 30
        rows = ~np.all((got.position_m == pos) | (nan & np.isnan(pos)), axis=1)
        assert rows.sum() + int(np.sum(got.frame != frames)) <= 1


# ---- C3D ---------------------------------------------------------------------------------------------
@fuzz(30)
@given(data=st.data())
def test_fuzz_c3d(tmp_path, data, monkeypatch):
    from cdprl.hardware import c3d
    from cdprl.hardware.c3d import read_c3d_marker, write_c3d

    monkeypatch.setattr(c3d, "READ_TIMEOUT_S", 3.0)  # a hung ezc3d child is stopped sooner

    rng = np.random.default_rng(3)
    pos = 1.0 + np.cumsum(rng.normal(scale=1e-3, size=(40, 1, 3)), axis=0)
    pos[[3, 4]] = np.nan
    path = tmp_path / "vicon.c3d"
    write_c3d(path, ["CDPR:Platform"], pos, 100.0)
    want = read_c3d_marker(path).position_m  # float32 in the file: the undamaged reading is the reference
    raw = bytearray(path.read_bytes())
    kind = data.draw(st.sampled_from(["cut", "flip", "byte"]), label="kind")
    at = data.draw(st.integers(0, len(raw) - 1), label="at")
    if kind == "cut":
        raw = raw[:at]
    elif kind == "flip":
        raw[at] ^= 1 << data.draw(st.integers(0, 7))
    else:
        raw[at] = data.draw(st.integers(0, 255))
    path.write_bytes(bytes(raw))
    got = outcome(lambda: read_c3d_marker(path))
    event(f"{kind}: {'error' if got is None else 'read'}")
    if got is None:
        return
    assert np.isfinite(got.rate_hz) and got.rate_hz > 0 and got.t_s.size == got.frame.size == 40
    np.testing.assert_allclose(got.t_s, np.arange(40) / got.rate_hz)
    nan = np.isnan(got.position_m)
    assert np.all(nan.all(axis=1) == nan.any(axis=1)) and np.all(np.isfinite(got.position_m[~nan]))
    if kind == "cut":  # only the padding after the data may go
        np.testing.assert_array_equal(got.position_m, want)


# ---- policy_loop.csv -------------------------------------------------------------------------------------
def _live_log(n: int = 12):
    from cdprl.hardware.live import CycleRecord, LiveLog

    rng = np.random.default_rng(4)
    recs = [
        CycleRecord(
            k=k,
            seq=k + 7,
            t_start_s=0.04 * k,
            late_s=0.0,
            plc_cycle=20 * (k + 1),
            plc_t_s=0.04 * (k + 1),
            t_o=1,
            t_r_s=0.015,
            t_policy_s=5e-4,
            t_write_s=0.015,
            t_c_s=0.0305,
            t_d1_ms=25.0,
            t_d2_ms=9.5,
            action_raw_m=list(rng.normal(scale=1e-4, size=3)),
            action_m=list(rng.normal(scale=1e-4, size=3)),
            held=False,
            flags="",
            observation=list(rng.normal(size=30)),
        )
        for k in range(n)
    ]
    return LiveLog(records=recs)


@fuzz(90)
@given(data=st.data())
def test_fuzz_loop_log(tmp_path, data):
    from cdprl.lab.recordings import LOOP_COLUMNS, read_loop_log, write_loop_log

    path = tmp_path / "policy_loop.csv"
    write_loop_log(path, _live_log(), [False] * 11 + [True])
    orig = read_loop_log(path)
    text = path.read_text(encoding="utf-8")
    kind, bad = damage(data, text, 2, ",", "\n", last=13)
    path.write_text(bad, encoding="utf-8")
    got = outcome(lambda: read_loop_log(path))
    event(f"{kind}: {'error' if got is None else 'read'}")
    if got is None:
        return
    assert got.status == "complete"
    assert np.array_equal(got.cols["k"], np.arange(len(got)))
    assert np.all(np.diff(got.cols["seq"]) == 1) and np.all(np.diff(got.cols["plc_cycle"]) > 0)
    assert all(np.all(np.isfinite(got.cols[c])) for c in LOOP_COLUMNS)
    if kind != "cell":  # lost, moved or added rows or columns: refused, or nothing lost at all
        assert all(np.array_equal(got.cols[c], orig.cols[c]) for c in LOOP_COLUMNS)
    else:
        assert len(got) == len(orig)
        assert sum(int(np.sum(got.cols[c] != orig.cols[c])) for c in LOOP_COLUMNS) <= 1


# ---- episodes.csv ---------------------------------------------------------------------------------------
INDEX = [("exp_path_1_r000", "exp_path_1", 0), ("exp_path_1_r001", "exp_path_1", 12), ("e2", "exp_path_2", 3)]


@fuzz(80)
@given(data=st.data())
def test_fuzz_episode_index(tmp_path, data):
    from cdprl.lab.recordings import episode_dirs, write_episode_index

    write_episode_index(tmp_path, INDEX)
    path = tmp_path / "episodes.csv"
    cells = (*CELLS, "../elsewhere", "a/b", "/abs", ".", "exp_path_1_r000")
    kind, bad = damage(data, path.read_text(), 1, ",", "\n", cells=cells)
    path.write_text(bad)
    got = outcome(lambda: episode_dirs(tmp_path, check_files=False))
    event(f"{kind}: {'error' if got is None else 'read'}")
    if got is None:
        return
    folders = [f for f, _, _ in got]
    assert len(set(folders)) == len(folders), "a folder listed twice"
    for f, traj, rep in got:
        assert isinstance(rep, int) and traj.strip() and f and Path(f).name == f and f not in (".", "..")
    if kind in ("duplicate", "swap", "drop", "cut_row", "extra_column", "extra_cell"):
        assert set(got) <= set(INDEX) and (kind in ("drop", "cut_row") or set(got) == set(INDEX))
    elif kind == "cut":  # the last row may be cut inside its repeat number (a valid, other index)
        assert got[:-1] == INDEX[: len(got) - 1] and got[-1][:2] == INDEX[len(got) - 1][:2]
    else:
        assert len(got) == len(INDEX) and sum(a != b for a, b in zip(got, INDEX, strict=True)) <= 1


# ---- the HDF5 dataset -------------------------------------------------------------------------------
def _h5_edit(data: DataObject, path: Path) -> str:
    """One damage inside the HDF5 structure (h5py): a missing, reshaped, retyped or edited array or
    attribute. Returns its kind."""
    from cdprl.dataset import ARRAY_KEYS

    kind = data.draw(st.sampled_from(["delete", "nan", "swap", "dup", "dtype", "attr"]), label="h5")
    with h5py.File(path, "r+") as f:
        names = [*ARRAY_KEYS, *(f"infos/{k}" for k in f["infos"])]
        name = data.draw(st.sampled_from(names), label="array")
        a = f[name][()]
        if kind == "attr":
            key = data.draw(st.sampled_from(sorted(f.attrs)), label="attr")
            f.attrs[key] = data.draw(st.sampled_from(["x", "{", "[1]", "3", "-1", "nan", '{"scale": 1}']))
            return kind
        del f[name]
        if kind == "delete":
            return kind
        if kind == "nan":
            a = a.astype(float)
            a.reshape(-1)[data.draw(st.integers(0, a.size - 1))] = data.draw(
                st.sampled_from([np.nan, np.inf])
            )
        elif kind == "swap":
            i = data.draw(st.integers(0, len(a) - 2))
            a[[i, i + 1]] = a[[i + 1, i]]
        elif kind == "dup":
            a = np.concatenate([a[:1], a])
        else:
            a = a.astype(data.draw(st.sampled_from(["S8", "int8", "float16", "complex64", "bool"])))
        f[name] = a
    return kind


@fuzz(60)
@given(data=st.data())
def test_fuzz_dataset(tmp_path, data):
    from cdprl.dataset import ARRAY_KEYS, read_dataset, synthetic_dataset, write_dataset

    arrays, infos, attrs = synthetic_dataset(n_episodes=2, steps=6)
    path = tmp_path / "dataset.h5"
    write_dataset(path, arrays, infos, attrs, compression=data.draw(st.sampled_from([None, "gzip"])))
    orig = read_dataset(path)
    if data.draw(st.booleans(), label="bytes"):
        raw = bytearray(path.read_bytes())
        at = data.draw(st.integers(0, len(raw) - 1), label="at")
        kind = data.draw(st.sampled_from(["cut", "flip"]), label="kind")
        if kind == "cut":
            raw = raw[:at]
        else:
            raw[at] ^= 1 << data.draw(st.integers(0, 7))
        path.write_bytes(bytes(raw))
    else:
        kind = _h5_edit(data, path)
    got = outcome(lambda: read_dataset(path))
    event(f"{kind}: {'error' if got is None else 'read'}")
    if got is None:
        return
    assert got.content_hash == orig.content_hash
    for k in ARRAY_KEYS:
        assert np.array_equal(getattr(got, k), getattr(orig, k)), k


# ---- policy sidecars ------------------------------------------------------------------------------------
VALUES = (None, "x", -1, 0, 1, 2.5, 1e308, float("nan"), [], {}, True, [1, "a"], {"a": 1})


def _paths(obj: Any, here: tuple = ()) -> list[tuple]:
    out = [here]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += _paths(v, (*here, k))
    elif isinstance(obj, list) and len(obj) <= 8:
        for i, v in enumerate(obj):
            out += _paths(v, (*here, i))
    return out


def _mutate_json(data: DataObject, meta: dict) -> tuple[str, dict]:
    meta = copy.deepcopy(meta)
    where = data.draw(st.sampled_from(_paths(meta)[1:]), label="path")
    parent = meta
    for k in where[:-1]:
        parent = parent[k]
    kind = data.draw(st.sampled_from(["set", "delete", "extra"]), label="json")
    if kind == "set":
        parent[where[-1]] = data.draw(st.sampled_from(VALUES), label="value")
    elif kind == "delete":
        del parent[where[-1]]
    elif isinstance(parent, dict):
        parent["unknown_key"] = 1
    else:
        kind = "none"
    return kind, meta


@fuzz(80)
@given(data=st.data())
def test_fuzz_policy_sidecar(tmp_path, data):
    import torch

    from cdprl.policy import SIDECAR, load_policy, save_policy

    g = torch.Generator().manual_seed(0)
    sd = {
        "net.layers.0.weight": torch.randn(4, 30, generator=g),
        "net.layers.0.bias": torch.randn(4, generator=g),
        "net.layers.1.weight": torch.randn(3, 4, generator=g),
        "net.layers.1.bias": torch.randn(3, generator=g),
        "log_std": torch.zeros(3),
    }
    out = tmp_path / "policy"
    arch = {"obs_dim": 30, "act_dim": 3, "hidden": [4], "activation": "relu", "log_std_range": [-5, 2]}
    save_policy(out, sd, torch.zeros(30), torch.ones(30), {"architecture": arch, "action_scale_m": 3e-4})
    want = load_policy(out).act(np.zeros((1, 30)))
    meta = json.loads((out / SIDECAR).read_text())
    if data.draw(st.booleans(), label="text"):
        text = (out / SIDECAR).read_text()
        kind, bad = "cut", text[: data.draw(st.integers(0, len(text) - 1))]
    else:
        kind, new = _mutate_json(data, meta)
        bad = json.dumps(new)
    (out / SIDECAR).write_text(bad)
    got = outcome(lambda: load_policy(out))
    event(f"{kind}: {'error' if got is None else 'read'}")
    if got is None:
        return
    a = got.act(np.zeros((1, 30)))
    assert a.shape == (1, 3) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1)
    if kind in ("extra", "none"):
        np.testing.assert_array_equal(a, want)


# ---- robot YAML ----------------------------------------------------------------------------------------
NUMBER = re.compile(r"(?<![\w.])-?\d+\.?\d*(?:e-?\d+)?(?![\w.])")


@fuzz(70)
@given(data=st.data())
def test_fuzz_robot_yaml(tmp_path, data):
    from cdprl.robot import load_robot

    text = Path("config/robots/ipanema2_lab.yaml").read_text()
    lines = text.split("\n")
    body = [i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    kind = data.draw(st.sampled_from(["number", "cut", "duplicate", "drop", "swap", "extra"]), label="kind")
    i = data.draw(st.sampled_from(body), label="line")
    if kind == "number":
        spans = [m.span() for m in NUMBER.finditer(lines[i])] or [(len(lines[i]), len(lines[i]))]
        a, b = data.draw(st.sampled_from(spans))
        new = data.draw(
            st.sampled_from([".nan", ".inf", "-.inf", "-1", "0", "x", "1e400", "[]", "{}", "null"])
        )
        lines[i] = lines[i][:a] + new + lines[i][b:]
    elif kind == "cut":
        lines = lines[:i]
    elif kind == "duplicate":
        lines.insert(i, lines[i])
    elif kind == "drop":
        del lines[i]
    elif kind == "swap":
        j = data.draw(st.sampled_from(body))
        lines[i], lines[j] = lines[j], lines[i]
    else:
        lines.append(data.draw(st.sampled_from(["extra: 1", "mass: 35.0", "reality: {}", "- 1"])))
    path = tmp_path / "robot.yaml"
    path.write_text("\n".join(lines))
    robot = outcome(lambda: load_robot(path))
    event(f"{kind}: {'error' if robot is None else 'read'}")
    if robot is not None:
        assert robot.n_cables == 8 and np.all(np.isfinite(robot.base_anchors)) and robot.mass > 0


# ---- the lab build over a damaged recording ----------------------------------------------------------------
@pytest.fixture(scope="module")
def short_lab(tmp_path_factory) -> tuple[dict, Path, Path]:
    """One 6 s emulated episode (one 1.5 s part, homing 1.5 s, 1 s rest either side), its dataset."""
    from cdprl.config import load_config
    from cdprl.lab.build import build_dataset
    from cdprl.lab.record import record_shard

    cfg = load_config("config/ci.yaml")
    cfg["collect"]["experiment"]["repeats"] = 1
    path = {"name": "exp_path_1", "parts": [{"to": [0.5, 0.0, 0.5], "duration_s": 1.5}], "homing_s": 1.5}
    cfg["trajectories"]["experiment"]["paths"] = [path]
    root = tmp_path_factory.mktemp("lab") / "rec"
    record_shard(cfg, root, 0, 1, progress=False)
    ds = root.parent / "ds.h5"
    build_dataset(cfg, [root], ds, root.parent / "report.csv")
    return cfg, root, ds


EPISODE_CELLS = ("nan", "inf", "-inf", "1e999", "x", "--1", " ")


@fuzz(40)
@given(data=st.data())
def test_fuzz_lab_build(short_lab, tmp_path, data):
    """Damage one file of a real recording: the episode is a failed row with a clear reason, or it builds
    to exactly the numbers of the undamaged one."""
    from cdprl.dataset import ARRAY_KEYS, read_dataset
    from cdprl.lab.build import build_dataset
    from cdprl.lab.recordings import LOOP_FILE, MOCAP_FILE, PLC_FILE

    cfg, root, ds = short_lab
    rec = tmp_path / "rec"
    if rec.exists():
        shutil.rmtree(rec)
    shutil.copytree(root, rec)
    name = data.draw(st.sampled_from([PLC_FILE, MOCAP_FILE, LOOP_FILE]), label="file")
    path = rec / "exp_path_1_r000" / name
    text = _read(path)
    if name == LOOP_FILE:  # rows 2 .. the last before the status line
        sep, eol, first, head, last = ",", "\n", 2, 1, len(text.split("\n")) - 3
    elif name == MOCAP_FILE:
        sep, eol, first, head, last = ",", "\r\n", 5, 2, None
    else:
        lines = text.split("\r\n")
        first = next(i for i, ln in enumerate(lines) if ln[:1].isdigit())
        head = next(i for i, ln in enumerate(lines) if ln.startswith("SymbolComment")) - 1
        sep, eol, last = "\t", "\r\n", None
    kinds = ("cut", "cut_row", "duplicate", "swap", "drop", "cell", "extra_column")
    kind, bad = damage(data, text, first, sep, eol, kinds, EPISODE_CELLS, last, head)
    _write(path, bad)
    report = tmp_path / "report.csv"
    try:
        build_dataset(cfg, [rec], tmp_path / "ds.h5", report)
    except CdprlError as exc:
        assert "no episode matched" in str(exc), str(exc)
    (row,) = list(csv.DictReader(report.read_text().splitlines()))
    event(f"{name} {kind}: {'failed row' if row['ok'] == '0' else 'built'}")
    if row["ok"] == "0":
        assert row["reason"] and "\n" not in row["reason"]
        assert not re.match(r"\w+(Error|Exception)\b", row["reason"]), row["reason"]  # a CdprlError's text
        return
    got, want = read_dataset(tmp_path / "ds.h5"), read_dataset(ds)
    if name == MOCAP_FILE and kind in ("drop", "cell"):
        # a dropped or occluded (blank) frame is a real Vicon log: the match may move by a fraction of a
        # ms and leading rest transitions may go, but the episode is the same one
        n = got.n
        assert 0 < n <= want.n and want.n - n <= 3, (n, want.n)
        for k in ("observations", "actions", "next_observations"):
            assert np.array_equal(getattr(got, k), getattr(want, k)[-n:]), k
        assert np.abs(got.infos["p"] - want.infos["p"][-n:]).max() < 0.5e-3
        return
    assert got.content_hash == want.content_hash, f"{kind} in {name} built other numbers"
    for k in ARRAY_KEYS:
        assert np.array_equal(getattr(got, k), getattr(want, k))
