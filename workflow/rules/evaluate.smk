# Stage "evaluate": the base controllers on the simulation validation trajectories (Fig. 8 baselines).


rule eval_baseline:
    input:
        robots=robot_files(),
        src=SRC_FILES,
        lock=LOCK,
    output:
        metrics=f"{OUT}/sim/eval/{{controller}}.csv",
        series=f"{OUT}/sim/eval/{{controller}}.npz",
    log:
        f"{OUT}/logs/evaluate/{{controller}}.log",
    benchmark:
        f"{OUT}/benchmarks/evaluate/{{controller}}.tsv"
    wildcard_constraints:
        controller="open_loop|open_loop_tension",
    conda:
        CONDA_ENV
    params:
        cfg=cfg_json("robot", "plant", "mdp", "collect", "trajectories", "evaluate"),
    shell:
        "cdprl evaluate --config {params.cfg:q} --controller {wildcards.controller} "
        "--out {output.metrics} --series {output.series} > {log} 2>&1"
