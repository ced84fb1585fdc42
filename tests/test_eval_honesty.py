"""Evaluation under failure: a non-finite action or observation never reaches the plant or the PLC."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from test_hw_ads import FirstOrderPlant

from cdprl.cli import main as cli
from cdprl.config import load_config
from cdprl.errors import NonFiniteError
from cdprl.hardware.ads_link import AdsPlcLink
from cdprl.hardware.emulated_plc import EmulatedPlc
from cdprl.hardware.live import LiveLoop
from cdprl.hardware.lockstep import LockstepClock
from cdprl.hardware.symbols import PlcSymbols
from cdprl.policy import load_policy, save_policy
from cdprl.rollout import ReferencePolicy, Timing, rollout

pytestmark = pytest.mark.timeout(180)
CFG = "config/ci.yaml"


def _policy(d: Path, bias: float) -> Path:
    """A tiny real policy (30 -> 8 -> 3) with output tanh(bias): NaN for a NaN bias, ~+1 for a large one."""
    sd = {
        "net.layers.0.weight": torch.zeros(8, 30),
        "net.layers.0.bias": torch.zeros(8),
        "net.layers.1.weight": torch.zeros(3, 8),
        "net.layers.1.bias": torch.full((3,), bias),
        "log_std": torch.zeros(3),
    }
    meta = {"architecture": {"obs_dim": 30, "act_dim": 3, "hidden": [8]}, "action_scale_m": 3e-4}
    return save_policy(d, sd, torch.zeros(30), torch.ones(30), meta)


# ---- (a) the probe: a NaN policy fails evaluation with one line, writes nothing ----------------------
def test_nan_policy_fails_evaluate_with_one_line_and_no_metrics(tmp_path, capsys):
    pol = _policy(tmp_path / "nan_policy", float("nan"))
    out, series = tmp_path / "m.csv", tmp_path / "s.npz"
    argv = ["evaluate", "--config", CFG, "--controller", "drl", "--policy", str(pol)]
    rc = cli([*argv, "--out", str(out), "--series", str(series)])
    err = capsys.readouterr().err.strip()
    assert rc != 0 and not out.exists() and not series.exists()
    assert len(err.splitlines()) == 1, err
    assert str(pol / "policy.safetensors") in err and "non-finite action" in err
    assert "observation step 0" in err and "action cycle 0" in err


def test_policy_act_rejects_non_finite_observations_and_actions(tmp_path):
    good = load_policy(_policy(tmp_path / "good", 0.5))
    obs = np.zeros((2, 30), np.float32)
    np.testing.assert_allclose(good.act(obs), np.tanh(0.5), rtol=1e-6)  # finite: unchanged
    obs[1, 4] = np.inf
    with pytest.raises(
        NonFiniteError, match=r"good/policy.safetensors: non-finite observation .* step 1 of 2"
    ):
        good.act(obs)
    nan = load_policy(_policy(tmp_path / "nan", float("nan")))
    with pytest.raises(NonFiniteError, match=r"nan/policy.safetensors: non-finite action .* step 0 of 1"):
        nan.compensation_m(np.zeros(30))


# ---- (d) NaN through the rollout's clip ------------------------------------------------------------
@pytest.fixture(scope="module")
def sim():
    from cdprl.collect import plant_truth
    from cdprl.control import Controller
    from cdprl.robot import load_robot
    from cdprl.trajectory import trajectory_sets

    cfg = load_config(CFG)
    robot = load_robot(cfg["robot"])
    line = next(t for _, t in sorted(trajectory_sets(cfg, robot).items()) if t.kind == "linear")
    return robot, plant_truth(cfg, robot), line, Controller(robot, "open_loop")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("path", ["scheduled", "step_by_step"])
def test_rollout_rejects_a_non_finite_action_before_the_plant(sim, bad, path):
    robot, truth, line, ol = sim
    k_bad = 3

    calls = []

    def fn(info):  # finite for cycles 0..2, then one non-finite axis
        calls.append(1)
        return np.array([1e-4, bad if len(calls) > k_bad else 0.0, 0.0])

    policy = ReferencePolicy(fn) if path == "scheduled" else (lambda obs, info: fn(info))
    timing = Timing(0.002, 0.01, 0.01, steps=20)
    with pytest.raises(NonFiniteError, match=rf"{line.name}: action cycle {k_bad} .*non-finite action"):
        rollout(robot, truth, line, ol, policy, timing, np.random.default_rng(0))


def test_env_step_rejects_a_non_finite_action():
    from cdprl.sim import CdprEnv

    env = CdprEnv(load_config(CFG), "linear", "val", timing=Timing(0.002, 0.01, 0.01, steps=5))
    env.reset(seed=0)
    env.step(np.zeros(3))
    with pytest.raises(NonFiniteError, match=r"non-finite action .* at action cycle 1"):
        env.step(np.array([0.0, np.nan, 0.0]))


# ---- the lab: a non-finite action stops the live loop before it is written ----------------------------
def test_live_loop_stops_on_a_non_finite_action_without_writing_it():
    plc = EmulatedPlc(FirstOrderPlant(), realtime=False).start()
    calls = []

    def policy(obs):
        calls.append(1)
        return np.full(3, 1e-4) if len(calls) <= 3 else np.array([1e-4, np.nan, 0.0])

    try:
        clock = LockstepClock(plc)
        with AdsPlcLink(plc.net_id, plc.ip, timeout_ms=1000) as link:
            clock.sleep(19 * 0.002)
            loop = LiveLoop(link, policy, clock=clock, policy_time_s=5e-4, plc_cycle0=0)
            log = loop.run(10)
            clock.sleep(0.2)
        assert (
            log.stopped
            and log.stop_reason == "cycle 3: the policy returned a non-finite action (0.0001, nan, 0)"
        )
        assert len(log.records) == 3 and loop.guard.stopped
        np.testing.assert_allclose(plc.read_symbol(PlcSymbols().comp_cum), np.full(3, 3e-4), atol=1e-12)
    finally:
        plc.stop()


def test_lab_evaluate_with_a_nan_policy_fails_and_writes_no_metrics(tmp_path, capsys):
    pol = _policy(tmp_path / "nan_policy", float("nan"))
    out = tmp_path / "lab_eval"
    rc = cli(
        ["lab", "evaluate", "--config", CFG, "--controller", "drl", "--policy", str(pol), "--out", str(out)]
    )
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert rc != 0 and not (out / "metrics.json").exists()
    assert "the policy loop stopped: cycle 0" in err and str(pol / "policy.safetensors") in err
