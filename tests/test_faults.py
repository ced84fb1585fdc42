"""Fault injection: every probe of the reliability review, each asserting the specific error or behaviour.

Groups: the live link's limits on the PLC's own state (2), strict inputs (3), per-episode fault isolation of
the lab build (4), files and other holes (5). The counts are in README "Reliability".
"""

from __future__ import annotations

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
            out: list = []
            th = threading.Thread(target=lambda: out.append(first.run(50)))  # 2 s of 40 ms cycles
            th.start()
            deadline = time.monotonic() + 30.0  # wait for the first loop's lock, not a fixed time
            while not any(f.stat().st_size for f in tmp_path.glob("plc-*.lock")):
                assert time.monotonic() < deadline, "the first live loop never took the PLC lock"
                time.sleep(0.005)
            with pytest.raises(SafetyError, match=r"another live loop is driving it"):
                LiveLoop(b, lambda obs: np.full(3, 1e-5), observation=plant_observation()).run(3)
            th.join()
            assert not out[0].stopped and len(out[0].records) == 50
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
