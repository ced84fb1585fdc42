# Shared by every stage: config validation, paths, source files, and the functions that turn the config
# into file lists. Other .smk files hold rules only.
import json
import os
import shlex
import sys
from glob import glob
from pathlib import Path

from cdprl.codedeps import closure
from cdprl.config import ConfigError, load_config_files, subset
from cdprl.errors import CdprlError
from cdprl.figures import FIGURES
from cdprl.learner_config import resolve_columns, training_settings
from cdprl.robot import load_robot
from cdprl.trajectory import trajectory_names


# ---- config: the same stack and loader as the CLI (one line naming the file and key; defaults filled) --
def _config_files():
    """Config files in merge order (later override earlier): `configfile:` ones, then each --configfile."""
    cli = [str(f) for f in workflow.overwrite_configfiles or []]
    own = [str(f) for f in workflow.configfiles[len(cli) :]]
    files = cli if workflow.config_settings.replace_workflow_config else [*own, *cli]
    here = os.getcwd()
    return [
        os.path.relpath(f) if os.path.abspath(f).startswith(here + os.sep) else f
        for f in files
    ]


# rebuilt from the files rather than taken from snakemake's merge: each file's `base:` chain is merged
# before it and every file is read strictly (snakemake's YAML reader keeps the last of duplicate keys);
# then --config, validation and defaults (cdprl.config.load_config_files)
try:
    _validated = load_config_files(
        _config_files(), overrides=dict(workflow.config_settings.config)
    )
except ConfigError as _exc:
    sys.exit(f"cdprl: config error: {_exc}")
config.clear()
config.update(_validated)

# ---- jobs run the package of the interpreter running snakemake (e.g. .venv/bin/cdprl), venv active or not
shell.prefix(
    f'set -euo pipefail; export PATH={shlex.quote(str(Path(sys.executable).parent))}:"$PATH"; '
)
CONDA_ENV = "../../envs/cdprl.yaml"  # conda: for users with --sdm conda; ignored otherwise (pip lock)

OUT = config["outdir"].rstrip("/")


def _outdir_refusal(out):
    """Why the folder `out` cannot hold the outputs (it, or the nearest existing path above it, is a
    file), else None: snakemake's scan of the outputs would end in a NotADirectoryError traceback.
    """
    probe = Path(out or ".")
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        return (
            f"{out} is a file, not a folder"
            if probe == Path(out)
            else f"{out}: {probe} is a file, not a folder"
        )
    return None


_why = _outdir_refusal(OUT)
if _why:  # before snakemake builds the DAG
    sys.exit(f"cdprl: config error: outdir: {_why}")

# imports are untracked by snakemake: every rule lists the source files of the command it runs as input,
# the import closure of its entry points computed from the package (cdprl.codedeps)


def code(*entries):
    """Source files of a rule whose command enters the package at ``entries`` (cdprl.codedeps)."""
    return closure("src", ["cdprl.cli", *entries])


def figure_code(name):
    """Source files of ``cdprl figures NAME`` (the one figure command line)."""
    return code("cdprl.commands.figures:main", FIGURES[name])


LOCK = "envs/requirements.txt"
SEEDS = list(config["seeds"])


def cfg_json(*keys):
    """The config sections ``keys`` as compact JSON: passed to a CLI via params (a change reruns the rule)."""
    return json.dumps(subset(config, keys), sort_keys=True, separators=(",", ":"))


def robot_file(name):
    """config/robots/NAME.yaml, or the path itself when the config gives a YAML path."""
    return name if name.endswith((".yaml", ".yml")) else f"config/robots/{name}.yaml"


def robot_files():
    return sorted({robot_file(config["robot"]), robot_file(config["lab_robot"])})


def shards(kind):
    """Shard indices of the collect stage for ``kind`` (linear | circular | experiment)."""
    return list(range(config["collect"][kind]["shards"]))


def trajectories(kind=None, set_=None):
    """Names of the configured trajectories, filtered by kind and set (config order)."""
    return [
        n
        for n, (k, s) in trajectory_names(config).items()
        if (kind is None or k == kind) and (set_ is None or s == set_)
    ]


def figure_files(name):
    return [f"{OUT}/figures/{name}.png", f"{OUT}/figures/{name}.pdf"]


def robot_targets():
    return [
        f"{OUT}/robot/feasibility.json",
        *figure_files("fig2_robot"),
        *figure_files("fig7_trajectories"),
    ]


def dataset_shards(wc):
    kinds = ["linear", "circular"] if wc.dataset == "combined" else [wc.dataset]
    return [f"{OUT}/sim/shards/{k}_{s}.h5" for k in kinds for s in shards(k)]


