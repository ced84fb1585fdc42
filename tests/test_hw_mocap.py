"""Motion capture (emulated recorder, DataStream client with a fake SDK), safety guard, replay adapters."""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_hw_ads import plant_observation

from cdprl.hardware.interfaces import MocapSource, PlcLog
from cdprl.hardware.live import LiveLoop
from cdprl.hardware.mocap import MocapError, MocapRecorder, ViconDssdkSource, dssdk_client_factory
from cdprl.hardware.replay import (
    FileLogSource,
    ReplayMocapSource,
    ReplayPlcLink,
    plc_log_to_scope_channels,
    read_plc_scope,
)
from cdprl.hardware.safety import AllowList, SafetyError, SafetyGuard, SafetyLimits
from cdprl.hardware.tc3scope import write_tc3_scope_csv

pytestmark = pytest.mark.timeout(60)


class FakeClock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def now(self) -> float:
        return self.t

    def sleep(self, dt_s: float) -> None:
        self.t += max(dt_s, 0.0)


def ramp(t):
    return np.array([0.1 * t, -0.2 * t, 1.0 + 0.05 * t, 0.0, 0.0, 0.0])


def _feed(rec: MocapRecorder, seconds: float) -> None:
    for k in range(int(seconds / 0.002) + 1):
        rec.observe(k * 0.002, ramp(k * 0.002))


def test_recorder_clock_frame_transform_and_noise():
    rot = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    rec = MocapRecorder(
        offset_s=-0.25, drift_ppm=100.0, noise_std_m=0.0, rotation=rot, translation_m=np.ones(3)
    )
    _feed(rec, 2.0)
    log = rec.log()
    assert isinstance(rec, MocapSource) and rec.latest().frame == log.frame[-1]
    np.testing.assert_array_equal(log.frame, np.arange(1, log.frame.size + 1))
    np.testing.assert_allclose(np.diff(log.t_s), 0.01)
    t_plc = (np.arange(log.frame.size) / 100.0 + 0.25) / (1 + 100e-6)  # frame k at t_mocap = k / rate
    truth = np.array([ramp(t)[:3] for t in t_plc]) @ rot.T + 1.0
    np.testing.assert_allclose(log.position_m, truth, atol=1e-12)
    noisy = MocapRecorder(
        offset_s=-0.25, drift_ppm=100.0, noise_std_m=1e-4, rotation=rot, translation_m=np.ones(3)
    )
    _feed(noisy, 2.0)
    err = noisy.log().position_m - truth
    assert 0.7e-4 < err.std() < 1.3e-4


def test_recorder_started_before_the_plc_sees_the_platform_at_rest():
    rec = MocapRecorder(offset_s=+0.3, noise_std_m=0.0)
    _feed(rec, 1.0)
    log = rec.log()
    assert log.frame.size == 131  # frames at t_mocap = 0 .. 1.3 s
    np.testing.assert_allclose(log.position_m[:31], np.tile(ramp(0.0)[:3], (31, 1)))  # before PLC t = 0


def test_recorder_occlusions_drops_and_seed():
    kw = dict(occlusion_prob=0.05, drop_prob=0.05, seed=42)
    a, b = MocapRecorder(**kw), MocapRecorder(**kw)
    _feed(a, 5.0)
    _feed(b, 5.0)
    la, lb = a.log(), b.log()
    np.testing.assert_array_equal(la.frame, lb.frame)
    np.testing.assert_array_equal(la.position_m, lb.position_m)  # NaN-equal: same seed, same data
    occluded = np.isnan(la.position_m).all(axis=1)
    assert 0.05 < occluded.mean() < 0.6 and not np.isnan(la.position_m[~occluded]).any()
    gaps = np.diff(la.frame)
    assert gaps.max() > 1 and 0.01 < (gaps > 1).mean() < 0.15


