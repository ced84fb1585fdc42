"""Evaluation under failure: a non-finite action or observation never reaches the plant or the PLC, and a
terminated episode is a failure in every metric, table and claim (never a short, good-looking episode)."""

from __future__ import annotations

import copy
import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from test_hw_ads import FirstOrderPlant, plant_observation

from cdprl.cli import main as cli
from cdprl.config import load_config
from cdprl.errors import CdprlError, NonFiniteError
from cdprl.evaluate import ERROR_METRICS, evaluate, write_rows
from cdprl.figures.baseline import check
from cdprl.hardware.ads_link import AdsPlcLink
from cdprl.hardware.emulated_plc import EmulatedPlc
from cdprl.hardware.live import LiveLoop
from cdprl.hardware.lockstep import LockstepClock
from cdprl.hardware.symbols import PlcSymbols
from cdprl.policy import load_policy, save_policy
from cdprl.rollout import ReferencePolicy, Timing, rollout
from cdprl.tables import claim_c1, load_eval_rows, results_table, write_results_table, write_summary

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


# ---- (b) a finite policy that slackens a cable: terminated in the metrics, the table and C1 ----------
@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """Metric CSVs: open loop, a 'linear' policy saturated at +1 with a 10 mm action bound (a cable goes
    slack within a few cycles), and 'circular' / 'combined' = the eq. 14 behaviour ceiling (finite)."""
    d = tmp_path_factory.mktemp("honest")
    cfg = load_config(CFG)
    hard = copy.deepcopy(cfg)
    hard["mdp"]["action_bound_m"] = 0.01
    runs = {
        "open_loop": evaluate(cfg, "open_loop", None, "open_loop", 0)[0],
        "drl_linear_seed0": evaluate(hard, "drl", str(_policy(d / "sat", 20.0)), "linear", 0)[0],
    }
    bm = evaluate(cfg, "behaviour_max", None, "behaviour_max", 0)[0]
    for label in ("circular", "combined"):
        runs[f"drl_{label}_seed0"] = [{**r, "label": label} for r in bm]
    for name, rows in runs.items():
        write_rows(rows, d / f"{name}.csv")
    return d, runs


def test_terminated_episode_metrics_are_a_failure(evaluated):
    _, runs = evaluated
    for r in runs["drl_linear_seed0"]:
        assert r["terminated"] is True and "slack cable" in r["reason"]
        assert all(math.isnan(r[m]) for m in ERROR_METRICS) and math.isnan(r["return"])
    for r in runs["open_loop"]:
        assert r["terminated"] is False and r["reason"] == "" and 1.0 < r["rms_mm"] < 50.0


def test_results_table_and_c1_name_the_termination(evaluated, tmp_path):
    d, runs = evaluated
    cells = results_table(load_eval_rows(sorted(d.glob("*.csv"))))
    by = {(c.controller, c.kind, c.metric): c for c in cells}
    lin = by[("linear", "linear", "rms_mm")]
    assert (lin.terminated, lin.n_episodes, lin.n_seeds) == (1, 1, 0) and math.isnan(lin.mean)
    assert lin.text() == "failed (1/1 terminated)"
    ol = by[("open_loop", "linear", "rms_mm")]
    assert ol.terminated == 0 and ol.mean == pytest.approx(runs["open_loop"][0]["rms_mm"], rel=1e-5)
    write_results_table(cells, tmp_path / "r.csv", tmp_path / "r.md")
    rows = list(csv.DictReader(open(tmp_path / "r.csv")))
    got = {(r["controller"], r["kind"]): r["terminated"] for r in rows}
    assert got[("linear", "linear")] == got[("linear", "circular")] == "1/1"
    assert got[("open_loop", "linear")] == got[("circular", "circular")] == "0/1"
    assert all(r["mean"] == "nan" for r in rows if r["controller"] == "linear")
    md = (tmp_path / "r.md").read_text()
    assert "| linear | 0 | 2/2 | failed (1/1 terminated) |" in md and "| open_loop | 1 | 0/2 |" in md

    c1 = claim_c1(cells)
    assert c1.verdict == "NOT REPRODUCED"
    ok = {n: o for n, o, _ in c1.checks}
    lin_lin, lin_circ = "linear on linear 1/1: seed 0 linear_val_00: slack cable", "linear on circular 1/1"
    assert set(c1.terminated) == {
        "(a) linear policy on linear",  # the linear policy is evidence, or the linear kind's specialist
        "(b) linear policy on circular",
        "(b) circular policy on linear",
        "(c) combined policy on linear",
    }
    assert all(not ok[n] for n in c1.terminated) and c1.terminated[
        "(b) linear policy on circular"
    ].startswith(lin_circ)
    assert c1.terminated["(a) linear policy on linear"].startswith(lin_lin)
    assert lin_lin in c1.terminated["(c) combined policy on linear"]
    write_summary(tmp_path / "s.md", cells, [c1])
    s = (tmp_path / "s.md").read_text()
    assert "| (a) linear policy on linear | FAIL (terminated: linear on linear 1/1: seed 0" in s
    assert "- simulation: 2 of 8 evaluation episodes terminated" in s