def collect_targets():
    return [f"{OUT}/sim/datasets/{d}.h5" for d in ("linear", "circular", "combined")]


def evaluate_targets():
    ctrl = [c for c in config["evaluate"]["controllers"] if c != "drl"]
    out = [f"{OUT}/sim/eval/{c}.csv" for c in ctrl]
    if "drl" in config["evaluate"]["controllers"]:
        out += [
            f"{OUT}/sim/eval/drl_{p}_seed{s}.csv"
            for p in config["iql"]["policies"]
            for s in SEEDS
        ]
    return out


def policy_dataset(policy):
    """The simulation dataset a policy trains on: its single kind, or ``combined`` for linear + circular."""
    kinds = sorted(config["iql"]["policies"][policy])
    return kinds[0] if len(kinds) == 1 else "combined"


def iql_sets(preset, seed):
    """``--set KEY=VALUE`` arguments for ``cdprl train``: the config's settings of the preset's training
    (cdprl.learner_config.training_settings, column names resolved for the robot)."""
    try:
        return _set_args(training_settings(config, preset, seed))
    except CdprlError as exc:
        sys.exit(f"cdprl: config error: iql.{preset}: {exc}")


def adopt_arg(folder):
    """``--adopt DIR`` for the training whose output folder is ``folder`` (under OUT): the same folder under
    config ``adopt_trainings``, when that is set (cdprl.adopt); else nothing."""
    src = config.get("adopt_trainings")
    if not src:
        return ""
    return f"--adopt {shlex.quote(os.path.join(src, os.path.relpath(folder, OUT)))}"


def experiment_train_code():
    """Source files of the experiment policy's trainer (iql.experiment.learner)."""
    if config["iql"]["experiment"]["learner"] == "cdprl":
        return code("cdprl.commands.train")
    return code("cdprl.commands.train_d3rlpy")


def experiment_train_args(seed):
    """``cdprl`` sub-command and arguments training the experiment policy: iql.experiment.learner picks our
    IQL (``train --preset experiment``) or d3rlpy's IQL / TD3+BC / CQL (``train-d3rlpy``, steps = epochs x
    steps_per_epoch, the iql.experiment keys mapped by cdprl.d3rlpy_learners.settings_from_iql).
    """
    iql = config["iql"]
    learner = iql["experiment"]["learner"]
    if learner == "cdprl":
        adopt = adopt_arg(f"{OUT}/lab/policies/experiment/seed{seed}")
        return f"train --preset experiment {iql_sets('experiment', seed)} --resume-if-compatible {adopt}"
    from cdprl.d3rlpy_learners import settings_from_iql

    algo = learner.removeprefix("d3rlpy_")
    sets = dict(
        steps=iql["epochs"] * iql["steps_per_epoch"],
        steps_per_epoch=iql["steps_per_epoch"],
        batch_size=iql["batch_size"],
        hidden=iql["hidden"],
        threads=iql["torch_threads"],
        **_device_set(iql),
    )
    try:
        cables = load_robot(config["lab_robot"]).n_cables
        sets.update(settings_from_iql(algo, resolve_columns(iql["experiment"], cables)))
    except CdprlError as exc:
        sys.exit(f"cdprl: config error: {exc}")
    return f"train-d3rlpy --algo {algo} --seed {seed} {_set_args(sets)}"


def _device_set(iql):
    """``device`` for the trainer's ``--set``, only off the default cpu (its jobs' commands stay as they were)."""
    return {} if iql["device"] == "cpu" else {"device": iql["device"]}


def _set_args(sets):
    """``--set KEY=VALUE`` arguments of ``cdprl train`` / ``train-d3rlpy``, each shell-quoted."""
    return " ".join(
        f"--set {shlex.quote(f'{k}={_set_value(v)}')}" for k, v in sorted(sets.items())
    )


def _set_value(v):
    """A config value as ``cdprl train --set`` text (lists comma-joined, no spaces; an empty list "()")."""
    if isinstance(v, (list, tuple)):
        return ",".join(str(x) for x in v) if v else "()"
    return v


# ---- lab stage (workflow/rules/lab.smk) ----------------------------------------------------------------
LAB_KEYS = ("lab_robot", "plant", "mdp", "collect", "trajectories", "lab")
LAB_CONTROLLERS = ("open_loop", "open_loop_tension", "calibrated", "drl")


def lab_cfg_json(recset):
    """Config sections of the lab rules; ``recordings_noadj`` (the timing figure's ablation episodes)
    records one repeat per path."""
    sub = subset(config, LAB_KEYS)
    if recset == "recordings_noadj":
        sub = json.loads(json.dumps(sub))
        sub["collect"]["experiment"]["repeats"] = 1
    return json.dumps(sub, sort_keys=True, separators=(",", ":"))


