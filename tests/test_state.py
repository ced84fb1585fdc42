"""The state's named layout (cdprl.state) and the one way from the config to the learner
(cdprl.learner_config): known columns for 8 and 10 cables, names resolved as the configs meant them."""

from __future__ import annotations

from pathlib import Path

import pytest

from cdprl.config import load_config, load_config_files
from cdprl.errors import CdprlError
from cdprl.features import FEATURES, feature_columns
from cdprl.learner_config import iql_config, training_settings
from cdprl.state import FEATURE_WIDTHS, cables, columns, layout, state_dim

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    ("m", "action", "reference", "tensions"),
    [(8, (27, 30), (16, 19), (19, 27)), (10, (33, 36), (20, 23), (23, 33))],
)
def test_parts_sit_where_section_2_4_puts_them(m, action, reference, tensions):
    lay = layout(m)
    assert state_dim(m) == 3 * m + 6 == sum(len(r) for r in lay.values()) and cables(3 * m + 6) == m
    assert lay["encoders_prev"] == range(0, m) and lay["encoders"] == range(m, 2 * m)
    assert lay["reference"] == range(*reference) and lay["tensions"] == range(*tensions)
    assert lay["action_to_perform"] == range(*action)


def test_features_follow_the_state_in_their_listed_order():
    lay = layout(8, ("xyz_delta", "enc_delta"))
    assert lay["xyz_delta"] == range(30, 33) and lay["enc_delta"] == range(33, 41)
    assert feature_columns(30, ("xyz_delta", "enc_delta"), "enc_delta") == list(range(33, 41))
    assert set(FEATURES) == set(FEATURE_WIDTHS)


def test_columns_by_name_and_index():
    assert columns(["action_to_perform"], 8) == (27, 28, 29)
    assert columns([0, "action_to_perform", 1, 0], 8) == (0, 1, 27, 28, 29)
    assert columns(["xyz_delta"], 8, ["xyz_delta"]) == (30, 31, 32)
    with pytest.raises(CdprlError, match="'tension': not a part or feature"):
        columns(["tension"], 8)
    with pytest.raises(CdprlError, match="unknown feature 'xyz'"):
        columns([], 8, ["xyz"])
    with pytest.raises(CdprlError, match="an index or one of"):
        columns([1.5], 8)
    assert cables(36) == 10
    with pytest.raises(CdprlError, match="not a 3 m \\+ 6 state"):
        cables(31)


def test_the_configs_names_resolve_to_the_columns_they_replaced():
    """The index lists the configs held before they named the parts (known answers)."""
    paper = training_settings(load_config(str(ROOT / "config/config.yaml")), "sim", 0)
    assert paper["actor_exclude_obs"] == [27, 28, 29] and paper["seed"] == 0 and paper["hidden"] == [256, 256]
    design = load_config_files([ROOT / "config/quick.yaml", ROOT / "config/designs/gain_constant.yaml"])
    s = training_settings(design, "experiment", 3)
    assert s["actor_exclude_obs"] == list(range(33))
    assert s["critic_exclude_obs"] == [*range(16), *range(19, 30)]
    cfg = iql_config(design, "experiment", 3)
    assert cfg.actor_exclude_obs == tuple(range(33)) and cfg.seed == 3 and cfg.preset == "experiment"
