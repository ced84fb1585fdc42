"""Config stacks: profiles as overlays of config/config.yaml (``base:``), merged like Snakemake merges
``configfile:`` + ``--configfile`` + ``--config``; the effective profiles are those of the complete files
they replaced."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from snakemake.utils import update_config

from cdprl.config import (
    ConfigError,
    load_config,
    load_config_files,
    merge_config_files,
    overlay,
    read_layers,
    read_yaml,
)

ROOT = Path(__file__).resolve().parents[1]
# quick.yaml and ci.yaml as the complete files they were before becoming overlays (how it was made: the
# file's "about" entry); compared through today's schema, so a key the schema adds later, with its
# default, enters both sides alike
BEFORE = json.loads((ROOT / "tests" / "data" / "profiles_before_overlay.json").read_text())["profiles"]


def _columns_resolved(cfg: dict) -> dict:
    """``cfg`` with the iql column lists as indices (the configs name the state's parts since, the
    frozen files give indices: cdprl.learner_config.resolve_columns)."""
    from cdprl.learner_config import resolve_columns

    for preset in ("sim", "experiment"):
        cfg["iql"][preset] = resolve_columns(cfg["iql"][preset], 8)
    return cfg


@pytest.mark.parametrize("name", ["quick", "ci"])
def test_profile_overlay_gives_the_complete_files_effective_config(name):
    want = _columns_resolved(load_config(copy.deepcopy(BEFORE[name])))
    profile = ROOT / "config" / f"{name}.yaml"
    assert _columns_resolved(load_config(profile)) == want  # the CLI: one file and its base
    full = ROOT / "config" / "config.yaml"
    assert _columns_resolved(load_config_files([full, profile])) == want  # configfile: + --configfile
    assert _columns_resolved(load_config_files([profile])) == want  # --replace-workflow-config
    raw = read_yaml(profile)
    assert raw["base"] == "config.yaml" and len(raw) < len(read_yaml(full))


@pytest.mark.parametrize("overlay_file", ["ablations/h4_beta20.yaml", "designs/cartesian_velocity.yaml"])
def test_ablation_overlay_over_a_profile(overlay_file):
    """An ablation after the profile: the profile's values, the overlay's keys replaced, nothing else."""
    quick = load_config(ROOT / "config" / "quick.yaml")
    over = read_yaml(ROOT / "config" / overlay_file)
    cfg = load_config_files([ROOT / "config" / f for f in ("config.yaml", "quick.yaml", overlay_file)])
    assert cfg == load_config(overlay(quick, over))
    assert cfg["outdir"] == over["outdir"] and cfg["seeds"] == over["seeds"]
    assert cfg["iql"]["epochs"] == quick["iql"]["epochs"] == 10


def test_overlay_is_snakemakes_merge():
    """Mappings key by key, lists and scalars replaced, None kept; the inputs are not modified."""
    base = {"a": {"b": 1, "c": [1, 2], "d": {"e": 1}}, "f": [0], "g": 1}
    over = {"a": {"c": [3], "d": {"x": 2}}, "f": [], "g": {"h": 1}, "n": None}
    want = {"a": {"b": 1, "c": [3], "d": {"e": 1, "x": 2}}, "f": [], "g": {"h": 1}, "n": None}
    keep = copy.deepcopy((base, over))
    assert overlay(base, over) == want
    assert (base, over) == keep
    sm = copy.deepcopy(base)
    update_config(sm, over)
    assert sm == want


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_base_chain_order_and_relative_paths(tmp_path):
    root = _write(tmp_path / "root.yaml", "seeds: [0]\noutdir: r\n")
    mid = _write(tmp_path / "sub" / "mid.yaml", "base: ../root.yaml\noutdir: m\n")
    top = _write(tmp_path / "sub" / "top.yaml", "base: mid.yaml\nrobot: x\n")
    assert [Path(p).resolve() for p, _ in read_layers([top])] == [root, mid, top]
    assert merge_config_files([top]) == {"seeds": [0], "outdir": "m", "robot": "x"}  # base: removed
    # a base already in the stack is not merged again (it would undo what came between)
    other = _write(tmp_path / "other.yaml", "outdir: o\nseeds: [1]\n")
    assert merge_config_files([root, other, mid]) == {"seeds": [1], "outdir": "m"}
    # a file given explicitly is merged wherever it is given, as snakemake does
    assert merge_config_files([mid, other, root]) == {"seeds": [0], "outdir": "r"}


def test_base_errors_name_the_file(tmp_path):
    a = _write(tmp_path / "a.yaml", "base: b.yaml\n")
    _write(tmp_path / "b.yaml", "base: a.yaml\n")
    with pytest.raises(ConfigError, match=r"a.yaml: base: cycle of base files \(.*a.yaml -> .*b.yaml -> "):
        read_layers([a])
    c = _write(tmp_path / "c.yaml", "base: nowhere.yaml\n")
    with pytest.raises(ConfigError, match=rf"^{c}: base: file {tmp_path}/nowhere.yaml not found$"):
        read_layers([c])
    d = _write(tmp_path / "d.yaml", "base: [x.yaml]\n")
    with pytest.raises(ConfigError, match=r"d.yaml: base: must be a file path, got \['x.yaml'\]"):
        read_layers([d])
    _write(tmp_path / "dup.yaml", "seeds: [0]\nseeds: [1]\n")
    e = _write(tmp_path / "e.yaml", "base: dup.yaml\n")
    with pytest.raises(ConfigError, match=rf"^{tmp_path}/dup.yaml: not valid YAML .*duplicate key 'seeds'"):
        load_config(e)  # strict parsing applies to every file of the stack, bases included


def test_validation_error_names_the_file_that_set_the_key(tmp_path):
    ci = ROOT / "config" / "ci.yaml"
    bad_base = _write(tmp_path / "base.yaml", f"base: {ci}\ncollect:\n  linear:\n    eta: -1\n")
    top = _write(tmp_path / "top.yaml", "base: base.yaml\nseeds: [0]\n")
    with pytest.raises(ConfigError) as exc:
        load_config(top)
    assert str(exc.value).startswith(f"{bad_base}: collect.linear.eta: -1 is less than")
    top.write_text("base: base.yaml\ncollect:\n  linear:\n    eta: 0.03\n    repets: 1\n")
    with pytest.raises(ConfigError, match=rf"^{top}: collect.linear.repets: unknown key"):
        load_config(top)
    with pytest.raises(ConfigError, match=r"^--config: seeds: 'x' is not of type 'array'"):
        load_config_files([ROOT / "config" / "config.yaml", ci], overrides={"seeds": "x"})
    assert load_config_files([ci], overrides={"outdir": "elsewhere"})["outdir"] == "elsewhere"
