"""The PLC's own compensation limits (per action, per 40 ms window, cumulative): no config value or host
raises them, they hold in every latch mode and with two writers, and a too-large ``mdp.action_bound_m`` is
one line before anything moves. Everything runs against the emulated PLC over real loopback ADS."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_hw_ads import FirstOrderPlant, plant_observation

from cdprl.config import ConfigError, load_config
from cdprl.errors import CdprlError
from cdprl.hardware.ads_link import AdsPlcLink
from cdprl.hardware.emulated_plc import EmulatedPlc
from cdprl.hardware.live import LiveLoop, LiveSettings
from cdprl.hardware.lockstep import LatentLink, LockstepClock
from cdprl.hardware.safety import SafetyError, SafetyLimits
from cdprl.hardware.symbols import PlcSymbols

pytestmark = pytest.mark.timeout(120)
S = PlcSymbols()
STEP = 0.3e-3  # the PLC program's per-action limit (paper §3.4), m
WINDOW = 0.6e-3  # ... per 40 ms (20 PLC cycles), m
CUM = 30e-3  # ... cumulative, m
CI = Path("config/ci.yaml").resolve()


def _overlay(tmp_path: Path, bound: float) -> Path:
    p = tmp_path / "bound.yaml"
    p.write_text(f"base: {CI}\nmdp:\n  action_bound_m: {bound!r}\n")
    return p


def _bypassed(bound: float) -> dict:
    """The CI config with ``mdp.action_bound_m`` set after validation (what a caller's dict can hold)."""
    cfg = copy.deepcopy(load_config(CI))
    cfg["mdp"]["action_bound_m"] = bound
    return cfg


def _window_motion(comp: np.ndarray, n: int = 20) -> float:
    """The largest change of the applied compensation (N, 3) m between two cycles at most ``n`` apart."""
    return max(float(np.max(np.abs(comp[k:] - comp[:-k]))) for k in range(1, n + 1))


# ---- item 1: a config value sets the safety limit ---------------------------------------------------------
def test_the_config_can_only_lower_the_plc_step_limit(tmp_path):
    with pytest.raises(
        ConfigError, match=r"bound\.yaml: mdp\.action_bound_m: 0\.02 is greater than the maximum of 0\.0003"
    ):
        load_config(_overlay(tmp_path, 0.02))
    assert load_config(_overlay(tmp_path, 1e-4))["mdp"]["action_bound_m"] == 1e-4
    assert load_config(CI)["mdp"]["action_bound_m"] == STEP
    with pytest.raises(
        ConfigError, match=r"--config: mdp\.action_bound_m: 0\.001 is greater than the maximum of 0\.0003"
    ):
        load_config({"mdp": {"action_bound_m": 1e-3}}, partial=True, source="--config")


def test_no_host_setting_raises_the_plc_limits(tmp_path):
    from cdprl.lab.record import LabContext

    cfg = _bypassed(0.02)  # 20 mm: used to let a 15 mm command through in one action
    with pytest.raises(CdprlError, match=r"mdp\.action_bound_m: 0\.02 m is above .*0\.3 mm"):
        LabContext.from_config(cfg)
    cfg["lab"]["live"].update(ams_net_id="5.1.2.3.1.1", host="10.0.0.2", deadline_ms=30)
    with pytest.raises(CdprlError, match=r"config: mdp\.action_bound_m: 0\.02 m is above"):
        LiveSettings.from_config(cfg)
    with pytest.raises(SafetyError, match=r"max_step_m 0\.02 m is above the PLC program's 0\.0003 m"):
        AdsPlcLink("127.0.0.2.1.1", "127.0.0.1:1", limits=SafetyLimits(max_step_m=0.02))
    with pytest.raises(SafetyError, match=r"max_cum_m 0\.1 m is above the PLC program's 0\.03 m"):
        SafetyLimits(max_cum_m=0.1)
    from cdprl.hardware.safety import PlcLimits

    with pytest.raises(SafetyError, match=r"max_window_m 0\.001 m is above the PLC program's 0\.0006 m"):
        EmulatedPlc(FirstOrderPlant(), realtime=False, limits=PlcLimits(STEP, 1e-3, CUM))
    # a lowered config lowers the host's limits only: the PLC keeps its own program's constants
    ctx = LabContext.from_config(_bypassed(1e-4))
    with ctx.connect() as (plc, link):
        assert link.limits.max_step_m == 1e-4
        assert (plc.limits.max_step_m, plc.limits.max_window_m, plc.limits.max_cum_m) == (STEP, WINDOW, CUM)
        clock = LockstepClock(plc)
        _raw_write(plc, [15.0, -15.0, 0.1], 1)  # 15 mm past every host check: the PLC moves 0.3 mm
        clock.sleep(0.1)
        np.testing.assert_allclose(plc.read_symbol(S.comp_cum), [STEP, -STEP, 1e-4], atol=1e-12)


def _raw_write(plc, comp_mm, seq: int) -> None:
    """aComp and nSeq written with plain pyads (no host checks): what a buggy or foreign client can do."""
    import pyads

    conn = pyads.Connection(plc.net_id, 851, plc.ip)
    conn.open()
    try:
        conn.write_by_name(S.comp, list(map(float, comp_mm)), pyads.PLCTYPE_LREAL * 3)
        conn.write_by_name(S.seq, int(seq), pyads.PLCTYPE_UDINT)
    finally:
        conn.close()


# ---- item 2: no rate limit in the immediate latch ---------------------------------------------------------
@pytest.mark.parametrize("writers", [1, 2])
@pytest.mark.parametrize("latch", ["immediate", "boundary"])
def test_the_window_limit_holds_in_every_latch_mode_and_with_two_writers(latch, writers):
    """A client bumping nSeq every 2 ms with 0.3 mm each used to move 6 mm per 40 ms and 29.7 mm in 200 ms
    (``immediate``); the PLC now moves at most 0.6 mm in any 40 ms, whoever writes."""
    plant = FirstOrderPlant()
    with EmulatedPlc(plant, realtime=False, latch=latch) as plc:
        clock = LockstepClock(plc)
        links = [AdsPlcLink(plc.net_id, plc.ip, timeout_ms=1000) for _ in range(writers)]
        for link in links:
            link.open()
        try:
            for k in range(1, 101):  # 200 ms, one command per 2 ms PLC cycle, alternating writers
                links[k % writers].write_compensation(np.array([STEP, -STEP, 0.0]), k)
                clock.sleep(0.002)
        finally:
            for link in links:
                link.close()
        comp = np.array(plant.comps)
        assert _window_motion(comp) <= WINDOW + 1e-9
        assert np.max(np.abs(comp[-1])) <= 6 * WINDOW  # five 40 ms windows (and the first cycle's)
        assert np.min(np.abs(comp[-1, :2])) >= 4 * STEP  # still moving at the paper's rate
        np.testing.assert_allclose(plc.read_symbol(S.comp_cum), comp[-1], atol=1e-12)


def test_an_honest_host_never_meets_the_window_limit():
    """One full 0.3 mm command per 40 ms action cycle with the ADS times of a lab (13-17 ms each way) and
    the command latched on arrival: two commands can fall within 40 ms, so more than 0.3 mm moves in a
    window, but never more than the PLC's 0.6 mm (the window limit never cuts an honest command)."""
    plant = FirstOrderPlant()
    with EmulatedPlc(plant, realtime=False, latch="immediate") as plc:
        clock = LockstepClock(plc)
        with AdsPlcLink(plc.net_id, plc.ip, timeout_ms=1000) as ads:
            link = LatentLink(ads, clock, np.random.default_rng(5), (13.0, 21.0), (13.0, 17.0))
            clock.sleep(0.011)
            loop = LiveLoop(
                link,
                lambda obs: np.array([STEP, -STEP, STEP]),
                clock=clock,
                policy_time_s=5e-4,
                observation=plant_observation(),
            )
            log = loop.run(60)
            clock.sleep(0.1)  # the last command runs out
        assert not log.stopped, log.stop_reason
        comp = np.array(plant.comps)
        assert STEP + 1e-5 < _window_motion(comp) <= WINDOW
        assert plc.window_clipped == 0
        np.testing.assert_allclose(comp[-1], 60 * STEP * np.array([1, -1, 1]), atol=1e-9)


# ---- item 13: a too-large bound is one line from `cdprl lab record`, before anything moves -----------
def test_a_too_large_action_bound_is_one_line_from_lab_record(tmp_path):
    out = tmp_path / "rec"
    args = ["lab", "record", "--config", str(_overlay(tmp_path, 0.05)), "--out", str(out), "--no-progress"]
    res = subprocess.run(
        [sys.executable, "-m", "cdprl.cli", *args],
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "mdp.action_bound_m: 0.05 is greater than the maximum of 0.0003" in res.stderr
    assert not out.exists()


def test_record_refuses_a_too_large_bound_before_the_plc_starts(tmp_path):
    from cdprl.lab.record import record_shard

    out = tmp_path / "rec"
    with pytest.raises(CdprlError, match=r"^config: mdp\.action_bound_m: 0\.05 m is above [^\n]*$"):
        record_shard(_bypassed(0.05), out, 0, 1, progress=False)
    assert not out.exists()


def test_the_config_bound_is_the_plc_programs_constant():
    from cdprl import config
    from cdprl.hardware.safety import PLC_LIMITS

    assert config.PLC_MAX_STEP_M == PLC_LIMITS.max_step_m == STEP
    assert (PLC_LIMITS.max_window_m, PLC_LIMITS.max_cum_m) == (WINDOW, CUM)
