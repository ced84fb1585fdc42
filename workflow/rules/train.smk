# Stage "train": IQL on the simulation datasets, one job per (policy, seed) (paper §3.5, Table 1).
# A job ended mid-training resumes at its last epoch when rerun (cdprl train --resume-if-compatible: the
# checkpoint must be this run's, same config but epochs and same dataset; another run's is removed first).


rule train_sim:
    input:
        dataset=lambda wc: f"{OUT}/sim/datasets/{policy_dataset(wc.policy)}.h5",
        src=code("cdprl.commands.train"),
        lock=LOCK,
    output:
        policy=f"{OUT}/sim/policies/{{policy}}/seed{{seed}}/policy.safetensors",
        sidecar=f"{OUT}/sim/policies/{{policy}}/seed{{seed}}/policy.json",
        log_csv=f"{OUT}/sim/policies/{{policy}}/seed{{seed}}/log.csv",
        prov=f"{OUT}/sim/policies/{{policy}}/seed{{seed}}/policy.prov.json",
    log:
        f"{OUT}/logs/train/{{policy}}_seed{{seed}}.log",
    benchmark:
        f"{OUT}/benchmarks/train/{{policy}}_seed{{seed}}.tsv"
    wildcard_constraints:
        seed=r"\d+",
    conda:
        CONDA_ENV
    threads: 1
    params:
        sets=lambda wc: iql_sets("sim", int(wc.seed)),
        outdir=lambda wc, output: os.path.dirname(output.policy),
        adopt=lambda wc, output: adopt_arg(os.path.dirname(output.policy)),
    shell:
        "cdprl train --dataset {input.dataset:q} --preset sim --out {params.outdir:q} {params.sets} "
        "--resume-if-compatible {params.adopt} --no-progress --prov {output.prov:q} > {log:q} 2>&1"
