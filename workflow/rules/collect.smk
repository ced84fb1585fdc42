# Stage "collect": behaviour-policy rollouts (eq. 14) in shards, merged into the offline-RL datasets.


rule collect_shard:
    input:
        robots=robot_files(),
        src=code("cdprl.commands.collect"),
        lock=LOCK,
    output:
        f"{OUT}/sim/shards/{{kind}}_{{shard}}.h5",
    log:
        f"{OUT}/logs/collect/{{kind}}_{{shard}}.log",
    benchmark:
        f"{OUT}/benchmarks/collect/{{kind}}_{{shard}}.tsv"
    wildcard_constraints:
        kind="linear|circular",
        shard=r"\d+",
    conda:
        CONDA_ENV
    params:
        cfg=cfg_json("robot", "plant", "mdp", "collect", "trajectories"),
        shards=lambda wc: config["collect"][wc.kind]["shards"],
    shell:
        "cdprl collect --config {params.cfg:q} --kind {wildcards.kind} --shard {wildcards.shard} "
        "--shards {params.shards} --out {output:q} > {log:q} 2>&1"


rule sim_dataset:
    input:
        shards=dataset_shards,
        src=code("cdprl.commands.collect"),
    output:
        f"{OUT}/sim/datasets/{{dataset}}.h5",
    log:
        f"{OUT}/logs/collect/{{dataset}}_dataset.log",
    benchmark:
        f"{OUT}/benchmarks/collect/{{dataset}}_dataset.tsv"
    wildcard_constraints:
        dataset="linear|circular|combined",
    conda:
        CONDA_ENV
    shell:
        "cdprl collect --finalise {input.shards:q} --transform unit --out {output:q} > {log:q} 2>&1"