def lab_shards(recset):
    return (
        1
        if recset == "recordings_noadj"
        else int(config["collect"]["experiment"]["shards"])
    )


def lab_recordings(recset="recordings"):
    """Recording folders the experiment dataset is built from: the emulated shards, or lab.replay_dir."""
    src = config["lab"]["source"]
    if src == "replay" and recset == "recordings":
        if not config["lab"].get("replay_dir"):
            raise ValueError(
                "config lab.replay_dir: required when lab.source is 'replay'"
            )
        return [config["lab"]["replay_dir"]]
    if src == "live":
        raise ValueError(
            "config lab.source: 'live' is not a workflow source; record with the live loop first and "
            "point lab.replay_dir at the exports (README 'Hardware stage')"
        )
    return [f"{OUT}/lab/{recset}/shard{k}" for k in range(lab_shards(recset))]


def lab_eval_policy(controller, seed):
    """The test line's extra input: the DRL policy, or the dataset the calibrated baseline is fitted to."""
    if controller == "drl":
        return [f"{OUT}/lab/policies/experiment/seed{seed}/policy.safetensors"]
    if controller == "calibrated":
        return [f"{OUT}/lab/dataset.h5"]
    return []


def lab_eval_arg(controller, files):
    if controller == "drl":
        return f"--policy {shlex.quote(os.path.dirname(files[0]))}"
    return f"--dataset {shlex.quote(files[0])}" if controller == "calibrated" else ""


def lab_eval_files(name="metrics.json"):
    return [
        f"{OUT}/lab/eval/{c}/seed{s}/{name}" for c in LAB_CONTROLLERS for s in SEEDS
    ]


def experiment_logs():
    return [f"{OUT}/lab/policies/experiment/seed{s}/log.csv" for s in SEEDS]


def lab_figure_inputs(wc):
    """Fig. 10: test-line series + training recordings; Fig. 11: the DRL series; Fig. 4-6: recordings with
    and without the timing adjustment."""
    if wc.labfig == "fig10_testline":
        return [*lab_eval_files("series.csv"), *lab_recordings()]
    if wc.labfig == "fig11_estimation":
        return [f"{OUT}/lab/eval/drl/seed{s}/series.csv" for s in SEEDS]
    return [*lab_recordings(), *lab_recordings("recordings_noadj")]


def lab_targets():
    """The experiment dataset, the experiment policies and the test-line evaluations."""
    return [
        f"{OUT}/lab/dataset.h5",
        *experiment_logs(),
        *lab_eval_files(),
        f"{OUT}/tables/lab_table.csv",
    ]


# ---- generalisation stage (workflow/rules/generalise.smk) ---------------------------------------------
# Only these rules see the `generalisation` section, each branch only its own lists: changing it reruns
# the generalisation jobs (and the table, figure and summary built from them), nothing upstream.
GEN_KEYS = (
    "robot",
    "lab_robot",
    "plant",
    "mdp",
    "collect",
    "trajectories",
    "evaluate",
    "lab",
    "feasibility",
)
GEN_LISTS = {"lab": ("lab_lines",), "sim": ("sim_lines", "sim_arcs")}
GEN_LAB_BASELINES = ("open_loop", "open_loop_tension", "calibrated")
GEN_SIM_BASELINES = ("open_loop", "open_loop_tension", "behaviour_max")


def gen_cfg_json(branch):
    """Config sections of a generalisation rule: GEN_KEYS + the generalisation section reduced to the
    payloads and ``branch``'s lists."""
    sub = subset(config, GEN_KEYS)
    gen = config.get("generalisation") or {}
    sub["generalisation"] = {
        k: v for k, v in gen.items() if k == "payload_rel" or k in GEN_LISTS[branch]
    }
    return json.dumps(sub, sort_keys=True, separators=(",", ":"))


def gen_branches():
    """The branches with held-out trajectories in the config."""
    gen = config.get("generalisation") or {}
    return [b for b, keys in GEN_LISTS.items() if any(gen.get(k) for k in keys)]


def generalise_runs():
    """One rows CSV per (branch, controller or policy, seed): baselines at the first seed, DRL per seed."""
    out, base = [], f"{OUT}/generalisation"
    if "lab" in gen_branches():
        out += [f"{base}/lab/{c}_seed{SEEDS[0]}.csv" for c in GEN_LAB_BASELINES]
        out += [f"{base}/lab/drl_seed{s}.csv" for s in SEEDS]
    if "sim" in gen_branches():
        out += [f"{base}/sim/{c}_seed{SEEDS[0]}.csv" for c in GEN_SIM_BASELINES]
        out += [
            f"{base}/sim/drl_{p}_seed{s}.csv"
            for p in config["iql"]["policies"]
            for s in SEEDS
        ]
    return out


