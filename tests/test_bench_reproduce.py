"""cdprl bench reproduce: the scheduler, the GEMM FLOP count of one IQL update, the DAG parser, the JSON."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from cdprl.bench.reproduce import gemm_flops, iql_step_gemms, makespan, mlp_gemms, parse_dag
from cdprl.errors import CdprlError

ROOT = Path(__file__).resolve().parents[1]


def test_fork_join_makespan_closed_form():
    # source (1 s) -> k jobs of d s -> sink (2 s): 1 + ceil(k / N) d + 2 on N cores
    for k, d, cores in ((5, 3.0, 2), (6, 3.0, 2), (7, 1.5, 3), (4, 2.0, 8)):
        dur = {"s": 1.0, "t": 2.0, **{f"j{i}": d for i in range(k)}}
        deps = {"t": {f"j{i}" for i in range(k)}, **{f"j{i}": {"s"} for i in range(k)}}
        assert makespan(dur, deps, cores) == pytest.approx(1 + math.ceil(k / cores) * d + 2)


def test_critical_chain_first():
    # chain a(1) -> b(4) and independent c(3), d(2) on 2 cores: the chain starts first, so the makespan is
    # the chain's 5 s (c and d share the other core), not the 6 s of starting c and d before a
    dur = {"a": 1.0, "b": 4.0, "c": 3.0, "d": 2.0}
    assert makespan(dur, {"b": {"a"}}, 2) == pytest.approx(5.0)


def test_one_core_is_the_serial_sum_and_many_cores_the_longest_chain():
    dur = {str(i): float(1 + (i * 7) % 5) for i in range(12)}
    deps = {str(i): {str((i - 1) // 2)} for i in range(1, 12)}  # a binary tree rooted at 0
    assert makespan(dur, deps, 1) == pytest.approx(sum(dur.values()))

    def path(i: int) -> float:  # root-to-i duration sum
        return dur[str(i)] + (path((i - 1) // 2) if i else 0.0)

    # as many cores as jobs: every job starts when its parent ends, the makespan is the heaviest path
    assert makespan(dur, deps, 12) == pytest.approx(max(path(i) for i in range(12)))


def test_cycle_and_bad_cores_raise():
    with pytest.raises(CdprlError, match="cycle"):
        makespan({"a": 1.0, "b": 1.0}, {"a": {"b"}, "b": {"a"}}, 2)
    with pytest.raises(CdprlError, match="cores"):
        makespan({"a": 1.0}, {}, 0)


def test_mlp_gemm_flops_hand_count():
    # MLP 2 -> 4 -> 1, batch 3, one member. Forward: 2*3*2*4 + 2*3*4*1 = 48 + 24 = 72.
    # Backward: weight grads 48 + 24, input grad of the second layer only 24 -> 96.
    assert gemm_flops(mlp_gemms([2, 4, 1], 3, 1, False, 1.0)) == 72
    assert gemm_flops(mlp_gemms([2, 4, 1], 3, 1, True, 1.0)) == 72 + 96
    assert gemm_flops(mlp_gemms([2, 4, 1], 3, 2, False, 0.5)) == 72


def test_iql_update_flops_hand_count():
    # obs 2 (critic and actor read all), act 1, hidden (4,), batch 3, policy every step, jax order.
    # Q sizes 3-4-1, V 2-4-1, actor 2-4-1. Per-layer products b*i*o: Q 36, 12; V 24, 12.
    q_fwd = 2 * 2 * (36 + 12)  # twin (2 members)
    q_train = q_fwd + 2 * 2 * (36 + 12 + 12)  # + weight grads both layers + input grad of layer 2
    v_fwd = 2 * (24 + 12)
    v_train = v_fwd + 2 * (24 + 12 + 12)
    actor_train = v_train  # same sizes 2-4-1
    v_fwd_2b = 2 * v_fwd  # [V(s); V(s')] on 6 rows
    hand = q_fwd + v_train + v_fwd_2b + actor_train + q_train
    g = iql_step_gemms(2, 2, 1, (4,), (4,), 3, 1, "jax")
    assert gemm_flops(g) == pytest.approx(hand)
    # policy every 3rd step: actor and the doubled V forward weighted 1/3, a plain V(s') forward 2/3
    g3 = iql_step_gemms(2, 2, 1, (4,), (4,), 3, 3, "jax")
    hand3 = q_fwd + v_train + q_train + (v_fwd_2b + actor_train) / 3 + v_fwd * 2 / 3
    assert gemm_flops(g3) == pytest.approx(hand3)
    # rlkit order: V(s') every step on batch rows
    g_r = iql_step_gemms(2, 2, 1, (4,), (4,), 3, 1, "rlkit")
    assert gemm_flops(g_r) == pytest.approx(q_fwd + v_train + v_fwd + actor_train + q_train)


def test_paper_update_flops_match_bench_iql():
    # the paper's sim update (obs 30, act 3, 2 x 256, batch 512, policy every 3rd step): the count of
    # cdprl.bench.iql._gemm_cap (actor on all 30 columns there)
    from cdprl.bench.iql import _gemm_cap

    gflop, _ = _gemm_cap(30, 3)
    g = iql_step_gemms(30, 30, 3, (256, 256), (256, 256), 512, 3, "jax")
    assert gemm_flops(g) / 1e9 == pytest.approx(gflop, rel=1e-12)


def test_parse_dag():
    dot = "\n".join(
        [
            "digraph snakemake_dag {",
            '    0[label = "all", color = "0.00 0.6 0.85", style="rounded"];',
            '    1[label = "collect_shard\\nkind: linear\\nshard: 0", color = "0.02 0.6 0.85"];',
            '    2[label = "sim_dataset\\ndataset: linear", color = "0.5 0.6 0.85"];',
            "    1 -> 2",
            "    2 -> 0",
            "}",
        ]
    )
    jobs = parse_dag(dot)
    assert jobs["1"].rule == "collect_shard" and jobs["1"].wildcards == {"kind": "linear", "shard": "0"}
    assert jobs["2"].deps == {"1"} and jobs["0"].deps == {"2"} and jobs["1"].deps == set()
    with pytest.raises(CdprlError, match="no job nodes"):
        parse_dag("digraph {}")


def test_workflow_dag_of_the_paper_config():
    from cdprl.bench.reproduce import workflow_dag

    jobs = workflow_dag(ROOT, "config/config.yaml")
    rules = [j.rule for j in jobs.values()]
    # 3 policies x 5 seeds simulation trainings, 5 experiment trainings, 4 + 4 collection shards
    assert rules.count("train_sim") == 15 and rules.count("train_experiment") == 5
    assert rules.count("collect_shard") == 8
    # every training needs its dataset; the combined dataset needs all 8 shards
    for j in jobs.values():
        if j.rule == "train_sim":
            assert {jobs[d].rule for d in j.deps} >= {"sim_dataset"}
        if j.rule == "sim_dataset" and j.wildcards["dataset"] == "combined":
            assert sum(jobs[d].rule == "collect_shard" for d in j.deps) == 8


@pytest.mark.slow
def test_json_keys():
    out = subprocess.run(
        [sys.executable, "-m", "cdprl.cli", "bench", "reproduce", "--json", "--quick", "--cores", "1"],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    res = json.loads(out.stdout.strip().splitlines()[-1])
    for k in ("projected_wall_s", "compute_bound_s", "serial_core_s", "stages", "rates", "cores"):
        assert k in res
    assert res["cores"] == 1
    # one core: the makespan is the serial sum of the jobs (rounding to 4 significant digits)
    assert res["projected_wall_s"] == pytest.approx(res["serial_core_s"], rel=1e-3)
    assert sum(st["jobs"] for st in res["stages"].values()) == res["jobs"]
    for st in res["stages"].values():
        assert {"jobs", "core_s", "core_s_per_job", "projected_wall_s_alone"} <= set(st)


def test_time_left_counts_a_finished_training_as_its_replay_and_a_carried_one_by_its_epochs(tmp_path):
    """left_by_record: a finished training costs one replayed epoch, one carried at epoch 6 of 10 the
    replay and 4 epochs; others keep their cost (hand-computed at 100 steps/s, 200 steps per epoch)."""
    from cdprl.bench.reproduce import Job, left_by_record

    cfg = {"iql": {"epochs": 10, "steps_per_epoch": 200}}
    m = {"job_start_s": 1.0, "iql": {"sim": {"steps_per_s": 100.0}, "experiment": {"steps_per_s": 50.0}}}
    jobs = {
        "a": Job("a", "train_sim", {"policy": "linear", "seed": "0"}),
        "b": Job("b", "train_sim", {"policy": "linear", "seed": "1"}),
        "c": Job("c", "train_experiment", {"seed": "0"}),
        "d": Job("d", "eval_policy", {}),
    }
    cost = {"a": 21.0, "b": 21.0, "c": 41.0, "d": 5.0}
    trainings = {
        "finished": ["sim/policies/linear/seed0"],
        "carried": {"lab/policies/experiment/seed0": {"epoch": 6}},
    }
    (tmp_path / "record.json").write_text(json.dumps({"format": "cdprl-record-2", "trainings": trainings}))
    left, counts = left_by_record(cfg, jobs, cost, m, tmp_path)
    assert left == {"a": 1.0 + 2.0, "b": 21.0, "c": 1.0 + 5 * 4.0, "d": 5.0}
    assert counts == {"finished": 1, "carried": 1, "epochs_recorded": 16}
    with pytest.raises(CdprlError, match=r"no record\.json"):
        left_by_record(cfg, jobs, cost, m, tmp_path / "none")
