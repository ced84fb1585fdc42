"""The experiment stage: PLC latch timing (§3.2), the lock-stepped loop timeline (§3.3, eq. 11), emulated
episodes through loopback ADS, and the experiment dataset built from the recorded files (§4.2)."""

from __future__ import annotations

import copy
import csv
import shutil

import numpy as np
import pytest
from test_hw_ads import FirstOrderPlant, plant_observation

from cdprl.config import load_config
from cdprl.dataset import read_dataset
from cdprl.errors import CdprlError
from cdprl.hardware.ads_link import AdsPlcLink
from cdprl.hardware.emulated_plc import EmulatedPlc
from cdprl.hardware.live import LiveLoop
from cdprl.hardware.lockstep import LatentLink, LockstepClock
from cdprl.iql import PRESETS
from cdprl.lab.build import build_dataset
from cdprl.lab.recordings import LOOP_FILE, MOCAP_FILE, episode_dirs, read_loop_log
from cdprl.mdp import reward_mm

pytestmark = pytest.mark.timeout(180)
DT = 0.002


def _plc(latch: str) -> tuple[EmulatedPlc, FirstOrderPlant]:
    plant = FirstOrderPlant()
    return EmulatedPlc(plant, realtime=False, latch=latch).start(), plant


@pytest.mark.parametrize("latch, first", [("boundary", 21), ("immediate", 9)])
def test_command_starts_at_the_action_boundary_or_at_once(latch: str, first: int) -> None:
    """A command written during cycle 8 runs over 20 segments from cycle 21 (boundary) or 9 (immediate)."""
    plc, plant = _plc(latch)
    try:
        clock = LockstepClock(plc)
        with AdsPlcLink(plc.net_id, plc.ip, timeout_ms=1000) as link:
            clock.sleep(7 * DT)  # cycles 1..8 have run
            link.write_compensation(np.array([2e-4, 0.0, 0.0]), seq=1)  # within the 0.3 mm step bound
            clock.sleep(60 * DT)
        comp = np.array(plant.comps)[:, 0]  # comp of cycle c at index c - 1
        i = np.arange(1, 21)
        np.testing.assert_array_equal(comp[: first - 1], 0.0)
        np.testing.assert_allclose(comp[first - 1 : first + 19], 2e-4 * i / 20, rtol=0, atol=1e-18)
        np.testing.assert_array_equal(comp[first + 19 :], 2e-4)
    finally:
        plc.stop()


def _loop_records(seed: int):
    plc, _ = _plc("boundary")
    try:
        clock = LockstepClock(plc)
        with AdsPlcLink(plc.net_id, plc.ip, timeout_ms=1000) as ads:
            link = LatentLink(ads, clock, np.random.default_rng(seed))
            clock.sleep(19 * DT)  # first read after cycle 20: the start of action cycle 1
            loop = LiveLoop(
                link,
                lambda obs: np.full(3, 1e-4),
                clock=clock,
                policy_time_s=5e-4,
                plc_cycle0=0,
                observation=plant_observation(),
            )
            return loop.run(8).records
    finally:
        plc.stop()


def test_lockstep_loop_timeline_matches_eq11_and_is_deterministic() -> None:
    recs = _loop_records(3)
    t_o = [r.t_o for r in recs]
    assert t_o == [1] * 8 and [r.plc_cycle for r in recs] == [20 + 20 * k for k in range(8)]
    for r in recs:
        assert 13e-3 <= r.t_r_s <= 17e-3
        assert 26.5e-3 <= r.t_c_s <= 34.5e-3  # read + 0.5 ms policy + write
        assert r.t_d2_ms == pytest.approx(40.0 - r.t_c_s * 1e3, abs=1e-9)  # t_o = 1: eq. (11)
    again = _loop_records(3)
    assert [(r.t_r_s, r.t_c_s, r.plc_cycle, r.observation) for r in recs] == [
        (r.t_r_s, r.t_c_s, r.plc_cycle, r.observation) for r in again
    ]


@pytest.fixture(scope="module")
def lab_cfg() -> dict:
    cfg = load_config("config/ci.yaml")
    cfg["collect"]["experiment"]["repeats"] = 1
    return cfg


@pytest.fixture(scope="module")
def recorded(lab_cfg, tmp_path_factory):
    """Two emulated behaviour episodes (exp_path_1, exp_path_2) and the dataset built from their files."""
    from cdprl.lab.record import record_shard

    root = tmp_path_factory.mktemp("lab") / "rec"
    record_shard(lab_cfg, root, 0, 1, progress=False)  # ci: exp_path_1 and exp_path_2, one repeat each
    ds_path = root.parent / "dataset.h5"
    summary = build_dataset(lab_cfg, [root], ds_path, root.parent / "report.csv")
    return root, ds_path, summary


