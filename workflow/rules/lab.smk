# Stage "lab" (paper §4): behaviour episodes through the PLC adapter (emulated lab over loopback ADS, or a
# real lab's exports in lab.replay_dir), timeline matching into the experiment dataset, the experiment
# policy (our IQL, or d3rlpy's IQL / TD3+BC / CQL: iql.experiment.learner), and the test line under open
# loop, open loop + tension form and DRL through the same link.


rule lab_record:
    input:
        robots=robot_files(),
        src=code("cdprl.commands.lab:_record,_config"),
        lock=LOCK,
    output:
        directory(f"{OUT}/lab/{{recset}}/shard{{shard}}"),
    log:
        f"{OUT}/logs/lab/{{recset}}_shard{{shard}}.log",
    benchmark:
        f"{OUT}/benchmarks/lab/{{recset}}_shard{{shard}}.tsv"
    wildcard_constraints:
        recset="recordings|recordings_noadj",
        shard=r"\d+",
    conda:
        CONDA_ENV
    params:
        cfg=lambda wc: lab_cfg_json(wc.recset),
        shards=lambda wc: lab_shards(wc.recset),
        adjust=lambda wc: (
            "--set-timing-adjustment false" if wc.recset == "recordings_noadj" else ""
        ),
    shell:
        "cdprl lab record --config {params.cfg:q} --out {output:q} --shard {wildcards.shard} "
        "--shards {params.shards} {params.adjust} --no-progress > {log:q} 2>&1"


rule lab_dataset:
    input:
        recordings=lab_recordings(),
        src=code("cdprl.commands.lab:_dataset,_config"),
    output:
        dataset=f"{OUT}/lab/dataset.h5",
        report=f"{OUT}/lab/match_report.csv",
    log:
        f"{OUT}/logs/lab/dataset.log",
    benchmark:
        f"{OUT}/benchmarks/lab/dataset.tsv"
    conda:
        CONDA_ENV
    params:
        cfg=lab_cfg_json("recordings"),
    shell:
        "cdprl lab dataset --config {params.cfg:q} --recordings {input.recordings:q} "
        "--out {output.dataset:q} --report {output.report:q} > {log:q} 2>&1"


rule train_experiment:
    input:
        dataset=f"{OUT}/lab/dataset.h5",
        src=experiment_train_code(),
        lock=LOCK,
    output:
        policy=f"{OUT}/lab/policies/experiment/seed{{seed}}/policy.safetensors",
        sidecar=f"{OUT}/lab/policies/experiment/seed{{seed}}/policy.json",
        log_csv=f"{OUT}/lab/policies/experiment/seed{{seed}}/log.csv",
        prov=f"{OUT}/lab/policies/experiment/seed{{seed}}/policy.prov.json",
    log:
        f"{OUT}/logs/train/experiment_seed{{seed}}.log",
    benchmark:
        f"{OUT}/benchmarks/train/experiment_seed{{seed}}.tsv"
    wildcard_constraints:
        seed=r"\d+",
    conda:
        CONDA_ENV
    threads: 1
    params:
        train=lambda wc: experiment_train_args(int(wc.seed)),
        outdir=lambda wc, output: os.path.dirname(output.policy),
    shell:
        "cdprl {params.train} --dataset {input.dataset:q} --out {params.outdir:q} --no-progress "
        "--prov {output.prov:q} > {log:q} 2>&1"


rule lab_evaluate:
    input:
        policy=lambda wc: lab_eval_policy(wc.controller, wc.seed),
        robots=robot_files(),
        src=code("cdprl.commands.lab:_evaluate,_config"),
    output:
        metrics=f"{OUT}/lab/eval/{{controller}}/seed{{seed}}/metrics.json",
        series=f"{OUT}/lab/eval/{{controller}}/seed{{seed}}/series.csv",
        prov=f"{OUT}/lab/eval/{{controller}}/seed{{seed}}/metrics.prov.json",
    log:
        f"{OUT}/logs/lab/eval_{{controller}}_seed{{seed}}.log",
    benchmark:
        f"{OUT}/benchmarks/lab/eval_{{controller}}_seed{{seed}}.tsv"
    wildcard_constraints:
        controller="open_loop|open_loop_tension|calibrated|drl",
        seed=r"\d+",
    conda:
        CONDA_ENV
    params:
        cfg=lab_cfg_json("recordings"),
        policy=lambda wc, input: lab_eval_arg(wc.controller, input.policy),
        outdir=lambda wc, output: os.path.dirname(output.metrics),
    shell:
        "cdprl lab evaluate --config {params.cfg:q} --controller {wildcards.controller} {params.policy} "
        "--seed {wildcards.seed} --out {params.outdir:q} --prov {output.prov:q} > {log:q} 2>&1"
