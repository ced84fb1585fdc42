"""Fault injection: every probe of the reliability review, each asserting the specific error or behaviour.

Groups: the live link's limits on the PLC's own state (2), strict inputs (3), per-episode fault isolation of
the lab build (4), files and other holes (5; 5b signals, a full disk, a read-only folder; 5c what the data
and the settings must agree on). The counts are in README "Reliability".
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from test_hw_ads import FirstOrderPlant, plant_observation

from cdprl.config import load_config
from cdprl.errors import CdprlError
from cdprl.hardware.ads_link import AdsPlcLink
from cdprl.hardware.emulated_plc import EmulatedPlc
from cdprl.hardware.live import LiveLoop, LiveSettings
from cdprl.hardware.lockstep import LockstepClock
from cdprl.hardware.safety import SafetyError, SafetyGuard
from cdprl.hardware.symbols import PlcSymbols

pytestmark = pytest.mark.timeout(120)
S = PlcSymbols()
STEP = 0.3e-3


# ---- 2. the live link's limits on the PLC's own state ------------------------------------------------
@pytest.fixture
def lockstep_plc():
    plc = EmulatedPlc(FirstOrderPlant(), realtime=False).start()
    try:
        yield plc, LockstepClock(plc)
    finally:
        plc.stop()


def _loop_cycles(plc, clock, n: int) -> LiveLoop:
    """One connection: a fresh link, guard and loop pushing +0.3 mm in x for ``n`` cycles."""
    with AdsPlcLink(plc.net_id, plc.ip, timeout_ms=1000) as link:
        loop = LiveLoop(
            link,
            lambda obs: np.array([STEP, 0.0, 0.0]),
            SafetyGuard(),
            clock=clock,
            policy_time_s=5e-4,
            observation=plant_observation(),
        )
        log = loop.run(n)
        assert not log.stopped, log.stop_reason
        clock.sleep(0.1)  # the last increment runs out
    return loop


def test_cumulative_bound_holds_on_the_plc_over_two_connections(lockstep_plc):
    plc, clock = lockstep_plc
    _loop_cycles(plc, clock, 99)
    np.testing.assert_allclose(plc.read_symbol(S.comp_cum)[0], 99 * STEP, atol=1e-9)
    second = _loop_cycles(plc, clock, 20)
    assert plc.read_symbol(S.comp_cum)[0] <= 30e-3 + 1e-9  # was 35.7 mm: the new guard started at 0
    np.testing.assert_allclose(plc.read_symbol(S.comp_cum)[0], 30e-3, atol=1e-9)
    assert second.guard.counters.cum_clipped == 19


def _raw_write(plc, comp_mm=None, seq=None) -> None:
    """Write PLC symbols with plain pyads (no host checks): what a buggy or foreign client can do."""
    import pyads

    conn = pyads.Connection(plc.net_id, 851, plc.ip)
    conn.open()
    try:
        if comp_mm is not None:
            conn.write_by_name(S.comp, list(map(float, comp_mm)), pyads.PLCTYPE_LREAL * 3)
        if seq is not None:
            conn.write_by_name(S.seq, int(seq), pyads.PLCTYPE_UDINT)
    finally:
        conn.close()


def test_emulated_plc_enforces_the_step_and_cumulative_limits_itself(lockstep_plc):
    plc, clock = lockstep_plc
    _raw_write(plc, [1000.0, -0.1, 0.0], 1)  # a 1 m increment, past every host check
    clock.sleep(0.1)
    np.testing.assert_allclose(plc.read_symbol(S.comp_cum), [STEP, -1e-4, 0.0], atol=1e-12)
    for k in range(2, 200):  # 198 more full-size increments: the PLC stops at 30 mm
        _raw_write(plc, [0.3, 0.0, 0.0], k)
        clock.sleep(0.04)
    clock.sleep(0.1)
    np.testing.assert_allclose(plc.read_symbol(S.comp_cum)[0], 30e-3, atol=1e-9)
    assert plc.clamped > 0
    _raw_write(plc, [float("nan"), 0.0, 0.0], 500)  # refused, nothing applied
    clock.sleep(0.1)
    assert plc.rejected == 1 and np.all(np.isfinite(plc.read_symbol(S.comp_cum)))
    np.testing.assert_allclose(plc.read_symbol(S.comp_cum)[0], 30e-3, atol=1e-9)


def test_a_bare_sequence_number_applies_nothing(lockstep_plc):
    plc, clock = lockstep_plc
    _raw_write(plc, [0.2, 0.0, 0.0], 1)
    clock.sleep(0.1)
    _raw_write(plc, None, 2)  # nSeq alone: used to apply the previous 0.2 mm again
    clock.sleep(0.1)
    assert plc.read_symbol(S.seq_ack)[0] == 2
    np.testing.assert_allclose(plc.read_symbol(S.comp_cum), [0.2e-3, 0.0, 0.0], atol=1e-12)
    with AdsPlcLink(plc.net_id, plc.ip, timeout_ms=1000) as link:
        n0 = plc.n_requests
        with pytest.raises(SafetyError, match=r"must be written together"):
            link.write_symbols({S.seq: 3})
        assert plc.n_requests == n0


def test_link_clips_the_increment_and_refuses_non_finite_values(lockstep_plc):
    plc, _ = lockstep_plc
    with AdsPlcLink(plc.net_id, plc.ip, timeout_ms=1000) as link:
        link.write_compensation(np.array([1.0, -1.0, 1e-4]), 1)  # 1 m: clipped before it leaves the host
        np.testing.assert_allclose(plc.read_symbol(S.comp), [STEP, -STEP, 1e-4], atol=1e-15)
        assert link.n_clipped == 1
        n0 = plc.n_requests
        for bad in ([np.nan, 0, 0], [0, np.inf, 0], [0, 0]):
            with pytest.raises(SafetyError, match=r"GVL_CDPR\.aComp: compensation must be 3 finite values"):
                link.write_symbols({S.comp: np.array(bad, float), S.seq: 2})
        with pytest.raises(SafetyError, match=r"GVL_CDPR\.nSeq: sequence number"):
            link.write_symbols({S.comp: np.zeros(3), S.seq: -1})
        assert plc.n_requests == n0


def test_allow_list_is_fixed_not_derived_from_the_symbol_map(lockstep_plc):
    plc, _ = lockstep_plc
    with pytest.raises(SafetyError, match=r"write symbol comp = 'GVL_CDPR.aRefPos' is neither"):
        AdsPlcLink(plc.net_id, plc.ip, symbols=PlcSymbols(comp="GVL_CDPR.aRefPos"))
    with pytest.raises(SafetyError, match=r"is a state symbol"):
        AdsPlcLink(
            plc.net_id,
            plc.ip,
            symbols=PlcSymbols(comp="GVL_CDPR.aRefLen"),
            write_aliases={"comp": "GVL_CDPR.aRefLen"},
        )
    link = AdsPlcLink(
        plc.net_id, plc.ip, symbols=PlcSymbols(comp="MAIN.aComp"), write_aliases={"comp": "MAIN.aComp"}
    )
    assert link.allow.names == {"MAIN.aComp", "GVL_CDPR.nSeq"}


def test_a_second_live_loop_on_the_same_plc_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("CDPRL_LOCK_DIR", str(tmp_path))
    with EmulatedPlc(FirstOrderPlant()) as plc:
        with (
            AdsPlcLink(plc.net_id, plc.ip, timeout_ms=30) as a,
            AdsPlcLink(plc.net_id, plc.ip, timeout_ms=30) as b,
        ):
            first = LiveLoop(a, lambda obs: np.full(3, 1e-5), observation=plant_observation())
            entered, release, out = threading.Event(), threading.Event(), []

            def running(n_cycles):  # the first loop's cycles, held open until the second loop has tried
                entered.set()
                release.wait(30.0)
                return "ran"

            monkeypatch.setattr(first, "_run", running)  # run() takes the real lock around it
            th = threading.Thread(target=lambda: out.append(first.run(50)))
            th.start()
            try:
                assert entered.wait(30.0), "the first live loop never started"
                with pytest.raises(SafetyError, match=r"another live loop is driving it"):
                    LiveLoop(b, lambda obs: np.full(3, 1e-5), observation=plant_observation()).run(3)
            finally:
                release.set()
            th.join()
            assert out == ["ran"]
            assert (
                not LiveLoop(b, lambda obs: np.zeros(3), observation=plant_observation()).run(2).stopped
            )  # released after the first


def test_lab_live_settings_reach_the_live_loop():
    cfg = load_config("config/ci.yaml")
    cfg["lab"]["live"].update(ams_net_id="5.1.2.3.1.1", host="10.0.0.2")
    with pytest.raises(CdprlError, match=r"lab\.live\.deadline_ms: 40 must be below the action period 40 ms"):
        LiveSettings.from_config(cfg)
    cfg["lab"]["live"]["deadline_ms"] = 30
    st = LiveSettings.from_config(cfg)
    loop = st.loop(st.link(), lambda obs: np.zeros(3), observation=plant_observation())
    assert loop.deadline_s == pytest.approx(0.030) and loop.period_s == 0.04
    assert st.link().target == "10.0.0.2 (AMS 5.1.2.3.1.1:851)"
    cfg["lab"]["live"]["host"] = ""
    with pytest.raises(CdprlError, match=r"lab\.live\.host: required"):
        LiveSettings.from_config(cfg)


# ---- 3. strict inputs ----------------------------------------------------------------------------------
LAB_ROBOT = "config/robots/ipanema2_lab.yaml"


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("mass: 35.0", "mass: 35.0\nmass: 3.5", r"line \d+: duplicate key 'mass'"),
        ("mass: 35.0", "mass: 35.0\nmas: 3.5", r": mas: unknown key \(did you mean 'mass'\?\)"),
        (
            "radius: 0.035",
            "radius: -0.035",
            r": reality\.pulley\.radius: -0\.035 is less than the minimum of 0",
        ),
        (
            "tension_sigma: 3.0",
            "tension_sigma: -3.0",
            r": reality\.sensor_noise\.tension_sigma: -3\.0 is less",
        ),
        ("mocap_sigma: 0.0001", "mocap_sigma: -0.0001", r": reality\.sensor_noise\.mocap_sigma: -0\.0001 is"),
        (
            "rel: [-0.0075,",
            "rel: [1.5,",
            r": reality\.drum_radius\.rel\[0\]: 1\.5 is greater than the maximum",
        ),
    ],
)
def test_robot_yaml_is_checked_against_its_schema(tmp_path, old, new, message):
    from cdprl.robot import RobotConfigError, load_robot

    text = open(LAB_ROBOT).read()
    assert old in text
    bad = tmp_path / "robot.yaml"
    bad.write_text(text.replace(old, new, 1))
    with pytest.raises(RobotConfigError, match=rf"^{bad}(: not valid YAML at)?.*{message}"):
        load_robot(bad)


def test_workflow_configfile_with_duplicate_keys_is_refused(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    dup = tmp_path / "dup.yaml"
    dup.write_text("seeds: [0, 1, 2]\nseeds: [0]\n")
    res = subprocess.run(
        [
            str(Path(sys.executable).parent / "snakemake"),
            "-n",
            "-q",
            "--configfile",
            "config/ci.yaml",
            str(dup),
        ],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=180,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode != 0
    assert f"cdprl: config error: {dup}: not valid YAML at line 2: duplicate key 'seeds'" in res.stderr


def test_study_registry_with_duplicate_keys_is_refused(tmp_path):
    from cdprl.study import load_registry

    reg = tmp_path / "study.yaml"
    reg.write_text("rows: []\nrows: []\n")
    with pytest.raises(
        CdprlError, match=r"study\.yaml: cannot read the study registry \(not valid YAML at line 2"
    ):
        load_registry(reg)


# ---- 4. per-episode fault isolation in the lab build ------------------------------------------------------
@pytest.fixture(scope="module")
def lab_cfg() -> dict:
    cfg = load_config("config/ci.yaml")
    cfg["collect"]["experiment"]["repeats"] = 1
    return cfg


@pytest.fixture(scope="module")
def recorded(lab_cfg, tmp_path_factory):
    """Two emulated behaviour episodes (ci: exp_path_1 and exp_path_2, one repeat each)."""
    from cdprl.lab.record import record_shard

    root = tmp_path_factory.mktemp("lab") / "rec"
    record_shard(lab_cfg, root, 0, 1, progress=False)
    return root


def _truncate(path, frac: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * frac)])


def _drop_channel(path) -> None:
    """Remove the Scope channel GVL_CDPR.aRefPos[2] (its time and value columns)."""
    lines = path.read_text().splitlines()
    hdr = next(i for i, ln in enumerate(lines) if ln.startswith("SymbolName"))
    j = lines[hdr].split("\t").index("GVL_CDPR.aRefPos[2]")
    out = []
    for ln in lines:
        cells = ln.split("\t")
        out.append("\t".join(cells[: j - 1] + cells[j + 1 :]) if len(cells) > j else ln)
    path.write_text("\n".join(out) + "\n")


def _break(kind: str, d, root) -> None:
    from cdprl.lab.recordings import LOOP_FILE, MOCAP_FILE, PLC_FILE

    if kind == "truncated scope":
        _truncate(d / PLC_FILE)
    elif kind == "missing channel":
        _drop_channel(d / PLC_FILE)
    elif kind == "missing vicon":
        (d / MOCAP_FILE).unlink()
    elif kind == "truncated loop log":
        _truncate(d / LOOP_FILE, 0.3)
    elif kind == "binary scope":
        (d / PLC_FILE).write_bytes(bytes(range(256)) * 64)
    elif kind == "binary vicon":
        (d / MOCAP_FILE).write_bytes(bytes(range(256)) * 64)
    elif kind == "unknown trajectory":
        idx = root / "episodes.csv"
        idx.write_text(idx.read_text().replace(f"{d.name},exp_path_1,", f"{d.name},exp_path_9,"))


BROKEN = {
    "truncated scope": r"plc_scope\.csv:\d+: ",
    "missing channel": r"plc_scope\.csv: .*aRefPos",
    "missing vicon": r": missing vicon\.csv",
    "truncated loop log": r"policy_loop\.csv: ",
    "binary scope": r"plc_scope\.csv: not a TwinCAT Scope CSV export \(binary data, not text\)",
    "binary vicon": r"vicon\.csv: not a Vicon Nexus CSV export \(binary data, not text\)",
    "unknown trajectory": r"trajectory 'exp_path_9' is not an experiment path of the config",
}


@pytest.mark.parametrize("kind", list(BROKEN))
def test_one_broken_episode_is_a_report_row_and_the_rest_build(lab_cfg, recorded, tmp_path, kind):
    import csv
    import re
    import shutil

    from cdprl.dataset import read_dataset
    from cdprl.lab.build import build_dataset

    bad = tmp_path / "rec"
    shutil.copytree(recorded, bad)
    first = sorted(p for p in bad.iterdir() if p.is_dir())[0]
    assert first.name.startswith("exp_path_1")
    _break(kind, first, bad)
    out, report = tmp_path / "ds.h5", tmp_path / "report.csv"
    summary = build_dataset(lab_cfg, [bad], out, report)
    assert summary["episodes"] == 2 and summary["matched"] == 1
    rows = {r["episode"]: r for r in csv.DictReader(report.read_text().splitlines())}
    assert rows[first.name]["ok"] == "0" and re.search(BROKEN[kind], rows[first.name]["reason"])
    assert "\n" not in rows[first.name]["reason"] and "Traceback" not in rows[first.name]["reason"]
    assert len(set(read_dataset(out).episode_ids)) == 1
    lab_cfg = {**lab_cfg, "lab": {**lab_cfg["lab"], "min_good_fraction": 0.75}}
    with pytest.raises(CdprlError, match=r"1 of 2 episodes good, below lab\.min_good_fraction 0\.75"):
        build_dataset(lab_cfg, [bad], tmp_path / "ds2.h5", tmp_path / "r2.csv")
    assert not (tmp_path / "ds2.h5").exists() and (tmp_path / "r2.csv").is_file()


# ---- 5. files ---------------------------------------------------------------------------------------------
def test_atomically_written_files_get_the_umask_mode(tmp_path):
    import os

    from cdprl.io import write_json_atomic, write_text_atomic

    old = os.umask(0o022)
    try:
        write_text_atomic(tmp_path / "a.txt", "x\n")
        write_json_atomic(tmp_path / "b.json", {"a": 1})
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644  # was 0600 (mkstemp)
    assert (tmp_path / "b.json").stat().st_mode & 0o777 == 0o644


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o027, 0o640)])
def test_weights_and_checkpoints_get_the_umask_mode(tmp_path, umask, mode):
    import os

    from cdprl.dataset import synthetic_dataset, write_dataset
    from cdprl.iql import preset
    from cdprl.training import train

    data = tmp_path / "d.h5"
    out = tmp_path / "run"
    old = os.umask(umask)
    try:
        write_dataset(data, *synthetic_dataset(n_episodes=2, steps=20))
        tiny = dict(epochs=1, steps_per_epoch=2, batch_size=16, hidden=(8, 8))
        train(data, out, preset("sim", **tiny), progress=False)
    finally:
        os.umask(old)
    files = {
        str(p.relative_to(tmp_path)): p.stat().st_mode & 0o777 for p in tmp_path.rglob("*") if p.is_file()
    }
    assert {"run/policy.safetensors", "run/checkpoints/epoch_0001.safetensors"} <= set(files)
    assert files == dict.fromkeys(
        files, mode
    )  # the safetensors files were 0600 (their writer's own temporary)


def test_shell_rules_quote_every_path(tmp_path):
    import shlex
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "with space" / "out"
    over = tmp_path / "over.yaml"
    over.write_text(f"outdir: '{out}'\n")
    res = subprocess.run(
        [
            str(Path(sys.executable).parent / "snakemake"),
            "-n",
            "-p",
            "--configfile",
            "config/ci.yaml",
            str(over),
        ],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=180,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    cmds = [ln for ln in res.stdout.splitlines() if " > " in ln and str(tmp_path) in ln]
    assert len(cmds) > 20
    stray = str(tmp_path / "with")
    for cmd in cmds:  # an unquoted path splits at the space into ".../with" and "space/out/..."
        tokens = shlex.split(cmd.replace("set -euo pipefail;", ""))
        assert stray not in tokens and not any(t.startswith("space/") for t in tokens), cmd


@pytest.mark.parametrize("under", [False, True], ids=["outdir a file", "outdir under a file"])
def test_an_outdir_that_is_a_file_is_one_config_line(tmp_path, under):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    file = tmp_path / "results"
    file.write_text("not a folder\n")
    outdir = file / "sub" if under else file
    over = tmp_path / "over.yaml"
    over.write_text(f"outdir: '{outdir}'\n")
    res = subprocess.run(
        [str(Path(sys.executable).parent / "snakemake"), "-n", "-q", "--configfile", "config/ci.yaml", over],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=180,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode != 0
    out = res.stdout + res.stderr
    assert "Traceback" not in out, out[-2000:]  # was NotADirectoryError from the DAG's scan of outdir
    where = f"{outdir}: {file}" if under else str(outdir)
    assert f"cdprl: config error: outdir: {where} is a file, not a folder" in res.stderr.splitlines(), out[
        -2000:
    ]


# ---- 5b. files: signals, a full disk, a read-only folder ---------------------------------------------------
def _cdprl(*args: str, **kw):
    """``python -m cdprl.cli ARGS`` as a child process (stdout, stderr piped, text)."""
    import subprocess
    import sys

    return subprocess.Popen(
        [sys.executable, "-m", "cdprl.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        stdin=subprocess.DEVNULL,
        **kw,
    )


def test_sigterm_during_merge_removes_the_temporary_file(tmp_path):
    import signal

    from cdprl.dataset import synthetic_dataset, write_dataset

    parts = [tmp_path / f"part{i}.h5" for i in range(2)]
    for i, p in enumerate(parts):  # 2 x 50 000 rows: the gzip write of the merge takes seconds
        write_dataset(p, *synthetic_dataset(n_episodes=100, steps=500, seed=i), compression=None)
    out = tmp_path / "merged.h5"
    proc = _cdprl("merge", "--out", str(out), *map(str, parts))
    deadline = time.monotonic() + 60.0
    while not list(tmp_path.glob(".merged.h5.*.tmp")):  # the merge is inside atomic_path: mid-write
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the merge never started writing"
        time.sleep(0.005)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.strip().splitlines() == ["cdprl merge: terminated (SIGTERM); its temporary files removed"]
    assert not out.exists() and not list(tmp_path.glob(".*.tmp"))


def test_a_rerun_removes_the_temporary_file_of_a_killed_writer(tmp_path):
    import os
    import signal
    import sys

    from cdprl.io import atomic_path, write_text_atomic

    out = tmp_path / "result.json"
    code = (
        "import sys, time\nfrom cdprl.io import atomic_path\n"
        f"with atomic_path({str(out)!r}) as tmp:\n"
        "    tmp.write_text('half')\n    print(tmp, flush=True)\n    time.sleep(120)\n"
    )
    proc = _cdprl_python(sys.executable, code)
    stale = proc.stdout.readline().strip()
    proc.send_signal(signal.SIGKILL)  # no handler can run: the temporary file stays
    proc.wait(timeout=30)
    assert os.path.exists(stale) and not out.exists()
    with atomic_path(tmp_path / "result.json") as live:  # a running writer's file (this process) stays
        write_text_atomic(out, "{}\n")
        assert live.exists() and not os.path.exists(stale)
        live.write_text("[]\n")
    assert out.read_text() == "[]\n" and not list(tmp_path.glob(".*.tmp"))


def _cdprl_python(python: str, code: str):
    import subprocess

    return subprocess.Popen([python, "-c", code], stdout=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)


def _h5py_disk_full(*args, **kwargs):
    """What h5py raises when the device is full (its message for errno 28, as HDF5 reports a failed write)."""
    raise OSError(
        28,
        "Unable to synchronously create dataset (file write failed: errno = 28, error message = "
        "'No space left on device', total write size = 4096)",
    )


def test_a_full_disk_during_merge_is_one_line(tmp_path, monkeypatch, capsys):
    import h5py

    from cdprl.cli import main as cli
    from cdprl.dataset import synthetic_dataset, write_dataset

    part = tmp_path / "part.h5"
    write_dataset(part, *synthetic_dataset())
    monkeypatch.setattr(h5py.Group, "create_dataset", _h5py_disk_full)
    out = tmp_path / "merged.h5"
    assert cli(["merge", "--out", str(out), str(part)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"cdprl merge: error: {out}: no space left on device (nothing written under this name)"]
    assert not out.exists() and not list(tmp_path.glob(".*.tmp"))


def test_a_full_disk_during_training_is_one_line(tmp_path, monkeypatch):
    import errno
    import os
    import pathlib

    from cdprl.dataset import synthetic_dataset, write_dataset
    from cdprl.iql import preset
    from cdprl.training import train

    data = tmp_path / "d.h5"
    write_dataset(data, *synthetic_dataset(n_episodes=2, steps=20))

    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(pathlib.Path, "write_text", full)  # the log's write, at the end of epoch 1
    cfg = preset("sim", epochs=1, steps_per_epoch=2, batch_size=16, hidden=(8, 8))
    with pytest.raises(CdprlError, match=r"log\.csv: no space left on device \(nothing written"):
        train(data, tmp_path / "run", cfg, progress=False)
    assert not list((tmp_path / "run").glob(".*.tmp"))


@pytest.fixture
def disk_full(tmp_path, monkeypatch):
    """A device under ``tmp_path`` with ``state["free"]`` bytes left (unlimited until a test sets it).
    Every Python-level write (``open`` and ``io.open``: pathlib, csv, shutil, PIL and matplotlib too) past
    it writes what still fits and raises ENOSPC, as a full disk does; C writers (HDF5) are not covered."""
    import builtins
    import errno
    import io
    import math
    import os

    real_open, root, state = io.open, str(tmp_path), {"free": math.inf}

    class Filling:
        def __init__(self, f) -> None:
            self._f = f

        def write(self, data):
            if len(data) <= state["free"]:
                state["free"] -= len(data)
                return self._f.write(data)
            self._f.write(data[: state["free"]])
            self._f.flush()
            state["free"] = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def fileno(self):  # no write around write(): shutil's sendfile and PIL's encoders fall back to it
            raise io.UnsupportedOperation("fileno")

        def __getattr__(self, name):
            return getattr(self._f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc) -> None:
            self._f.close()

    def filling_open(file, mode="r", *args, **kwargs):
        f = real_open(file, mode, *args, **kwargs)
        named = isinstance(file, str | os.PathLike) and os.path.abspath(os.fspath(file)).startswith(root)
        return Filling(f) if named and any(c in mode for c in "wax+") else f

    monkeypatch.setattr(builtins, "open", filling_open)
    monkeypatch.setattr(io, "open", filling_open)
    return state


def _files(folder) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def test_a_full_disk_while_recording_the_lab_is_one_line(lab_cfg, tmp_path, disk_full, capsys):
    import json

    from cdprl.cli import main as cli

    root = tmp_path / "rec"
    disk_full["free"] = 4096  # less than the first episode's Scope export, the first file written
    assert cli(["lab", "record", "--config", json.dumps(lab_cfg), "--out", str(root), "--no-progress"]) == 1
    scope = root / "exp_path_1_r000" / "plc_scope.csv"
    assert capsys.readouterr().err.strip().splitlines() == [
        f"cdprl lab: error: {scope}: no space left on device (nothing written under this name)"
    ]
    assert disk_full["free"] == 0 and _files(root) == []  # 4096 bytes went into the temporary file only


def test_a_full_disk_while_saving_a_figure_leaves_no_half_file(tmp_path, disk_full):
    from cdprl.plotting import new_figure, savefig

    fig = new_figure()
    fig.add_subplot().plot([0.0, 1.0], [0.0, 1.0])
    base = tmp_path / "fig"
    with pytest.raises(CdprlError) as err:  # the PNG itself does not fit
        disk_full["free"] = 1000
        savefig(fig, base)
    assert str(err.value) == f"{base}.png: no space left on device (nothing written under this name)"
    assert _files(tmp_path) == []
    disk_full["free"] = float("inf")
    png = savefig(fig, base, formats=("png",))[0].read_bytes()
    (tmp_path / "fig.png").unlink()
    disk_full["free"] = len(png) + 1000  # the PNG fits, the PDF after it does not
    with pytest.raises(CdprlError, match=r"fig\.pdf: no space left on device \(nothing written"):
        savefig(fig, base)
    assert _files(tmp_path) == ["fig.png"] and (tmp_path / "fig.png").read_bytes() == png


@pytest.mark.parametrize("fails", ["tables/results_table.csv", "figures/fig8a.png"])
def test_a_full_disk_while_writing_a_record_is_one_line(tmp_path, disk_full, capsys, fails):
    from PIL import Image

    from cdprl.cli import main as cli

    res, out = tmp_path / "results", tmp_path / "record"
    (res / "tables").mkdir(parents=True)
    (res / "figures").mkdir()
    summary, table = "# Summary\n", "controller,rmse_mm\n" + "open_loop,1.5\n" * 200  # 10 and 2819 bytes
    (res / "summary.md").write_text(summary)
    (res / "tables" / "results_table.csv").write_text(table)
    noise = np.random.default_rng(0).integers(0, 256, (300, 400, 3), dtype=np.uint8)
    Image.fromarray(noise).save(res / "figures" / "fig8a.png")  # ~360 kB: noise does not compress
    # written in this order: the table, the figure, summary.md, record.json (last: its hashes vouch for the
    # rest); 1000 bytes are left for the one that fails
    disk_full["free"] = (len(table) if "figures" in fails else 0) + 1000
    assert cli(["record", "--from", str(res), "--to", str(out)]) == 1
    assert capsys.readouterr().err.strip().splitlines() == [
        f"cdprl record: error: {out / fails}: no space left on device (nothing written under this name)"
    ]
    done = ["tables/results_table.csv"] if "figures" in fails else []
    assert _files(out) == done and not (out / "record.json").exists()


def test_a_full_disk_while_writing_the_config_reference_is_one_line(tmp_path, disk_full, capsys):
    from cdprl.cli import main as cli

    out = tmp_path / "README.md"
    disk_full["free"] = 100
    assert cli(["config-reference", "--out", str(out)]) == 1
    assert capsys.readouterr().err.strip().splitlines() == [
        f"cdprl config-reference: error: {out}: no space left on device (nothing written under this name)"
    ]
    assert _files(tmp_path) == []


def test_a_full_disk_while_taking_the_plc_lock_is_one_line(tmp_path, monkeypatch):
    import errno
    import os

    from cdprl.hardware.safety import PlcLock

    def full(fd, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    lock = PlcLock("192.168.0.10.1.1:851", tmp_path)
    with monkeypatch.context() as m, pytest.raises(CdprlError) as err:
        m.setattr(os, "write", full)  # the holder's PID, written into the lock file
        lock.acquire()
    assert str(err.value) == f"{lock.path}: no space left on device (the host lock was not taken)"
    with PlcLock(lock.target, tmp_path):  # the failed attempt released the lock
        assert lock.path.read_text() == f"{os.getpid()}\n"


@pytest.fixture
def readonly(tmp_path):
    """A folder no file can be created in: mode 0555, or, for root (which ignores the mode), /sys."""
    from pathlib import Path

    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o555)
    try:
        (d / "probe").touch()
    except PermissionError:
        yield d
    else:
        (d / "probe").unlink()
        yield Path("/sys")
    finally:
        d.chmod(0o755)


def test_a_read_only_output_folder_is_refused_before_the_compute(tmp_path, readonly, capsys):
    from cdprl.cli import main as cli
    from cdprl.dataset import synthetic_dataset, write_dataset

    data = tmp_path / "d.h5"
    write_dataset(data, *synthetic_dataset(n_episodes=2, steps=20))
    cfg = "config/ci.yaml"
    runs = {
        "train": ["train", "--dataset", str(data), "--preset", "sim", "--out", str(readonly / "pol")],
        "merge": ["merge", "--out", str(readonly / "m.h5"), str(data)],
        "collect": ["collect", "--finalise", str(data), "--out", str(readonly / "f.h5")],
        "evaluate": [
            *("evaluate", "--config", cfg, "--controller", "open_loop"),
            *("--out", str(tmp_path / "m.csv"), "--series", str(readonly / "s.npz")),
        ],
        "lab": [
            "lab",
            "evaluate",
            "--config",
            cfg,
            "--controller",
            "open_loop",
            "--out",
            str(readonly / "t"),
        ],
        "train-d3rlpy": [
            "train-d3rlpy",
            "--dataset",
            str(data),
            "--algo",
            "iql",
            "--out",
            str(readonly / "d"),
        ],
        # the commands that write tables, figures, indexes and records (their inputs need not exist: the
        # output folder is refused first)
        "figures": [
            "figures",
            "fig9_returns",
            "--data",
            str(tmp_path / "none.csv"),
            "--out",
            str(readonly / "f"),
        ],
        "figures tables": [
            *("figures", "tables", "--eval", "e.csv", "--sidecars", "p.json"),
            *("--outdir", str(readonly / "tables"), "--summary", str(tmp_path / "summary.md")),
        ],
        "study": ["study", "--registry", str(tmp_path / "none.yaml"), "--outdir", str(readonly / "t")],
        "runs": ["runs", "index", "--outdir", str(tmp_path), "--out", str(readonly / "runs.csv")],
        "record": ["record", "--from", str(tmp_path), "--to", str(readonly / "rec")],
        "config-reference": ["config-reference", "--out", str(readonly / "README.md")],
        "generalise": [
            *("generalise", "table", "--inputs", "g.csv"),
            *("--csv", str(readonly / "g.csv"), "--md", str(readonly / "g.md")),
        ],
    }
    for name, argv in runs.items():
        t0 = time.monotonic()
        assert cli(argv) == 1, name
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert line.startswith(f"cdprl {argv[0]}: error: {readonly}/"), line
        assert f"folder {readonly} is not writable" in line and "nothing was computed" in line, line
        assert time.monotonic() - t0 < 10.0, name  # refused up front, not after the rollouts or epochs
    assert not (tmp_path / "m.csv").exists() and not (tmp_path / "summary.md").exists()


# ---- 5c. other holes: what the data and the settings must agree on ---------------------------------------
def _kind_dataset(path, kind: str, seed: int = 0):
    """A small dataset recording collection kind ``kind`` and the action bound, as collect and lab write."""
    from cdprl.dataset import synthetic_dataset, write_dataset

    arrays, infos, attrs = synthetic_dataset(n_episodes=2, steps=20, seed=seed)
    infos["act_cum"] = np.zeros_like(infos["p"])
    attrs["config"] = {"kind": kind, "mdp": {"action_bound_m": attrs["action_scale_m"]}}
    write_dataset(path, arrays, infos, attrs)
    return path


def test_the_dataset_kind_must_fit_the_preset_and_the_controller(tmp_path, capsys):
    from cdprl.cli import main as cli
    from cdprl.dataset import merge_datasets

    parts = [_kind_dataset(tmp_path / f"{k}.h5", k, i) for i, k in enumerate(("linear", "circular"))]
    sim = tmp_path / "combined.h5"
    merge_datasets(parts, sim)  # the kinds are those of the merged parts
    exp = _kind_dataset(tmp_path / "exp.h5", "experiment")
    train = ["train", "--no-progress", "--set", "epochs=1", "--set", "steps_per_epoch=1"]
    d3 = [
        "train-d3rlpy",
        "--no-progress",
        "--algo",
        "td3bc",
        "--set",
        "steps=2",
        "--set",
        "steps_per_epoch=1",
    ]
    d3 += ["--set", "hidden=8,8", "--set", "batch_size=8"]
    cases = [
        (
            [*train, "--dataset", str(sim), "--preset", "experiment", "--out", str(tmp_path / "a")],
            f"cdprl train: error: {sim}: a dataset of kind circular, linear, not for preset 'experiment' "
            "(kinds experiment); use --preset sim",
        ),
        (
            [*train, "--dataset", str(exp), "--preset", "sim", "--out", str(tmp_path / "b")],
            f"cdprl train: error: {exp}: a dataset of kind experiment, not for preset 'sim' "
            "(kinds circular, linear); use --preset experiment",
        ),
        (
            [
                *("lab", "evaluate", "--config", "config/ci.yaml", "--controller", "calibrated"),
                *("--dataset", str(sim), "--out", str(tmp_path / "c")),
            ],
            f"cdprl lab: error: {sim}: controller 'calibrated' needs an experiment dataset (cdprl lab "
            "dataset), this one is of kind circular, linear",
        ),
        (  # d3rlpy trains the experiment branch (iql.experiment.learner) unless told otherwise
            [*d3, "--dataset", str(sim), "--out", str(tmp_path / "d")],
            f"cdprl train-d3rlpy: error: {sim}: a dataset of kind circular, linear, not for preset "
            "'experiment' (kinds experiment); use --preset sim",
        ),
        (
            [*d3, "--dataset", str(exp), "--preset", "sim", "--out", str(tmp_path / "e")],
            f"cdprl train-d3rlpy: error: {exp}: a dataset of kind experiment, not for preset 'sim' "
            "(kinds circular, linear); use --preset experiment",
        ),
    ]
    for argv, message in cases:
        assert cli(argv) == 1
        assert capsys.readouterr().err.strip().splitlines() == [message]
    assert not any((tmp_path / d).exists() for d in "abcde")
    for preset, data in (("experiment", exp), ("sim", sim)):  # each domain's own data trains
        prov = tmp_path / f"{preset}.prov.json"
        argv = [*d3, "--dataset", str(data), "--preset", preset, "--out", str(tmp_path / preset)]
        assert cli([*argv, "--prov", str(prov)]) == 0
        assert (tmp_path / preset / "policy.json").is_file()
        rec = json.loads(prov.read_text())
        assert (
            rec["rule"] == "train_d3rlpy" and rec["params"]["preset"] == preset and str(data) in rec["inputs"]
        )


def test_action_scale_m_is_covered_by_the_content_hash(tmp_path):
    import h5py

    from cdprl.dataset import content_hash, read_dataset, synthetic_dataset, write_dataset

    p = tmp_path / "d.h5"
    arrays, infos, attrs = synthetic_dataset(n_episodes=2, steps=20)
    digest = write_dataset(p, arrays, infos, attrs)
    assert digest == content_hash(arrays, infos, 3e-4, ()) != content_hash(arrays, infos, 6e-4, ())
    with h5py.File(p, "r+") as f:
        assert f.attrs["format_version"] == 3
        f.attrs["action_scale_m"] = 6e-4  # twice the metres per unit action: the arrays are unchanged
    with pytest.raises(
        CdprlError, match=r"content hash mismatch: the arrays, action_scale_m or kind were modified"
    ):
        read_dataset(p)
    with h5py.File(p, "r+") as f:  # a version-1 file (hash of the arrays alone) is still read
        f.attrs["format_version"] = 1
        f.attrs["content_hash"] = content_hash(arrays, infos, None)
    assert read_dataset(p).attrs["action_scale_m"] == 6e-4
    attrs["config"] = {"kind": "linear", "mdp": {"action_bound_m": 3e-4}}
    with pytest.raises(
        CdprlError, match=r"'action_scale_m' 0\.0006 m differs from the recorded config's mdp\.action_bound_m"
    ):
        write_dataset(tmp_path / "e.h5", arrays, infos, dict(attrs, action_scale_m=6e-4))


def _tiny_policy(d, act_dim: int = 3):
    """A real policy 30 -> 8 -> act_dim with zero weights."""
    import torch

    from cdprl.policy import save_policy

    sd = {
        "net.layers.0.weight": torch.zeros(8, 30),
        "net.layers.0.bias": torch.zeros(8),
        "net.layers.1.weight": torch.zeros(act_dim, 8),
        "net.layers.1.bias": torch.zeros(act_dim),
        "log_std": torch.zeros(act_dim),
    }
    meta = {"architecture": {"obs_dim": 30, "act_dim": act_dim, "hidden": [8]}, "action_scale_m": 3e-4}
    return save_policy(d, sd, torch.zeros(30), torch.ones(30), meta)


def test_sidecar_act_dim_and_hidden_are_checked(tmp_path, capsys):
    import json

    from cdprl.cli import main as cli
    from cdprl.policy import load_policy

    two = _tiny_policy(tmp_path / "two", act_dim=2)
    assert load_policy(two).act_dim == 2  # a valid file; only a controller of this robot needs 3
    argv = ["evaluate", "--config", "config/ci.yaml", "--controller", "drl", "--policy", str(two)]
    assert cli([*argv, "--out", str(tmp_path / "m.csv"), "--series", str(tmp_path / "s.npz")]) == 1
    assert capsys.readouterr().err.strip().splitlines() == [
        f"cdprl evaluate: error: {two}/policy.json: policy: architecture.act_dim = 2, the controller needs 3 "
        "(one compensation per axis x, y, z)"
    ]
    pol = _tiny_policy(tmp_path / "three")
    side = pol / "policy.json"
    meta = json.loads(side.read_text())
    for bad in ("256,256", [8, 0], [8.0], [True]):  # [] is valid: a linear policy
        meta["architecture"]["hidden"] = bad
        side.write_text(json.dumps(meta))
        with pytest.raises(CdprlError) as exc:
            load_policy(pol)
        assert str(exc.value) == (
            f"{side}: policy: architecture.hidden = {bad!r} must be a list of positive integers"
        )


def test_a_truncated_checkpoint_is_one_line(tmp_path):
    from cdprl.dataset import synthetic_dataset, write_dataset
    from cdprl.iql import preset
    from cdprl.training import train

    data = tmp_path / "d.h5"
    write_dataset(data, *synthetic_dataset(n_episodes=2, steps=20))
    out = tmp_path / "run"
    tiny = dict(steps_per_epoch=2, batch_size=16, hidden=(8, 8))
    train(data, out, preset("sim", epochs=1, **tiny), progress=False)
    ckpt = out / "checkpoint.json"
    _truncate(ckpt)
    with pytest.raises(
        CdprlError, match=r"checkpoint\.json: unreadable checkpoint \(truncated or not JSON: "
    ):
        train(data, out, preset("sim", epochs=2, **tiny), progress=False, resume=True)


def test_non_finite_behaviour_settings_are_refused(tmp_path, capsys):
    import json

    from cdprl.behaviour import ExperimentBehaviour, SimBehaviour
    from cdprl.cli import main as cli
    from cdprl.config import ConfigError, load_config

    cfg = load_config("config/ci.yaml")
    cfg["collect"]["linear"]["eta"] = float("nan")  # JSON Schema's minimum: 0 lets NaN through
    with pytest.raises(ConfigError, match=r"^config: collect\.linear\.eta: nan is not a finite number$"):
        load_config(cfg)
    argv = ["collect", "--config", json.dumps(cfg), "--kind", "linear", "--out", str(tmp_path / "s.h5")]
    t0 = time.monotonic()
    assert cli(argv) == 1
    assert capsys.readouterr().err.strip().splitlines() == [
        "cdprl collect: error: --config: collect.linear.eta: nan is not a finite number"
    ]
    assert time.monotonic() - t0 < 10.0 and not (tmp_path / "s.h5").exists()  # before the rollouts
    nan = float("nan")
    for make, message in (
        (lambda: SimBehaviour((0.0, 1e-4), eta=nan), r"collect: eta = nan must be a finite number >= 0"),
        (lambda: SimBehaviour((0.0, nan)), r"collect: m_range \[0\.0, nan\] must be finite with low <= high"),
        (lambda: SimBehaviour((1e-4, 0.0)), r"m_range \[0\.0001, 0\.0\] must be finite with low <= high"),
        (lambda: ExperimentBehaviour((0.0, 1.0), eta_frac=-0.1), r"eta_frac = -0\.1 must be a finite"),
        (lambda: SimBehaviour((0.0, 1e-4), walk_frac=float("inf")), r"walk_frac = inf must be a finite"),
    ):
        with pytest.raises(CdprlError, match=message):
            make()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            dict(log_std_min=3.0, log_std_max=2.0),
            r"IQLConfig\.log_std_min = 3\.0: must not exceed log_std_max = 2\.0",
        ),
        (dict(log_std_max=float("nan")), r"IQLConfig\.log_std_max = nan: must be finite"),
        (dict(eval_batch_size=0), r"IQLConfig\.eval_batch_size = 0: must be >= 1"),
    ],
    ids=["log_std order", "log_std nan", "eval_batch_size 0"],
)
def test_iql_settings_are_refused(overrides, message):
    from cdprl.iql import preset

    with pytest.raises(CdprlError, match=rf"^{message}$"):
        preset("sim", **overrides)


def test_explicit_reward_settings_under_a_total_transform_are_refused(tmp_path, capsys):
    from cdprl.cli import main as cli
    from cdprl.commands.train import check_reward_settings

    data = _kind_dataset(tmp_path / "exp.h5", "experiment")
    argv = ["train", "--dataset", str(data), "--preset", "experiment", "--out", str(tmp_path / "p")]
    assert cli([*argv, "--set", "reward_scale=1", "--set", "reward_shift=0"]) == 1
    assert capsys.readouterr().err.strip().splitlines() == [
        "cdprl train: error: --set reward_scale=1.0: preset 'experiment' sets the total reward_transform "
        "(0.04, 2.8), which decides the training rewards; set reward_transform=SCALE,SHIFT instead "
        "(or reward_transform=none to use reward_scale/reward_shift on the stored rewards)"
    ]
    assert not (tmp_path / "p").exists()
    with pytest.raises(CdprlError, match=r"--set reward_shift=0\.0: --set reward_transform sets the total"):
        check_reward_settings("sim", {"reward_transform": (1.0, 0.0), "reward_shift": 0.0})
    check_reward_settings("experiment", {"reward_transform": None, "reward_scale": 2.0})  # no total: used
    check_reward_settings("sim", {"reward_scale": 2.0, "reward_shift": 0.5})


def test_the_collection_kind_is_covered_by_the_content_hash(tmp_path):
    """A dataset whose recorded kind is edited (a simulation dataset passed off as the experiment's) no
    longer reads; one written before the hash covered the kind (version 2) still reads, and a training
    recorded on it names the same data (Dataset.identity_hashes)."""
    import h5py

    from cdprl.dataset import content_hash, read_dataset, synthetic_dataset, write_dataset

    p = tmp_path / "d.h5"
    arrays, infos, attrs = synthetic_dataset(n_episodes=2, steps=20)
    attrs["config"] = {"kind": "linear", "mdp": {"action_bound_m": 3e-4}}
    digest = write_dataset(p, arrays, infos, attrs)
    assert digest == content_hash(arrays, infos, 3e-4, ["linear"]) != content_hash(arrays, infos, 3e-4)
    with h5py.File(p, "r+") as f:
        cfg = json.loads(f.attrs["config"])
        f.attrs["config"] = json.dumps({**cfg, "kind": "experiment"}, sort_keys=True)
    with pytest.raises(CdprlError, match=r"content hash mismatch: the arrays, action_scale_m or kind"):
        read_dataset(p)
    with h5py.File(p, "r+") as f:  # as version 2 wrote it: the hash of the arrays and the scale
        f.attrs["config"] = json.dumps(cfg, sort_keys=True)
        f.attrs["format_version"] = 2
        f.attrs["content_hash"] = content_hash(arrays, infos, 3e-4)
    old = read_dataset(p)
    write_dataset(tmp_path / "new.h5", arrays, infos, attrs)
    assert old.content_hash in read_dataset(tmp_path / "new.h5").identity_hashes()
