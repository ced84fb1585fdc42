"""Honest claims: a no-op, constant or NaN policy fails every claim about DRL (C1-C4, G) because each such
claim needs DRL to beat open loop (ratio below 1 with its 95 % CI); a terminated run is a failure in claim
G's reference too; a policy is scored only by the evaluator of its own domain and observation layout; and
the emulated lab runs the plant ``plant.mode`` names.

Every policy here is a real policy file (:func:`cdprl.policy.save_policy`) run through the real evaluators
on the CI profile, and the claims are decided from the files the tables stage reads."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import pytest
import torch

from cdprl import generalise as g
from cdprl.cli import main as cli
from cdprl.config import load_config
from cdprl.errors import CdprlError
from cdprl.evaluate import evaluate, write_rows
from cdprl.lab.claims import claim_c2, claim_c3, claim_c4, lab_table, load_lab_metrics
from cdprl.lab.testline import evaluate_testline
from cdprl.policy import save_policy
from cdprl.tables import claim_c1, load_eval_rows, results_table

pytestmark = pytest.mark.timeout(300)
CFG = "config/ci.yaml"
SIM_POLICIES = ("linear", "circular", "combined")
SEEDS = (0, 1)
FAILED = {"NOT REPRODUCED", "DOES NOT HOLD"}  # decided and not held: neither a pass nor "not evaluated"
OPEN_LOOP_END_MM = 15.406270587072706  # the test line under open loop on the elastic lab twin (CI profile)


def _policy(d: Path, bias: float, preset: str = "experiment", obs_dim: int = 30) -> Path:
    """A real policy file (obs_dim -> 8 -> 3) whose output is tanh(bias) whatever it observes: 0 = a no-op,
    0.5 = a constant compensation of 0.46 x the bound every cycle."""
    sd = {
        "net.layers.0.weight": torch.zeros(8, obs_dim),
        "net.layers.0.bias": torch.zeros(8),
        "net.layers.1.weight": torch.zeros(3, 8),
        "net.layers.1.bias": torch.full((3,), bias),
        "log_std": torch.zeros(3),
    }
    meta = {
        "architecture": {"obs_dim": obs_dim, "act_dim": 3, "hidden": [8]},
        "action_scale_m": 3e-4,
        "config": {"preset": preset, "seed": 0},
    }
    return save_policy(d, sd, torch.zeros(obs_dim), torch.ones(obs_dim), meta)


def _log(path: Path) -> Path:
    """A training log whose predicted return rises and is flat after a third (C4's (a) and (b) hold)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    q = [0.1, 0.5, 0.9, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    rows = [f"{e},{20 * e},0.1,0.2,0.3,{v},{v},{v},0.0" for e, v in enumerate(q, 1)]
    path.write_text(
        "epoch,steps,v_loss,q_loss,policy_loss,eval_q1,eval_q2,eval_q_mean,eval_v\n" + "\n".join(rows)
    )
    return path


@pytest.fixture(scope="module")
def cfg() -> dict:
    return load_config(CFG)


@pytest.fixture(scope="module")
def policies(tmp_path_factory) -> dict[str, dict[str, Path]]:
    """domain -> kind of garbage -> policy folder."""
    d = tmp_path_factory.mktemp("garbage")
    return {
        dom: {
            "zero": _policy(d / f"{dom}_zero", 0.0, dom),
            "constant": _policy(d / f"{dom}_constant", 0.5, dom),
        }
        for dom in ("sim", "experiment")
    }


@pytest.fixture(scope="module")
def sim_eval(cfg, policies, tmp_path_factory) -> dict[str, list[Path]]:
    """kind of garbage -> the evaluation CSVs of the tables stage: open loop and the tension form once, each
    simulation policy (linear, circular, combined) replaced by the garbage policy for two seeds."""
    d = tmp_path_factory.mktemp("sim_eval")
    base = []
    for ctl in ("open_loop", "open_loop_tension"):
        write_rows(evaluate(cfg, ctl, None, ctl, 0)[0], d / f"{ctl}.csv")
        base.append(d / f"{ctl}.csv")
    out = {}
    for kind, pol in policies["sim"].items():
        paths = list(base)
        for label in SIM_POLICIES:
            for s in SEEDS:
                paths.append(d / kind / f"drl_{label}_seed{s}.csv")
                paths[-1].parent.mkdir(exist_ok=True)
                write_rows(evaluate(cfg, "drl", str(pol), label, s)[0], paths[-1])
        out[kind] = paths
    return out


@pytest.fixture(scope="module")
def lab_eval(cfg, policies, tmp_path_factory) -> dict[str, list[Path]]:
    """kind of garbage -> the test-line metrics.json files: the baselines and the garbage experiment policy,
    two seeds each, through the emulated lab."""
    d = tmp_path_factory.mktemp("lab_eval")
    base = []
    for ctl in ("open_loop", "open_loop_tension"):
        for s in SEEDS:
            evaluate_testline(cfg, ctl, None, ctl, s, d / ctl / f"seed{s}")
            base.append(d / ctl / f"seed{s}" / "metrics.json")
    out = {}
    for kind, pol in policies["experiment"].items():
        out[kind] = list(base)
        for s in SEEDS:
            evaluate_testline(cfg, "drl", str(pol), "drl", s, d / kind / f"seed{s}")
            out[kind].append(d / kind / f"seed{s}" / "metrics.json")
    return out


@pytest.fixture(scope="module")
def gen_rows(cfg, policies) -> dict[str, list[dict]]:
    """kind of garbage -> generalisation rows: the open-loop baseline and the garbage policies on the CI
    profile's held-out lab and simulation lines at both payloads."""
    hull = {"gen_lab_1": False, "gen_line_1": False}
    base = g.run_sim(cfg, "open_loop", None, None, 0, hull) + g.run_lab(cfg, "open_loop", None, 0, hull=hull)
    out = {}
    for kind in ("zero", "constant"):
        rows = list(base)
        for s in SEEDS:
            for label in SIM_POLICIES:
                rows += g.run_sim(cfg, "drl", str(policies["sim"][kind]), label, s, hull)
            rows += g.run_lab(cfg, "drl", str(policies["experiment"][kind]), s, None, "experiment", hull)
        out[kind] = rows
    return out


# ---- item 8: a no-op, constant or NaN policy fails every claim about DRL ----------------------------
def test_a_zero_output_policy_scores_as_open_loop(cfg, sim_eval, lab_eval):
    """The no-op is a no-op: its rows are open loop's, so any claim it passed would be a claim open loop
    passes against itself."""
    rows = load_eval_rows(sim_eval["zero"])
    ol = {r["trajectory"]: r["end_mm"] for r in rows if r["label"] == "open_loop"}
    drl = [r for r in rows if r["label"] in SIM_POLICIES and r["seed"] == 0]
    assert drl and all(r["end_mm"] == pytest.approx(ol[r["trajectory"]], rel=1e-6) for r in drl)
    lab = {(m["controller"], m["seed"]): m for m in load_lab_metrics(lab_eval["zero"])}
    for s in SEEDS:
        assert lab[("drl", s)]["end_mm"] == pytest.approx(lab[("open_loop", s)]["end_mm"], rel=1e-6)


@pytest.mark.parametrize("kind", ["zero", "constant"])
def test_c1_fails_on_garbage_policies(sim_eval, kind):
    c1 = claim_c1(results_table(load_eval_rows(sim_eval[kind])))
    assert c1.verdict == "NOT REPRODUCED", c1.checks
    ok = {n: o for n, o, _ in c1.checks}
    for k in ("linear", "circular"):  # every DRL policy of the claim must beat open loop on its kind
        assert not ok[f"(a) {k} policy on {k}"] and not ok[f"(d) combined policy beats open loop on {k}"]


@pytest.mark.parametrize("kind", ["zero", "constant"])
def test_c2_c3_c4_fail_on_garbage_policies(lab_eval, tmp_path, kind):
    cells = lab_table(load_lab_metrics(lab_eval[kind]))
    c2, c3 = claim_c2(cells), claim_c3(cells)
    assert c2.verdict == "NOT REPRODUCED" and not any(ok for _, ok, _ in c2.checks)
    assert c3.verdict == "NOT REPRODUCED"
    gate = {n: ok for n, ok, _ in c3.checks}["DRL beats open loop, end_mm"]
    assert gate is False  # the estimate of a policy that compensates nothing proves nothing
    logs = [_log(tmp_path / f"seed{s}" / "log.csv") for s in SEEDS]
    assert claim_c4(logs).verdict == "REPRODUCED"  # the curve alone: rises, then flat
    c4 = claim_c4(logs, cells=cells)
    assert c4.verdict == "NOT REPRODUCED"
    assert {n: ok for n, ok, _ in c4.checks} == {
        "(a) rises": True,
        "(b) flat after E/3": True,
        "DRL beats open loop, end_mm": False,
    }


@pytest.mark.parametrize("kind", ["zero", "constant"])
def test_claim_g_fails_on_garbage_policies(sim_eval, lab_eval, gen_rows, kind):
    """The issue's case: with every policy a no-op, each held-out ratio equals the reference ratio (1.0)
    and G read HOLDS; a DRL controller must beat open loop on the held-out set (ratio's 95 % upper bound
    below 1)."""
    claim, md = g.claim_g(
        gen_rows[kind], load_eval_rows(sim_eval[kind]), load_lab_metrics(lab_eval[kind]), margin=0.1
    )
    assert claim.verdict == "DOES NOT HOLD", claim.checks
    names = {n for n, *_ in claim.checks}
    assert names == {"lab: drl_experiment", *(f"sim: drl_{p}" for p in SIM_POLICIES)}
    assert not any(ok for _, ok, _ in claim.checks)
    assert all("upper 95 %" in numbers for *_, numbers in claim.checks)
    if kind == "zero":  # every ratio is open loop's own, 1 up to sensor noise of other seeds
        ratios = [float(line.split("|")[4]) for line in md if line.startswith("| ") and "drl_" in line]
        assert len(ratios) == 4 and all(abs(r - 1) < 0.02 for r in ratios), md


def test_every_drl_claim_fails_in_the_summary_of_garbage_policies(
    sim_eval, lab_eval, gen_rows, policies, tmp_path, capsys
):
    """``cdprl figures tables`` over the no-op run's files: C1-C3 and G fail (C4's gate is decided on the
    test-line cells given to :func:`claim_c4`, test above)."""
    gen = tmp_path / "generalisation.csv"
    g.write_table(gen_rows["zero"], gen)
    sidecars = [str(policies["sim"]["zero"] / "policy.json")]
    logs = [str(_log(tmp_path / "logs" / f"seed{s}" / "log.csv")) for s in SEEDS]
    argv = ["figures", "tables", "--eval", *map(str, sim_eval["zero"]), "--sidecars", *sidecars]
    argv += ["--lab-metrics", *map(str, lab_eval["zero"]), "--lab-logs", *logs]
    argv += ["--generalisation", str(gen), "--outdir", str(tmp_path / "tables"), "--summary"]
    assert cli([*argv, str(tmp_path / "summary.md")]) == 0
    verdicts = dict(line.split(": ", 1) for line in capsys.readouterr().out.splitlines() if ": " in line)
    assert verdicts["C1"] in FAILED and verdicts["C2"] in FAILED and verdicts["C3"] in FAILED
    assert verdicts["G"] == "DOES NOT HOLD"
    summary = (tmp_path / "summary.md").read_text()
    assert "Claim G: **DOES NOT HOLD**" in summary and "Claim G: **HOLDS**" not in summary


def test_nan_numbers_fail_every_claim(sim_eval, lab_eval, gen_rows, tmp_path):
    """A NaN policy never reaches the tables (evaluation stops with one line, tests/test_eval_honesty.py);
    NaN numbers that did reach them unflagged fail every check instead of passing one."""
    rows = load_eval_rows(sim_eval["zero"])
    nan_rows = [
        {**r, "end_mm": math.nan, "rms_mm": math.nan} if r["label"] in SIM_POLICIES else r for r in rows
    ]
    assert claim_c1(results_table(nan_rows)).verdict == "NOT REPRODUCED"
    metrics = load_lab_metrics(lab_eval["zero"])
    nan_lab = [
        {**m, **{k: math.nan for k in m if k.endswith("_mm")}} if m["controller"] == "drl" else m
        for m in metrics
    ]
    cells = lab_table(nan_lab)
    assert claim_c2(cells).verdict == claim_c3(cells).verdict == "NOT REPRODUCED"
    assert claim_c4([_log(tmp_path / "log.csv")], cells=cells).verdict == "NOT REPRODUCED"
    gen = [{**r, "end_mm": math.nan} if r["controller"] == "drl" else r for r in gen_rows["zero"]]
    assert g.claim_g(gen, nan_rows, nan_lab)[0].verdict == "DOES NOT HOLD"


def test_claim_g_reference_counts_a_terminated_test_line_run_as_a_failure():
    """A DRL test-line run that terminated (a failed match, scored at 54 mm) is not averaged into the
    reference: it fails DRL's check, naming it, instead of inflating the reference ratio."""
    gen = [
        g._row("lab", "open_loop", None, 0, "a", 0.0, 1, {"end_mm": 10.0, "rms_mm": 1, "max_mm": 1}, False),
        *(
            g._row("lab", "drl", "experiment", s, "a", 0.0, 1, {"end_mm": e, "rms_mm": 1, "max_mm": 1}, False)
            for s, e in ((0, 9.0), (1, 9.1))
        ),
    ]
    lab = [
        {"controller": "open_loop", "seed": 0, "end_mm": 15.0, "terminated": False, "reason": ""},
        {"controller": "drl", "seed": 0, "end_mm": 8.0, "terminated": False, "reason": ""},
        {
            "controller": "drl",
            "seed": 1,
            "end_mm": 54.0,
            "terminated": True,
            "reason": "timeline match failed",
        },
    ]
    claim, md = g.claim_g(gen, [], lab)
    ((name, ok, numbers),) = claim.checks
    assert name == "lab: drl_experiment" and not ok and claim.verdict == "DOES NOT HOLD"
    assert "1/2 test line runs terminated" in numbers
    assert "timeline match failed" in claim.terminated[name]
    assert any(
        line.startswith("| lab | drl_experiment | 9.05 | 0.905 | 0/2 | 8 | 0.533 | test line |")
        for line in md
    )
    finished = g.claim_g(gen, [], lab[:2])[
        0
    ]  # the same without the terminated run: 0.905 <= 0.533 + 0.1 fails
    assert finished.verdict == "DOES NOT HOLD" and not finished.terminated
    better = [{**r, "end_mm": 5.0} if r["controller"] == "drl" else r for r in gen]
    held = g.claim_g(better, [], lab[:2])[0]  # 0.5: beats open loop and within 0.533 + 0.1
    assert held.verdict == "HOLDS", held.checks


# ---- item 9: a policy is scored only in its own domain and observation layout -----------------------
def test_lab_evaluate_refuses_a_simulation_policy(policies, tmp_path, capsys):
    pol = policies["sim"]["zero"]
    argv = ["lab", "evaluate", "--config", CFG, "--controller", "drl", "--policy", str(pol)]
    rc = cli([*argv, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and not (tmp_path / "out" / "metrics.json").exists()
    assert f"{pol / 'policy.json'}: a simulation policy (config.preset 'sim')" in err[0]
    assert "lab evaluate" in err[0] and "experiment" in err[0]


def test_evaluate_refuses_an_experiment_policy(policies, tmp_path, capsys):
    pol = policies["experiment"]["zero"]
    argv = ["evaluate", "--config", CFG, "--controller", "drl", "--policy", str(pol)]
    rc = cli([*argv, "--out", str(tmp_path / "m.csv"), "--series", str(tmp_path / "s.npz")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and not (tmp_path / "m.csv").exists()
    assert f"{pol / 'policy.json'}: an experiment policy (config.preset 'experiment')" in err[0]
    assert "cdprl evaluate" in err[0]


def test_generalise_branches_refuse_the_other_domain(cfg, policies):
    hull = {"gen_lab_1": False, "gen_line_1": False}
    with pytest.raises(CdprlError, match=r"experiment_zero/policy.json: an experiment policy"):
        g.run_sim(cfg, "drl", str(policies["experiment"]["zero"]), "linear", 0, hull)
    with pytest.raises(CdprlError, match=r"policy.json: a simulation policy .*lab evaluate"):
        g.run_lab(cfg, "drl", str(policies["sim"]["zero"]), 0, None, "experiment", hull)


@pytest.mark.parametrize("evaluator", ["sim", "lab"])
def test_a_policy_of_another_observation_layout_is_refused_up_front(cfg, tmp_path, evaluator):
    pol = _policy(tmp_path / "wide", 0.0, "custom", obs_dim=33)
    msg = rf"{pol / 'policy.json'}: architecture.obs_dim 33, but .* observation has 30 values"
    with pytest.raises(CdprlError, match=msg):
        if evaluator == "sim":
            evaluate(cfg, "drl", str(pol), "x", 0)
        else:
            evaluate_testline(cfg, "drl", str(pol), "drl", 0, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_policy_without_a_preset_takes_its_dataset_domain(cfg, tmp_path):
    """No preset (a d3rlpy policy records none): the domain is the recorded dataset's kind when the file
    the sidecar names is that dataset (same content hash); a policy whose domain cannot be derived is
    scored by either evaluator."""
    from cdprl.dataset import synthetic_dataset, write_dataset

    arrays, infos, attrs = synthetic_dataset(n_episodes=2, steps=5)
    attrs = {**attrs, "config": {**(attrs.get("config") or {}), "kind": "experiment"}}
    ds = tmp_path / "lab.h5"
    digest = write_dataset(ds, arrays, infos, attrs)
    pol = _policy(tmp_path / "d3", 0.0, "custom")
    side = json.loads((pol / "policy.json").read_text())
    side["dataset"] = {"path": str(ds), "content_hash": str(digest), "n": 10}
    (pol / "policy.json").write_text(json.dumps(side))
    with pytest.raises(CdprlError, match=r"an experiment policy \(dataset kind experiment\)"):
        evaluate(cfg, "drl", str(pol), "x", 0)
    side["dataset"]["content_hash"] = "0" * 64  # another dataset now lies there: no domain derived
    (pol / "policy.json").write_text(json.dumps(side))
    assert len(evaluate(cfg, "drl", str(pol), "x", 0)[0]) == 2


# ---- item 14: the emulated lab runs the plant plant.mode names ---------------------------------------
def _flexible(cfg: dict) -> dict:
    out = copy.deepcopy(cfg)
    out["plant"]["mode"] = "flexible"
    return out


def test_the_test_line_runs_on_the_configured_plant(cfg, tmp_path):
    elastic = evaluate_testline(cfg, "open_loop", None, "open_loop", 0, tmp_path / "elastic")
    assert elastic["end_mm"] == pytest.approx(OPEN_LOOP_END_MM, rel=1e-12)  # the elastic twin unchanged
    flexible = evaluate_testline(_flexible(cfg), "open_loop", None, "open_loop", 0, tmp_path / "flexible")
    assert not flexible["terminated"]
    assert abs(flexible["end_mm"] - elastic["end_mm"]) > 1e-3  # ANCF cables: another plant
    assert abs(flexible["end_mm"] - elastic["end_mm"]) < 1.0  # of the same robot (design §5: < 0.3 mm)


def test_lab_recordings_run_on_the_configured_plant(cfg, tmp_path):
    from cdprl.lab.record import record_shard

    one = copy.deepcopy(cfg)
    one["collect"]["experiment"]["repeats"] = 1
    for name, c in (("elastic", one), ("flexible", _flexible(one))):
        record_shard(c, tmp_path / name, 0, 2, progress=False)  # exp_path_1 only
    logs = {
        n: (tmp_path / n / "exp_path_1_r000" / "policy_loop.csv").read_text() for n in ("elastic", "flexible")
    }
    assert logs["elastic"] != logs["flexible"]  # the encoder lengths and tensions the policy observed


def test_an_unknown_plant_mode_is_refused_by_the_lab_twin(cfg, tmp_path):
    """A mode the lab twin has no plant for is one line naming the key, never the elastic plant."""
    bad = copy.deepcopy(cfg)
    bad["plant"]["mode"] = "rigid"
    with pytest.raises(CdprlError, match=r"plant.mode 'rigid': unknown"):
        evaluate_testline(bad, "open_loop", None, "open_loop", 0, tmp_path / "out")
    assert not (tmp_path / "out").exists()
