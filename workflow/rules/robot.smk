# Stage "robot": tension feasibility along every configured trajectory; data and drawings of Fig. 2 and 7.


rule robot:
    input:
        robots=robot_files(),
        src=code("cdprl.commands.robot"),
        lock=LOCK,
    output:
        feasibility=f"{OUT}/robot/feasibility.json",
        prov=f"{OUT}/robot/feasibility.prov.json",
        fig2_data=f"{OUT}/figures/fig2_robot.json",
        fig7_data=f"{OUT}/figures/fig7_trajectories.csv",
    log:
        f"{OUT}/logs/robot/robot.log",
    benchmark:
        f"{OUT}/benchmarks/robot/robot.tsv"
    conda:
        CONDA_ENV
    params:
        cfg=cfg_json("robot", "lab_robot", "trajectories", "collect", "feasibility"),
        outdir=lambda wc, output: os.path.dirname(output.feasibility),
        figdir=lambda wc, output: os.path.dirname(output.fig2_data),
    shell:
        "cdprl robot --config {params.cfg:q} --out {params.outdir:q} --figdir {params.figdir:q} > {log:q} 2>&1"


rule fig2_robot:
    input:
        data=rules.robot.output.fig2_data,
        src=figure_code("fig2_robot"),
    output:
        png=report(
            f"{OUT}/figures/fig2_robot.png",
            caption="../report/fig2_robot.rst",
            category="Robot",
        ),
        pdf=f"{OUT}/figures/fig2_robot.pdf",
        prov=f"{OUT}/figures/fig2_robot.prov.json",
    log:
        f"{OUT}/logs/figures/fig2_robot.log",
    benchmark:
        f"{OUT}/benchmarks/figures/fig2_robot.tsv"
    conda:
        CONDA_ENV
    params:
        dpi=config["figures"]["dpi"],
        out=lambda wc, output: output.png[: -len(".png")],
    shell:
        "cdprl figures fig2_robot --data {input.data:q} --out {params.out:q} --dpi {params.dpi}"
        " --prov {output.prov:q} > {log:q} 2>&1"


rule fig7_trajectories:
    input:
        data=rules.robot.output.fig7_data,
        src=figure_code("fig7_trajectories"),
    output:
        png=report(
            f"{OUT}/figures/fig7_trajectories.png",
            caption="../report/fig7_trajectories.rst",
            category="Trajectories",
        ),
        pdf=f"{OUT}/figures/fig7_trajectories.pdf",
        prov=f"{OUT}/figures/fig7_trajectories.prov.json",
    log:
        f"{OUT}/logs/figures/fig7_trajectories.log",
    benchmark:
        f"{OUT}/benchmarks/figures/fig7_trajectories.tsv"
    conda:
        CONDA_ENV
    params:
        dpi=config["figures"]["dpi"],
        out=lambda wc, output: output.png[: -len(".png")],
    shell:
        "cdprl figures fig7_trajectories --data {input.data:q} --out {params.out:q}"
        " --dpi {params.dpi} --prov {output.prov:q} > {log:q} 2>&1"