def gen_lab_args(wc, input):
    """``--policy DIR --policy-name experiment`` (drl), ``--dataset FILE`` (calibrated) or nothing."""
    arg = lab_eval_arg(wc.controller, input.policy)
    return f"{arg} --policy-name experiment" if wc.controller == "drl" else arg


def generalise_table_files():
    return [] if not gen_branches() else [f"{OUT}/tables/generalisation.csv"]


def generalise_targets():
    """The generalisation table and its figure (nothing when the config lists no held-out trajectory)."""
    if not gen_branches():
        return []
    return [
        f"{OUT}/tables/generalisation.csv",
        f"{OUT}/tables/generalisation.md",
        *figure_files("fig_generalisation"),
        f"{OUT}/figures/fig_generalisation.csv",
    ]


# ---- figures, tables, summary, run index (workflow/rules/figures.smk) --------------------------------
def fig8_series():
    """Series of Fig. 8: open loop and each policy at the first seed (one file per source)."""
    ctrl = config["evaluate"]["controllers"]
    out = [f"{OUT}/sim/eval/open_loop.npz"] if "open_loop" in ctrl else []
    return out + [
        f"{OUT}/sim/eval/drl_{p}_seed{SEEDS[0]}.npz" for p in config["iql"]["policies"]
    ]


def fig8_metrics():
    """Metric CSVs beside the Fig. 8 series (the trajectory kinds are read from them)."""
    return [f[: -len(".npz")] + ".csv" for f in fig8_series()]


def training_logs():
    """Fig. 9: the simulation policies' and the experiment policy's training logs."""
    sim = [
        f"{OUT}/sim/policies/{p}/seed{s}/log.csv"
        for p in config["iql"]["policies"]
        for s in SEEDS
    ]
    return sim + experiment_logs()


def policy_sidecars():
    return [
        f"{OUT}/sim/policies/{p}/seed{s}/policy.json"
        for p in config["iql"]["policies"]
        for s in SEEDS
    ]


def summary_context():
    """Run facts printed at the top of summary.md (JSON; a change reruns the tables rule)."""
    keys = ("outdir", "robot", "seeds")
    ctx = {k: config[k] for k in keys}
    ctx.update(
        plant_mode=config["plant"]["mode"],
        plant_reality=config["plant"]["reality"],
        beta_convention=config["iql"]["sim"]["beta_convention"],
        epochs=config["iql"]["epochs"],
    )
    return json.dumps(ctx, sort_keys=True, separators=(",", ":"))


def figure_targets():
    """Fig. 8a/8b and 9 (PNG, PDF, data CSV), the tables, summary.md and runs.csv (needs DRL evaluated)."""
    if "drl" not in config["evaluate"]["controllers"]:
        return []
    figs = (
        "fig8a_linear",
        "fig8b_circular",
        "fig9_returns",
        "fig10_testline",
        "fig11_estimation",
        "fig4_6_timing",
    )
    return [
        *(f for n in figs for f in (*figure_files(n), f"{OUT}/figures/{n}.csv")),
        f"{OUT}/tables/results_table.csv",
        f"{OUT}/tables/table1_iql.csv",
        f"{OUT}/summary.md",
        f"{OUT}/runs.csv",
    ]


def all_targets():
    """Every stage's final outputs, the inputs of the default target (add each stage's function here)."""
    return [
        *robot_targets(),
        *collect_targets(),
        *evaluate_targets(),
        *lab_targets(),
        *figure_targets(),
        *generalise_targets(),
    ]


# ---- the learned-compensation study (cdprl study; config/study.yaml) --------------------------------
STUDY_REGISTRY = "config/study.yaml"


def study_tables():
    """The lab, generalisation and simulation tables of the study's runs that exist now (each run is its own
    overlay with its own outdir; runs not made yet are listed as "not run")."""
    from cdprl.study import load_registry

    out = []
    for row in load_registry(STUDY_REGISTRY):
        for name in ("lab_table.csv", "generalisation.csv"):
            p = os.path.join(row["outdir"], "tables", name)
            if os.path.exists(p):
                out.append(p)
    for row in load_registry(STUDY_REGISTRY, section="sim_rows"):
        p = os.path.join(row["outdir"], "tables", "sim", "results_table.csv")
        if os.path.exists(p):
            out.append(p)
    return out
