# Stage "generalise": every controller, without retraining, on held-out trajectories and payloads (the
# config's `generalisation` section): lab lines through the PLC link (open loop, tension form, calibrated,
# the experiment policy per seed), simulation lines and arcs (open loop, tension form, behaviour_max, each
# simulation policy per seed); one job per controller or policy seed, every trajectory and payload in it.


rule generalise_check:
    input:
        robots=robot_files(),
        src=code("cdprl.commands.generalise:_check"),
    output:
        f"{OUT}/generalisation/{{branch}}_trajectories.csv",
    log:
        f"{OUT}/logs/generalise/{{branch}}_check.log",
    benchmark:
        f"{OUT}/benchmarks/generalise/{{branch}}_check.tsv"
    wildcard_constraints:
        branch="lab|sim",
    conda:
        CONDA_ENV
    params:
        cfg=lambda wc: gen_cfg_json(wc.branch),
    shell:
        "cdprl generalise check --config {params.cfg:q} --out {output:q} > {log:q} 2>&1"


rule generalise_lab:
    input:
        policy=lambda wc: lab_eval_policy(wc.controller, wc.seed),
        trajectories=f"{OUT}/generalisation/lab_trajectories.csv",
        robots=robot_files(),
        src=code("cdprl.commands.generalise:_run"),
    output:
        f"{OUT}/generalisation/lab/{{controller}}_seed{{seed}}.csv",
    log:
        f"{OUT}/logs/generalise/lab_{{controller}}_seed{{seed}}.log",
    benchmark:
        f"{OUT}/benchmarks/generalise/lab_{{controller}}_seed{{seed}}.tsv"
    wildcard_constraints:
        controller="open_loop|open_loop_tension|calibrated|drl",
        seed=r"\d+",
    conda:
        CONDA_ENV
    params:
        cfg=gen_cfg_json("lab"),
        args=gen_lab_args,
    shell:
        "cdprl generalise run --config {params.cfg:q} --branch lab --controller {wildcards.controller} "
        "{params.args} --seed {wildcards.seed} --trajectories {input.trajectories:q} --out {output:q} "
        "> {log:q} 2>&1"


rule generalise_sim_baseline:
    input:
        trajectories=f"{OUT}/generalisation/sim_trajectories.csv",
        robots=robot_files(),
        src=code("cdprl.commands.generalise:_run"),
        lock=LOCK,
    output:
        f"{OUT}/generalisation/sim/{{controller}}_seed{{seed}}.csv",
    log:
        f"{OUT}/logs/generalise/sim_{{controller}}_seed{{seed}}.log",
    benchmark:
        f"{OUT}/benchmarks/generalise/sim_{{controller}}_seed{{seed}}.tsv"
    wildcard_constraints:
        controller="open_loop|open_loop_tension|behaviour_max",
        seed=r"\d+",
    conda:
        CONDA_ENV
    params:
        cfg=gen_cfg_json("sim"),
    shell:
        "cdprl generalise run --config {params.cfg:q} --branch sim --controller {wildcards.controller} "
        "--seed {wildcards.seed} --trajectories {input.trajectories:q} --out {output:q} > {log:q} 2>&1"


rule generalise_sim_policy:
    input:
        policy=rules.train_sim.output.policy,
        sidecar=rules.train_sim.output.sidecar,
        trajectories=f"{OUT}/generalisation/sim_trajectories.csv",
        robots=robot_files(),
        src=code("cdprl.commands.generalise:_run"),
        lock=LOCK,
    output:
        f"{OUT}/generalisation/sim/drl_{{policy}}_seed{{seed}}.csv",
    log:
        f"{OUT}/logs/generalise/sim_drl_{{policy}}_seed{{seed}}.log",
    benchmark:
        f"{OUT}/benchmarks/generalise/sim_drl_{{policy}}_seed{{seed}}.tsv"
    wildcard_constraints:
        seed=r"\d+",
    conda:
        CONDA_ENV
    params:
        cfg=gen_cfg_json("sim"),
        policy_dir=lambda wc, input: os.path.dirname(input.policy),
    shell:
        "cdprl generalise run --config {params.cfg:q} --branch sim --controller drl "
        "--policy {params.policy_dir:q} --policy-name {wildcards.policy} --seed {wildcards.seed} "
        "--trajectories {input.trajectories:q} --out {output:q} > {log:q} 2>&1"


rule generalise_table:
    input:
        runs=generalise_runs(),
        src=code("cdprl.commands.generalise:_table"),
    output:
        csv=f"{OUT}/tables/generalisation.csv",
        md=report(
            f"{OUT}/tables/generalisation.md",
            caption="../report/generalisation.rst",
            category="Tables",
        ),
    log:
        f"{OUT}/logs/generalise/table.log",
    benchmark:
        f"{OUT}/benchmarks/generalise/table.tsv"
    conda:
        CONDA_ENV
    shell:
        "cdprl generalise table --inputs {input.runs:q} --csv {output.csv:q} --md {output.md:q} > {log:q} 2>&1"


rule fig_generalisation:
    input:
        table=f"{OUT}/tables/generalisation.csv",
        src=figure_code("fig_generalisation"),
    output:
        png=report(
            f"{OUT}/figures/fig_generalisation.png",
            caption="../report/fig_generalisation.rst",
            category="Generalisation",
        ),
        pdf=f"{OUT}/figures/fig_generalisation.pdf",
        data=f"{OUT}/figures/fig_generalisation.csv",
        prov=f"{OUT}/figures/fig_generalisation.prov.json",
    log:
        f"{OUT}/logs/figures/fig_generalisation.log",
    benchmark:
        f"{OUT}/benchmarks/figures/fig_generalisation.tsv"
    conda:
        CONDA_ENV
    params:
        dpi=config["figures"]["dpi"],
        out=lambda wc, output: output.png[: -len(".png")],
    shell:
        "cdprl figures fig_generalisation --inputs {input.table:q} --data {output.data:q} --out {params.out:q}"
        " --dpi {params.dpi} --prov {output.prov:q} > {log:q} 2>&1"