def test_mean_and_ci_leave_out_a_seed_with_a_terminated_episode(tmp_path):
    """Seeds 0-2 of one policy; seed 1 terminated with a (partial, tiny) value: the mean and CI are those of
    seeds 0 and 2 alone, the cell counts 1/3, and an all-terminated row has no numbers."""
    header = ["label", "seed", "kind", "trajectory", "terminated", "reason", "rms_mm", "end_mm", "max_mm"]
    paths = []
    for s, v, term in ((0, 5.0, 0), (1, 0.1, 1), (2, 6.0, 0)):
        reason = "slack cable 2 at t = 0.5 s" if term else ""
        paths.append(tmp_path / f"p{s}.csv")
        with open(paths[-1], "w", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerows([header, ["linear", s, "linear", "linear_val_00", term, reason, v, v, v]])
    (c,) = results_table(load_eval_rows(paths), metrics=("rms_mm",))
    assert (c.n_seeds, c.mean, c.terminated, c.n_episodes) == (2, 5.5, 1, 3)
    assert c.ci95 == pytest.approx(12.706204736174698 * np.std([5.0, 6.0], ddof=1) / math.sqrt(2))
    assert c.text().endswith("(1/3 terminated)") and c.reasons == (
        "seed 1 linear_val_00: slack cable 2 at t = 0.5 s",
    )
    (f,) = results_table([r for r in load_eval_rows(paths) if r["terminated"]], metrics=("rms_mm",))
    assert f.text() == "failed (1/1 terminated)" and math.isnan(f.lo) and math.isnan(f.hi)


def test_baseline_compare_tolerates_only_an_all_zero_terminated_column(tmp_path):
    base, run = tmp_path / "base" / "tables", tmp_path / "run" / "tables"
    base.mkdir(parents=True), run.mkdir(parents=True)
    (base / "t.csv").write_text("controller,mean\nopen_loop,6.7693\ndrl,0.5\n")
    (run / "t.csv").write_text("controller,mean,terminated\nopen_loop,6.7693,0/1\ndrl,0.5,0/3\n")
    assert check(run.parent, base.parent, tmp_path / "d").ok
    (run / "t.csv").write_text("controller,mean,terminated\nopen_loop,6.7693,0/1\ndrl,nan,3/3\n")
    rep = check(run.parent, base.parent, tmp_path / "d")
    assert rep.failures == [
        "tables/t.csv: line 3 column terminated: 3/3 episodes terminated (baseline: none)"
    ]


# ---- (c) the lab: a non-finite action stops the loop unwritten; a terminated run fails C2 / C3 --------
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
            loop = LiveLoop(
                link,
                policy,
                clock=clock,
                policy_time_s=5e-4,
                plc_cycle0=0,
                observation=plant_observation(),
            )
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
    prov = tmp_path / "metrics.prov.json"
    argv = [
        "lab",
        "evaluate",
        "--config",
        CFG,
        "--controller",
        "drl",
        "--policy",
        str(pol),
        "--out",
        str(out),
    ]
    rc = cli([*argv, "--prov", str(prov)])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert rc != 0 and not (out / "metrics.json").exists() and not prov.exists()
    assert "the policy loop stopped: cycle 0" in err and str(pol / "policy.safetensors") in err


def _lab(controller: str, seed: int, end: float, rms: float, reason: str = "") -> dict:
    m = {"controller": controller, "seed": seed, "terminated": bool(reason), "reason": reason}
    m.update({"end_mm": end, "rms_mm": rms, **{f"end_{a}_mm": end / np.sqrt(3) for a in "xyz"}})
    m.update({f"est_{e}_rms_{a}_mm": 1.0 + (e == "fk") for e in ("command", "drl", "fk") for a in "xyz"})
    return m


def test_lab_table_and_claims_with_a_terminated_drl_run(tmp_path):
    from cdprl.lab.claims import (
        claim_c2,
        claim_c3,
        lab_markdown,
        lab_table,
        load_lab_metrics,
        write_lab_table,
    )

    rows = [
        _lab(c, s, e + 0.1 * s, r + 0.1 * s)
        for c, e, r in (("open_loop", 15, 10), ("open_loop_tension", 13, 9))
        for s in (0, 1, 2)
    ]
    drl = [
        _lab("drl", 0, 8.0, 6.0),
        _lab("drl", 1, 8.2, 6.2),
        _lab("drl", 2, 0.5, 0.4, "policy loop stopped"),
    ]
    paths = []
    for i, m in enumerate(rows + drl):
        paths.append(tmp_path / f"{i}.json")
        paths[-1].write_text(json.dumps(m))
    cells = lab_table(load_lab_metrics(paths))
    by = {(c.controller, c.metric): c for c in cells}
    d = by[("drl", "end_mm")]
    assert (d.n_seeds, d.terminated, d.n_episodes) == (2, 1, 3) and d.mean == pytest.approx(8.1)
    assert d.text().endswith("(1/3 terminated)")
    c2, c3 = claim_c2(cells), claim_c3(cells)
    assert c2.verdict == c3.verdict == "NOT REPRODUCED"
    assert len(c2.terminated) == len(c2.checks) == 4 and len(c3.terminated) == 4  # 3 axes + the gate
    assert all("drl on test_line 1/3: seed 2: policy loop stopped" in t for t in c2.terminated.values())
    ok = claim_c2(lab_table(load_lab_metrics(paths[:-1])))  # the same runs without the terminated one
    assert ok.verdict == "REPRODUCED" and not ok.terminated
    write_lab_table(cells, tmp_path / "lab.csv", tmp_path / "lab.md")
    table = list(csv.DictReader(open(tmp_path / "lab.csv")))
    assert {r["terminated"] for r in table if r["controller"] == "drl"} == {"1/3"}
    assert {r["terminated"] for r in table if r["controller"] == "open_loop"} == {"0/3"}
    failed = lab_table([*rows, *(_lab("drl", s, 0.5, 0.4, "slack cable 1") for s in (0, 1))])
    md = "\n".join(lab_markdown(failed))
    assert "| drl | 2/2 | failed (2/2 terminated) |" in md
    lacking = tmp_path / "old.json"
    lacking.write_text(json.dumps({k: v for k, v in drl[0].items() if k != "terminated"}))
    with pytest.raises(CdprlError, match=r"old.json: test-line metrics lack \['terminated'\]"):
        load_lab_metrics([lacking])