def test_experiment_dataset_is_consistent(lab_cfg, recorded) -> None:
    _, ds_path, summary = recorded
    assert summary["matched"] == summary["episodes"] == 2
    d = read_dataset(ds_path)
    ids = d.episode_ids
    same = ids[1:] == ids[:-1]
    np.testing.assert_array_equal(d.next_observations[:-1][same], d.observations[1:][same])
    assert np.all(np.abs(d.actions) <= 1.0) and d.timeouts.sum() == 2 and not d.terminals.any()
    # rewards recomputed from infos: eq. (10) in mm, then 0.04 r + 2.8 (Table 1)
    scale, shift = PRESETS["experiment"]["reward_transform"]
    c = lab_cfg["mdp"]["reward_action_weight"]
    inf = d.infos
    raw = [reward_mm(p, q, e, c) for p, q, e in zip(inf["p"], inf["p_ref"], inf["executed"], strict=True)]
    np.testing.assert_allclose(d.rewards, scale * np.array(raw) + shift, rtol=1e-6)
    assert d.reward_transform == (scale, shift)
    # the action sent in transition k is the "action to be performed" of state k + 1 (one-cycle delay)
    bound = lab_cfg["mdp"]["action_bound_m"]
    np.testing.assert_allclose(d.observations[1:][same, 27:30], d.actions[:-1][same], atol=1e-12)
    assert bound == d.attrs["action_scale_m"]


def test_matched_vicon_is_the_plant_pose(lab_cfg, tmp_path) -> None:
    """The Vicon position the dataset uses, at the matched time, equals the plant's pose to Vicon noise."""
    from cdprl.lab.build import episode_from_logs, match_config, read_matched
    from cdprl.lab.record import LabContext, write_recording

    ctx = LabContext.from_config(lab_cfg)
    zero = np.zeros(3)
    with ctx.connect() as (plc, link):
        rec = ctx.run(
            plc, link, "test_line", "open_loop", lambda o: lambda obs: zero, np.random.SeedSequence(5)
        )
    d = write_recording(tmp_path, "ep", rec, 0)
    plc_log, mocap, res = read_matched(d, match_config(lab_cfg))
    assert res.ok, res.reason
    ep = episode_from_logs(plc_log, mocap, read_loop_log(d / LOOP_FILE), res, DT, 3e-4, 10.0)
    true = np.stack([np.interp(ep.t, rec.plc.t_s, rec.true_pose[:, i]) for i in range(3)], axis=1)
    err = np.linalg.norm(ep.p - true, axis=1)
    speed = np.linalg.norm(np.gradient(ep.p_ref, ep.t, axis=0), axis=1)
    # at rest: Vicon noise only (0.1 mm per axis); moving: the match's offset error (a few ms, the §4.2
    # method fits a translation, not the lab robot's ~1 % scale error) times the speed (<= 0.56 m/s)
    assert err[speed < 1e-3].max() < 0.6e-3
    assert err.max() < 0.6e-3 + 8e-3 * speed.max()
    assert np.abs(ep.p - ep.p_ref).max() > 5e-3  # the lab robot's gap: several mm of open-loop error


def test_failed_match_is_reported_and_left_out(lab_cfg, recorded, tmp_path) -> None:
    root, _, _ = recorded
    bad = tmp_path / "rec"
    shutil.copytree(root, bad)
    (a, _, _), (b, _, _) = episode_dirs(bad)
    shutil.copy(bad / b / MOCAP_FILE, bad / a / MOCAP_FILE)  # episode a now carries b's Vicon log
    summary = build_dataset(lab_cfg, [bad], tmp_path / "ds.h5", tmp_path / "report.csv")
    assert summary["matched"] == 1
    rows = list(csv.DictReader((tmp_path / "report.csv").read_text().splitlines()))
    failed = [r for r in rows if r["ok"] == "0"]
    assert [r["episode"] for r in failed] == [a] and failed[0]["reason"]


def test_broken_recordings_are_reported_with_one_line(lab_cfg, recorded, tmp_path) -> None:
    root, _, _ = recorded
    bad = tmp_path / "rec"
    shutil.copytree(root, bad)
    (a, _, _), _ = episode_dirs(bad)
    log = bad / a / LOOP_FILE
    text = log.read_text()
    lines = text.splitlines()  # line 1: comment, 2: header, 3: first cycle
    cells = lines[2].split(",")
    cells[lines[1].split(",").index("t_o")] = "x"
    log.write_text("\n".join([*lines[:2], ",".join(cells), *lines[3:]]) + "\n")
    summary = build_dataset(lab_cfg, [bad], tmp_path / "ds.h5", tmp_path / "r.csv")
    rows = {r["episode"]: r for r in csv.DictReader((tmp_path / "r.csv").read_text().splitlines())}
    assert summary["matched"] == 1 and rows[a]["ok"] == "0"
    assert rows[a]["reason"].endswith("policy_loop.csv: line 3: column t_o: not a number")
    log.write_text(text.replace("t_c_ms", "tc", 1))
    build_dataset(lab_cfg, [bad], tmp_path / "ds.h5", tmp_path / "r.csv")
    rows = {r["episode"]: r for r in csv.DictReader((tmp_path / "r.csv").read_text().splitlines())}
    assert rows[a]["reason"].endswith("policy_loop.csv: policy-loop log lacks column(s) ['t_c_ms']")
    (tmp_path / "ds.h5").unlink()
    (bad / "episodes.csv").unlink()
    with pytest.raises(CdprlError, match=r"no episodes\.csv"):
        episode_dirs(bad)
    assert not (tmp_path / "ds.h5").exists()