class FakeViconClient:
    """Duck-typed vicon_dssdk client: scripted frames, occlusion, drops, repeats and exceptions."""

    def __init__(self, script, connect_error=None):
        self.script, self.i, self.connect_error = list(script), -1, connect_error
        self.calls: list[str] = []

    def Connect(self, host):
        self.calls.append(f"Connect {host}")
        if self.connect_error:
            raise self.connect_error

    def EnableSegmentData(self):
        self.calls.append("EnableSegmentData")

    def SetBufferSize(self, n):
        self.calls.append(f"SetBufferSize {n}")

    def GetFrameRate(self):
        return 100.0

    def GetFrame(self):
        self.i += 1
        item = self.script[min(self.i, len(self.script) - 1)]
        if isinstance(item, Exception):
            raise item

    def GetFrameNumber(self):
        return self.script[min(self.i, len(self.script) - 1)][0]

    def GetSegmentGlobalTranslation(self, subject, segment):
        assert (subject, segment) == ("CDPR", "Platform")
        _, xyz, occ = self.script[min(self.i, len(self.script) - 1)]
        return xyz, occ

    def GetLatencyTotal(self):
        return 0.004

    def Disconnect(self):
        self.calls.append("Disconnect")


class DataStreamException(Exception):
    pass


def test_vicon_source_with_fake_client():
    script = [
        (100, (0.0, 0.0, 0.0), False),  # consumed by open()
        (101, (512.0, -131.0, 880.0), False),
        (102, (0.0, 0.0, 0.0), True),  # occluded
        (105, (513.0, -131.0, 880.0), False),  # 2 frames dropped
        (105, (513.0, -131.0, 880.0), False),  # repeated
        DataStreamException("no frame"),
        (106, (514.0, -131.0, 880.0), False),
    ]
    client = FakeViconClient(script)
    clock = FakeClock(50.0)
    with ViconDssdkSource(lambda: client, "vicon-pc:801", clock=clock) as src:
        assert isinstance(src, MocapSource)
        f = src.latest()
        assert f.frame == 101 and f.t_s == pytest.approx(1.01) and f.host_t_s == pytest.approx(49.996)
        np.testing.assert_allclose(f.position_m, [0.512, -0.131, 0.880])
        assert np.isnan(src.latest().position_m).all()
        assert src.latest().frame == 105 and src.n_dropped == 2
        assert src.latest().frame == 105 and src.n_repeated == 1
        assert src.latest() is None and src.n_errors == 1
        assert src.latest().frame == 106
    assert client.calls[:3] == ["Connect vicon-pc:801", "EnableSegmentData", "SetBufferSize 1"]
    assert client.calls[-1] == "Disconnect" and src.n_occluded == 1


def test_vicon_source_failures():
    with pytest.raises(MocapError, match="cannot connect"):
        ViconDssdkSource(lambda: FakeViconClient([], ConnectionRefusedError("refused"))).open()
    src = ViconDssdkSource(lambda: FakeViconClient([(1, (0, 0, 0), False), *[DataStreamException("x")] * 10]))
    src.open()
    for _ in range(5):
        assert src.latest() is None
    with pytest.raises(MocapError, match="6 consecutive errors"):
        src.latest()


def test_vicon_sdk_is_imported_lazily():
    assert "vicon_dssdk" not in sys.modules
    if importlib.util.find_spec("vicon_dssdk") is None:
        with pytest.raises(MocapError, match="needs vicon_dssdk"):
            dssdk_client_factory()


def test_safety_guard_rules():
    g = SafetyGuard(SafetyLimits(max_step_m=0.3e-3, max_cum_m=0.5e-3))
    inc, flags = g.filter(np.array([-1e-3, 0.1e-3, np.nan]))
    assert flags == ("invalid",) and np.all(inc == 0)
    inc, flags = g.filter(np.array([-1e-3, 0.1e-3, 0.0]))
    np.testing.assert_allclose(inc, [-0.3e-3, 0.1e-3, 0.0])
    assert flags == ("step",)
    g.commit(inc)
    inc, flags = g.filter(np.array([-0.3e-3, 0.0, 0.0]))
    np.testing.assert_allclose(inc, [-0.2e-3, 0.0, 0.0])
    assert flags == ("cum",)
    g.commit(inc)
    np.testing.assert_allclose(g.cum_m, [-0.5e-3, 0.1e-3, 0.0])
    g.filter(np.zeros(2))
    assert g.counters.invalid == 2 and g.counters.hold_reasons == {"invalid action": 2}
    g.stop("link dropped")
    assert g.filter(np.full(3, 1e-4))[1] == ("stopped",) and g.stop_reason == "link dropped"
    with pytest.raises(SafetyError, match=r"max_step_m 1 m is above the PLC program's 0\.0003 m"):
        SafetyLimits(max_step_m=1.0, max_cum_m=0.1)
    with pytest.raises(SafetyError, match=r"max_step_m 0\.0003 m is above max_cum_m 0\.0001 m"):
        SafetyLimits(max_step_m=0.3e-3, max_cum_m=0.1e-3)
    with pytest.raises(SafetyError, match=r"\['GVL.x'\]"):
        AllowList({"GVL_CDPR.aComp"}).check(["GVL_CDPR.aComp", "GVL.x"])


