"""The env as a gymnasium package: the registered id, construction with defaults, one-line errors for a
wrong kind or set, gymnasium's env checker on the registered env."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from cdprl.config import default_config_path, load_config
from cdprl.errors import CdprlError
from cdprl.sim import ENV_ID, CdprEnv


@pytest.fixture(scope="module")
def ci_cfg():
    return load_config("config/ci.yaml")


def test_registered_id_makes_the_default_env():
    env = gymnasium.make(ENV_ID)
    assert ENV_ID == "cdprl/IPAnema2-v0" and isinstance(env.unwrapped, CdprEnv)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs) and env.action_space.shape == (3,)
    default = CdprEnv()  # the package's config, linear training trajectories
    assert env.unwrapped.names == default.names and info["trajectory"] in default.names
    assert all(default.sets[n].kind == "linear" and default.sets[n].set == "train" for n in default.names)
    assert default.cfg == load_config(default_config_path())
    assert default.timing.dt_action == default.cfg["collect"]["linear"]["dt_action"]
    obs, r, term, trunc, _ = env.step(np.zeros(3, np.float32))
    assert not (term or trunc) and np.isfinite(r) and r <= 0.0
    env.close()


def test_the_module_form_of_the_id_registers_without_an_import():
    code = "import gymnasium as g; print(type(g.make('cdprl.sim:cdprl/IPAnema2-v0').unwrapped).__name__)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=dict(os.environ), timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "CdprEnv"


def test_a_config_file_path_is_loaded(ci_cfg):
    assert CdprEnv("config/ci.yaml").cfg == ci_cfg


@pytest.mark.parametrize(
    "kind, tset, message",
    [
        ("experiment", "train", r"kind 'experiment' has no simulation timing .*pass timing="),
        ("helix", "train", r"unknown trajectory kind 'helix'; the config has \['circular', 'experiment'"),
        ("linear", "test", r"no 'test' set of kind 'linear'; its sets: \['train', 'val'\]"),
    ],
)
def test_a_wrong_kind_or_set_is_a_one_line_error(ci_cfg, kind, tset, message):
    with pytest.raises(CdprlError, match=message) as exc:
        CdprEnv(ci_cfg, kind, tset)
    assert "\n" not in str(exc.value)


def test_env_checker_passes_on_the_registered_env():
    env = gymnasium.make(ENV_ID)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    # what it flags: only the unbounded observation space (encoder lengths and tensions have no a-priori
    # box; the state is the paper's raw 30 values)
    flagged = {str(w.message) for w in caught}
    assert all("infinity" in m for m in flagged), flagged
