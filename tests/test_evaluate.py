"""Evaluation: metrics with known answers; the behaviour ceiling against open loop on the plant."""

from __future__ import annotations

import numpy as np
import pytest

from cdprl.config import load_config
from cdprl.errors import CdprlError
from cdprl.evaluate import behaviour_max, episode_metrics, evaluate
from cdprl.rollout import Episode


def _episode(err_m: np.ndarray, act_m: np.ndarray) -> Episode:
    k = err_m.shape[0]
    z = np.zeros((k, 3))
    return Episode(
        t=np.arange(k) * 0.01,
        observations=np.zeros((k, 30)),
        actions_m=act_m,
        executed_m=act_m,
        rewards=np.zeros(k - 1),
        p=err_m,
        p_ref=z,
        p_cmd=z,
        act_cum=z,
        encoders=np.zeros((k, 8)),
        tensions=np.zeros((k, 8)),
        homing=np.zeros(k, bool),
    )


def test_metrics_known_answers():
    err = np.zeros((4, 3))
    err[:, 0] = [0.0, 3e-3, -3e-3, 4e-3]  # x only, metres
    err[3, 1] = 3e-3  # last: (4, 3, 0) mm -> 5 mm
    act = np.array([[1e-4, -2e-4, 0.0]] * 3)
    m = episode_metrics(_episode(err, act))
    assert m["rms_x_mm"] == pytest.approx(np.sqrt((9 + 9 + 16) / 4))
    assert m["rms_y_mm"] == pytest.approx(np.sqrt(9 / 4))
    assert m["rms_mm"] == pytest.approx(np.sqrt((0 + 9 + 9 + 25) / 4))
    assert m["end_mm"] == pytest.approx(5.0) and m["max_mm"] == pytest.approx(5.0)
    assert (m["act_x_mm"], m["act_y_mm"], m["act_z_mm"]) == pytest.approx((0.1, 0.2, 0.0))


def test_behaviour_max_is_eq14_at_the_top_of_m_range():
    cfg = load_config("config/ci.yaml")
    fn = behaviour_max(cfg, "linear")
    acc = np.array([0.5, -0.25, 0.1, 0.0, 0.0, 0.0])
    m = cfg["collect"]["linear"]["m_range"][1]
    info = {"acc_ref": acc, "dx_ref": np.zeros(6), "homing": False}  # the rollout's policy info
    np.testing.assert_allclose(fn(np.zeros(30), info), m * acc[:3])


@pytest.mark.timeout(300)
def test_behaviour_ceiling_beats_open_loop_on_the_plant():
    """Eq. 14 at m_max pre-compensates the servo following error: lower RMS, same static end error."""
    cfg = load_config("config/ci.yaml")
    ol, _ = evaluate(cfg, "open_loop", None, "open_loop", 0, kinds=("linear",))
    bm, _ = evaluate(cfg, "behaviour_max", None, "behaviour_max", 0, kinds=("linear",))
    for a, b in zip(ol, bm, strict=True):
        assert a["trajectory"] == b["trajectory"]
        assert b["rms_mm"] < 0.7 * a["rms_mm"]
        assert abs(b["end_mm"] - a["end_mm"]) < 0.2  # act_cum = m sum(a) ~ m v / dt returns to 0 at rest
    with pytest.raises(CdprlError, match="needs --policy"):
        evaluate(cfg, "drl", None, "drl", 0)
