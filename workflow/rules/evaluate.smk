# Stage "evaluate": the base controllers on the simulation validation trajectories (Fig. 8 baselines),
# the best behaviour in the data (behaviour_max), and each policy.


rule eval_baseline:
    input:
        robots=robot_files(),
        src=code("cdprl.commands.evaluate"),
        lock=LOCK,
    output:
        metrics=f"{OUT}/sim/eval/{{controller}}.csv",
        series=f"{OUT}/sim/eval/{{controller}}.npz",
        prov=f"{OUT}/sim/eval/{{controller}}.prov.json",
    log:
        f"{OUT}/logs/evaluate/{{controller}}.log",
    benchmark:
        f"{OUT}/benchmarks/evaluate/{{controller}}.tsv"
    wildcard_constraints:
        controller="open_loop|open_loop_tension|behaviour_max",
    conda:
        CONDA_ENV
    params:
        cfg=cfg_json("robot", "plant", "mdp", "collect", "trajectories", "evaluate"),
    shell:
        "cdprl evaluate --config {params.cfg:q} --controller {wildcards.controller} "
        "--out {output.metrics:q} --series {output.series:q} --prov {output.prov:q} > {log:q} 2>&1"


rule eval_policy:
    input:
        policy=rules.train_sim.output.policy,
        sidecar=rules.train_sim.output.sidecar,
        robots=robot_files(),
        src=code("cdprl.commands.evaluate"),
        lock=LOCK,
    output:
        metrics=f"{OUT}/sim/eval/drl_{{policy}}_seed{{seed}}.csv",
        series=f"{OUT}/sim/eval/drl_{{policy}}_seed{{seed}}.npz",
        prov=f"{OUT}/sim/eval/drl_{{policy}}_seed{{seed}}.prov.json",
    log:
        f"{OUT}/logs/evaluate/drl_{{policy}}_seed{{seed}}.log",
    benchmark:
        f"{OUT}/benchmarks/evaluate/drl_{{policy}}_seed{{seed}}.tsv"
    wildcard_constraints:
        seed=r"\d+",
    conda:
        CONDA_ENV
    params:
        cfg=cfg_json("robot", "plant", "mdp", "collect", "trajectories", "evaluate"),
        policy_dir=lambda wc, input: os.path.dirname(input.policy),
    shell:
        "cdprl evaluate --config {params.cfg:q} --controller drl --policy {params.policy_dir:q} "
        "--label {wildcards.policy} --seed {wildcards.seed} --out {output.metrics:q} "
        "--series {output.series:q} --prov {output.prov:q} > {log:q} 2>&1"