def test_without_timing_adjustment_the_observation_phase_is_arbitrary(lab_cfg, tmp_path) -> None:
    from cdprl.lab.record import record_shard

    cfg = copy.deepcopy(lab_cfg)
    cfg["lab"]["timing_adjustment"] = False
    record_shard(cfg, tmp_path, 1, 2, progress=False)  # one episode
    ((folder, _, _),) = episode_dirs(tmp_path)
    log = read_loop_log(tmp_path / folder / LOOP_FILE)
    assert len(set(log.cols["t_o"])) == 1  # a fixed phase, drawn per episode
    assert np.all(log.cols["plc_cycle"] % 20 == log.cols["t_o"] - 1)


def test_calibration_fit_recovers_a_linear_error(tmp_path) -> None:
    """fit_compensation: data whose uncompensated error is exactly -m d give back m (known answer)."""
    from cdprl.dataset import synthetic_dataset, write_dataset
    from cdprl.lab.testline import fit_compensation

    arrays, infos, attrs = synthetic_dataset(n_episodes=3, steps=40)
    rng = np.random.default_rng(0)
    ids = arrays["episode_ids"]
    m = np.array([0.008, 0.0125, -0.006])
    p_ref = np.cumsum(rng.normal(0, 0.01, (ids.size, 3)), axis=0)
    first = np.r_[0, np.flatnonzero(np.diff(ids)) + 1]
    start = np.repeat(p_ref[first], np.diff(np.r_[first, ids.size]), axis=0)
    act_cum = rng.normal(0, 1e-3, (ids.size, 3))
    infos = {**infos, "p_ref": p_ref, "act_cum": act_cum, "p": p_ref + act_cum - m * (p_ref - start)}
    write_dataset(tmp_path / "d.h5", arrays, infos, attrs)
    np.testing.assert_allclose(fit_compensation(tmp_path / "d.h5"), m, rtol=1e-9)


def _metrics(controller: str, seed: int, end: float, rms: float) -> dict:
    m = {
        "controller": controller,
        "seed": seed,
        "terminated": False,
        "reason": "",
        "end_mm": end,
        "rms_mm": rms,
    }
    m.update({f"end_{a}_mm": end / np.sqrt(3) for a in "xyz"})
    m.update({f"est_{e}_rms_{a}_mm": 1.0 + (e == "fk") for e in ("command", "drl", "fk") for a in "xyz"})
    return m


def test_lab_claims_and_ablation_rows(tmp_path) -> None:
    """C2 from known test-line numbers; the lab table feeds the ablation comparison (kind test_line)."""
    import json

    from cdprl.figures import build
    from cdprl.lab.claims import claim_c2, claim_c3, lab_table, load_lab_metrics, write_lab_table

    paths = []
    for c, end, rms in (("open_loop", 15.0, 10.0), ("open_loop_tension", 13.0, 9.0), ("drl", 8.0, 6.0)):
        for s in (0, 1, 2):
            p = tmp_path / f"{c}_{s}.json"
            p.write_text(json.dumps(_metrics(c, s, end + 0.1 * s, rms + 0.1 * s)))
            paths.append(p)
    cells = lab_table(load_lab_metrics(paths))
    c2 = claim_c2(cells)
    assert c2.verdict == "REPRODUCED" and len(c2.checks) == 4
    assert claim_c3(cells).verdict == "REPRODUCED"  # DRL estimate 1 mm vs FK 2 mm on every axis
    worse = lab_table(load_lab_metrics(paths[:6]) + [_metrics("drl", s, 14.0 + s, 9.5) for s in (0, 1, 2)])
    assert claim_c2(worse).verdict == "NOT REPRODUCED"
    (tmp_path / "run" / "tables").mkdir(parents=True)
    table = tmp_path / "run" / "tables" / "lab_table.csv"
    write_lab_table(cells, table, table.with_suffix(".md"))
    build("ablations", [table], tmp_path / "abl.csv")
    rows = list(csv.DictReader(open(tmp_path / "abl.csv")))
    assert {r["kind"] for r in rows} == {"test_line"} and len(rows) == 3
    drl = next(r for r in rows if r["controller"] == "drl")
    assert float(drl["mean"]) == pytest.approx(6.1)
