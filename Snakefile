# cdprl: end-to-end reproduction of Chen, Kim, Ko, Kim (DRL-compensated CDPR motion control).
#   snakemake --cores 2                                  paper scale (config/config.yaml)
#   snakemake --cores 2 --configfile config/quick.yaml   small scale, minutes
# Profiles and overlays stack over config/config.yaml (cdprl.config.read_layers; keys: config/README.md).
# Stages live in workflow/rules/*.smk; helpers and config validation in workflow/rules/common.smk.
from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/robot.smk"
include: "workflow/rules/collect.smk"
include: "workflow/rules/train.smk"
include: "workflow/rules/evaluate.smk"
include: "workflow/rules/lab.smk"
include: "workflow/rules/generalise.smk"
include: "workflow/rules/figures.smk"


rule all:
    default_target: True
    input:
        all_targets(),
