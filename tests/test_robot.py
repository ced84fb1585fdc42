"""Robot YAMLs: both IPAnema 2 files load with the published numbers; broken files fail in one line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from cdprl.robot import RobotConfigError, load_robot
from cdprl.tension import closed_form, gravity_wrench, improved_closed_form

ROBOTS = Path(__file__).resolve().parents[1] / "config" / "robots"


def test_caspr_robot_loads():
    r = load_robot("ipanema2_caspr")
    assert r.n_cables == 8 and r.base_anchors.shape == (8, 3) and r.platform_anchors.shape == (8, 3)
    # CASPR IPAnema_2_cables.xml, set "original" (docs/design.md §3.1)
    np.testing.assert_array_equal(r.base_anchors[0], [-4.0, 3.0, 5.0])
    np.testing.assert_array_equal(r.base_anchors[6], [4.0, -3.0, 1.0])
    np.testing.assert_array_equal(r.platform_anchors[0], [-0.65, 0.125, 0.25])
    np.testing.assert_array_equal(r.platform_anchors[7], [-0.75, -0.10, 0.75])
    assert r.gravity == 9.81 and r.f_min < r.f_max


def test_wirex_robot_loads_with_measured_geometry():
    r = load_robot("ipanema2_wirex")
    # WireX IPAnema2.wcrfx (docs/design.md §3.1)
    np.testing.assert_array_equal(r.base_anchors[0], [-4.404953, 2.811320, 4.625939])
    np.testing.assert_array_equal(r.base_anchors[7], [-4.001850, -2.916926, 0.557049])
    np.testing.assert_array_equal(r.platform_anchors[1], [0.552, 0.125, -0.050])
    np.testing.assert_array_equal(r.platform_anchors[4], [-0.848, 0.100, 0.450])
    # COM at the centre of the attachment points: x (-0.748 + 0.552) / 2 = -0.098, y 0, z (-0.05 + 0.45) / 2
    np.testing.assert_allclose(r.com, [-0.098, 0.0, 0.2], atol=1e-15)
    np.testing.assert_allclose(r.platform_anchors.mean(axis=0), r.com, atol=1e-15)
    assert r.reality == {}
    caspr = load_robot("ipanema2_caspr")
    assert (r.mass, r.f_min, r.f_max) == (caspr.mass, caspr.f_min, caspr.f_max) == (25.0, 40.0, 1000.0)
    np.testing.assert_array_equal(r.inertia, caspr.inertia)
    assert r.cable == caspr.cable and r.winch == caspr.winch


@pytest.mark.parametrize("name", ["ipanema2_caspr", "ipanema2_wirex"])
def test_home_is_closed_form_feasible(name):
    r = load_robot(name)
    assert r.mass == 25.0 and (r.f_min, r.f_max) == (40.0, 1000.0)
    w = gravity_wrench(r, r.home)
    for solver in (closed_form, improved_closed_form):
        f, ok = solver(r, r.home, w, r.f_min, r.f_max)
        assert ok is True
        assert f.min() > r.f_min + 100.0 and f.max() < r.f_max - 100.0  # with margin, not marginally


def _write(tmp_path: Path, data: dict, text_patch: tuple[str, str] | None = None) -> Path:
    p = tmp_path / "broken.yaml"
    text = yaml.safe_dump(data, sort_keys=False)
    if text_patch is not None:
        assert text_patch[0] in text
        text = text.replace(*text_patch)
    p.write_text(text)
    return p


@pytest.fixture
def good() -> dict:
    return yaml.safe_load((ROBOTS / "ipanema2_caspr.yaml").read_text())


def _expect(path: Path, field: str) -> None:
    with pytest.raises(RobotConfigError) as exc:
        load_robot(path)
    msg = str(exc.value)
    assert str(path) in msg, msg
    assert field in msg, msg
    assert "\n" not in msg


def test_good_copy_loads(tmp_path, good):
    assert load_robot(_write(tmp_path, good)).name == "ipanema2_caspr"


def test_misspelt_field(tmp_path, good):
    good["platfrom_anchors"] = good.pop("platform_anchors")
    _expect(_write(tmp_path, good), "platform_anchors")


def test_missing_field(tmp_path, good):
    del good["mass"]
    _expect(_write(tmp_path, good), "mass")


def test_missing_nested_field(tmp_path, good):
    del good["winch"]["servo"]["position_gain"]
    _expect(_write(tmp_path, good), "position_gain")


def test_wrong_shape(tmp_path, good):
    good["platform_anchors"] = good["platform_anchors"][:7]  # 7 platform anchors for 8 base anchors
    _expect(_write(tmp_path, good), "platform_anchors")


def test_wrong_shape_home(tmp_path, good):
    good["home"] = [0.0, 0.0, 2.5]
    _expect(_write(tmp_path, good), "home")


def test_f_max_below_f_min(tmp_path, good):
    good["f_min"], good["f_max"] = 300.0, 200.0
    _expect(_write(tmp_path, good), "f_max")


@pytest.mark.parametrize("field", ["mass", "base_anchors"])
def test_non_finite(tmp_path, good, field):
    if field == "mass":
        good["mass"] = float("nan")
    else:
        good["base_anchors"][2][1] = float("inf")
    _expect(_write(tmp_path, good), field)


def test_home_outside_workspace(tmp_path, good):
    good["home"] = [0.0, 0.0, 4.5, 0.0, 0.0, 0.0]  # workspace z upper is 4.2
    _expect(_write(tmp_path, good), "home")


def test_yaml_exponent_without_dot_sign_is_a_string(tmp_path, good):
    # YAML 1.1 (PyYAML) needs "7.0e+5"; "7.0e5" is read as the string '7.0e5'
    assert yaml.safe_load("x: 7.0e5")["x"] == "7.0e5"
    path = _write(tmp_path, good, ("stiffness: 700000.0", "stiffness: 7.0e5"))
    _expect(path, "stiffness")


def test_not_a_mapping(tmp_path):
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(RobotConfigError, match="mapping"):
        load_robot(p)


def test_unknown_robot_name():
    with pytest.raises(RobotConfigError, match="no_such_robot"):
        load_robot("no_such_robot")