def _plc_log(n=50) -> PlcLog:
    t = np.arange(n) * 0.002
    rng = np.random.default_rng(0)
    return PlcLog(
        t_s=t,
        cycle=np.arange(n, dtype=np.int64) + 17,
        ref_len_m=5 + rng.normal(0, 0.1, (n, 8)),
        enc_len_m=5 + rng.normal(0, 0.1, (n, 8)),
        tension_n=rng.uniform(40, 1000, (n, 8)),
        ref_pos_m=rng.normal(0, 0.5, (n, 3)),
    )


def test_plc_log_scope_round_trip_and_file_source(tmp_path):
    log = _plc_log()
    channels, units = plc_log_to_scope_channels(log)
    assert "GVL_CDPR.aRefLen[8]" in channels and units["GVL_CDPR.aTension[1]"] == "N"
    write_tc3_scope_csv(tmp_path / "plc.csv", channels, 132959733843760000, units=units)
    back = read_plc_scope(tmp_path / "plc.csv")
    for name in ("t_s", "ref_len_m", "enc_len_m", "tension_n", "ref_pos_m"):
        np.testing.assert_allclose(getattr(back, name), getattr(log, name), rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(back.cycle, log.cycle)
    assert back.start_utc.year == 2022
    src = FileLogSource(tmp_path / "plc.csv", tmp_path / "missing.c3d")
    assert len(src.plc_log()) == 50


def test_replay_link_follows_the_injected_clock():
    clock = FakeClock()
    log = _plc_log()
    with ReplayPlcLink(log, clock) as link:
        assert link.read_state().cycle == 17
        clock.t += 0.0101
        s = link.read_state()
        assert s.cycle == 17 + 5 and s.host_t_s == clock.t
        link.write_compensation(np.full(3, 1e-4), 1)
    assert link.writes[0][2] == 1


def test_live_loop_runs_on_the_replay_backend():
    link = ReplayPlcLink(_plc_log(200))
    with link:
        log = LiveLoop(
            link,
            lambda obs: obs[16:19] * 0 + 1e-4,
            period_s=0.01,
            deadline_s=0.008,
            observation=plant_observation(5),
        ).run(5)
    assert not log.stopped and [w[2] for w in link.writes] == [1, 2, 3, 4, 5]
    np.testing.assert_allclose(link.writes[-1][1], 1e-4)


def test_replay_mocap_source():
    clock = FakeClock()
    rec = MocapRecorder(noise_std_m=0.0)
    _feed(rec, 1.0)
    src = ReplayMocapSource(rec.log(), clock)
    assert src.latest().frame == 1
    clock.t += 0.105
    assert src.latest().frame == 11


class StallingLink(ReplayPlcLink):
    """A replay link whose third read stalls for 100 ms of (fake) time."""

    def read_state(self):
        s = super().read_state()
        if len(self.writes) == 2:
            self.clock.t += 0.1
        return s


def test_live_loop_reanchors_after_a_stall_instead_of_bursting():
    clock = FakeClock(0.0)
    link = StallingLink(_plc_log(500), clock)
    with link:
        loop = LiveLoop(link, lambda obs: np.zeros(3), clock=clock, observation=plant_observation())
        log = loop.run(6)
    assert loop.overruns == 1 and not log.stopped
    late = log.column("late_s")
    assert late[3] == pytest.approx(0.02) and late[4] == pytest.approx(0.0, abs=1e-9)
    starts = log.column("t_start_s")  # cycle 3 starts after the stall, then the 40 ms grid resumes
    assert starts[3] == pytest.approx(0.18) and np.diff(starts[3:]) == pytest.approx([0.02, 0.04])
