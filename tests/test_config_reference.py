"""config/README.md: generated from the schema, current, and covering every key with unit, default, source."""

from __future__ import annotations

from pathlib import Path

from cdprl.cli import main as cli_main
from cdprl.config import load_config_files
from cdprl.config_reference import config_reference, reference_rows

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "config" / "README.md"


def test_committed_reference_is_current():
    assert README.read_text() == config_reference(), (
        "config/README.md is stale: run `cdprl config-reference --out config/README.md`"
    )


def _keys(node, path=""):
    """Key paths of a loaded config: list items as [], the names of iql.policies as NAME."""
    if isinstance(node, dict):
        for k, v in node.items():
            name = "NAME" if path == "iql.policies" else k
            p = f"{path}.{name}" if path else name
            yield p
            if path != "iql.experiment" or k != "d3rlpy":
                yield from _keys(v, p)
    elif isinstance(node, list) and node and isinstance(node[0], dict):
        for item in node:
            yield from _keys(item, f"{path}[]")


def test_every_key_of_the_configs_has_a_documented_row():
    rows = {r.path: r for r in reference_rows()}
    cfg = ROOT / "config"
    stacks = [["config.yaml"], ["quick.yaml"], ["ci.yaml"], ["quick.yaml", "designs/cartesian_velocity.yaml"]]
    seen = set()
    for stack in stacks:
        seen |= set(_keys(load_config_files([cfg / f for f in stack])))
    assert seen and seen <= set(rows), sorted(seen - set(rows))
    for r in rows.values():
        assert r.description and r.source and r.unit and r.default, r.path
        assert "\n" not in r.description


def test_known_rows():
    rows = {r.path: r for r in reference_rows()}
    # $ref merged with the local keywords: pos_time's unit, collect.linear's own default
    r = rows["collect.linear.dt_dynamics"]
    assert (r.accepts, r.default, r.unit) == ("number > 0", "0.01", "s")
    assert rows["collect.circular.dt_dynamics"].default == "0.002"
    assert rows["lab.match.threshold_mm"].unit == "mm"  # from the key's suffix
    assert rows["lab.emulated.vicon_rate_hz"].unit == "Hz"
    assert rows["trajectories.experiment.test_line.end"].unit == "m"  # vec3
    assert rows["trajectories.experiment.test_line.end"].accepts == "3 x number"
    assert rows["seeds"].default == "required" and rows["iql.epochs"].default == "required"
    assert rows["iql.sim.beta"].default.startswith("the preset's")  # iql overrides keep the preset
    assert rows["iql.experiment.learner"].default == '"cdprl"'
    assert rows["iql.sim.expectile"].accepts == "number > 0, < 1"
    assert rows["plant.mode"].accepts == "one of elastic, flexible"
    assert rows["generalisation.sim_arcs[].radius"].default == "required"
    assert rows["mdp.action_bound_m"].source == "§3.4"  # inherited from the section


def test_reference_handles_any_schema_keys():
    """A key without description, unit or source still gets a row (the reference never fails)."""
    schema = {
        "type": "object",
        "properties": {
            "a": {"type": "object", "source": "S", "properties": {"gain_max": {"type": "number"}}},
            "b_ms": {"type": "integer", "minimum": 1, "default": 2},
        },
        "required": ["a"],
    }
    rows = {r.path: r for r in reference_rows(schema)}
    assert set(rows) == {"a", "a.gain_max", "b_ms"}
    assert rows["a.gain_max"].source == "S" and rows["a.gain_max"].description == ""
    assert (rows["b_ms"].unit, rows["b_ms"].default, rows["b_ms"].accepts) == ("ms", "2", "integer >= 1")
    assert "| `a.gain_max` | number | unset | - | — | S |" in config_reference(schema)


def test_cli_writes_and_checks(tmp_path, capsys):
    out = tmp_path / "README.md"
    assert cli_main(["config-reference", "--out", str(out), "--check"]) == 1
    assert cli_main(["config-reference", "--out", str(out)]) == 0
    assert out.read_text() == config_reference()
    assert cli_main(["config-reference", "--out", str(out), "--check"]) == 0
    out.write_text(out.read_text() + "edited\n")
    assert cli_main(["config-reference", "--out", str(out), "--check"]) == 1
    assert "not current" in capsys.readouterr().err
