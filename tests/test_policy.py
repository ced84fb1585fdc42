"""Policy files: safetensors + sidecar round trip, pickle refusal, shape checks, ONNX/TorchScript parity."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from cdprl.errors import CdprlError
from cdprl.iql import IQL, IQLConfig
from cdprl.policy import export_onnx, export_torchscript, load_policy, save_policy


def _meta(hidden=(32, 32)) -> dict:
    return {
        "architecture": {"obs_dim": 30, "act_dim": 3, "hidden": list(hidden)},
        "action_scale_m": 3e-4,
        "config": {"note": "test"},
    }


@pytest.fixture
def trained(tmp_path):
    g = torch.Generator().manual_seed(0)
    mean, std = torch.randn(30, generator=g), torch.rand(30, generator=g) + 0.5
    iql = IQL(30, 3, IQLConfig(hidden=(32, 32), seed=3), mean, std)
    with torch.no_grad():  # make the outputs non-trivial (not all near 0)
        for p in iql.actor.parameters():
            p.mul_(3.0)
    save_policy(tmp_path / "pol", iql.actor.state_dict(), iql.obs_mean, iql.obs_std, _meta())
    obs = np.random.default_rng(1).normal(size=(257, 30)).astype(np.float32) * 2
    return iql, tmp_path / "pol", obs


def test_round_trip_identical_actions(trained, tmp_path):
    iql, d, obs = trained
    pol = load_policy(d)
    a = pol.act(obs)
    assert a.shape == (257, 3) and a.dtype == np.float32
    assert np.all(np.abs(a) <= 1) and a.std() > 0.1
    with torch.no_grad():
        ref = iql.actor((torch.from_numpy(obs) - iql.obs_mean) / iql.obs_std).numpy()
    np.testing.assert_array_equal(a, ref)
    np.testing.assert_array_equal(pol.act(obs[0]), a[0])
    np.testing.assert_allclose(pol.compensation_m(obs), a * 3e-4, rtol=1e-6)
    # save what was loaded, load again: same bits
    sd = {f"net.{k}": v for k, v in pol.module.state_dict().items() if k.startswith("layers")}
    sd["log_std"] = pol.log_std
    save_policy(tmp_path / "again", sd, pol.module.obs_mean, pol.module.obs_std, _meta())
    np.testing.assert_array_equal(load_policy(tmp_path / "again" / "policy.json").act(obs), a)
    with pytest.raises(CdprlError, match=r"shape \(N, 30\)"):
        pol.act(obs[:, :29])


def test_refuses_pickle(trained):
    iql, d, _ = trained
    torch.save(iql.actor.state_dict(), d / "policy.safetensors")  # a pickle under the safetensors name
    with pytest.raises(CdprlError, match="pickle") as e:
        load_policy(d)
    assert "\n" not in str(e.value)
    (d / "policy.safetensors").rename(d / "policy.pt")
    with pytest.raises(CdprlError, match=r"policy\.pt: pickle files are refused"):
        load_policy(d)


def test_checks_shapes_and_hash(trained):
    _, d, _ = trained
    side = json.loads((d / "policy.json").read_text())
    json.dump(
        {**side, "architecture": {**side["architecture"], "hidden": [64, 32]}}, open(d / "policy.json", "w")
    )
    with pytest.raises(CdprlError, match=r"layers\.0\.weight"):
        load_policy(d)
    json.dump({**side, "weights_sha256": "0" * 64}, open(d / "policy.json", "w"))
    with pytest.raises(CdprlError, match="sha256"):
        load_policy(d)
    (d / "policy.json").unlink()
    with pytest.raises(CdprlError, match="sidecar not found"):
        load_policy(d)


def test_without_log_std(trained, tmp_path):
    """has_log_std false (a deterministic actor): no log_std tensor written or expected; same actions."""
    _, d, obs = trained
    pol = load_policy(d)
    assert "has_log_std" not in pol.meta["architecture"] and pol.log_std.shape == (3,)  # older files
    sd = {f"net.{k}": v for k, v in pol.module.state_dict().items() if k.startswith("layers")}
    meta = _meta()
    meta["architecture"]["has_log_std"] = False
    save_policy(tmp_path / "det", sd, pol.module.obs_mean, pol.module.obs_std, meta)
    det = load_policy(tmp_path / "det")
    assert (
        det.log_std is None
        and "log_std" not in json.loads((tmp_path / "det/policy.json").read_text())["tensors"]
    )
    np.testing.assert_array_equal(det.act(obs), pol.act(obs))
    with pytest.raises(CdprlError, match="do not match the architecture"):  # a log_std it does not declare
        save_policy(
            tmp_path / "bad", {**sd, "log_std": pol.log_std}, pol.module.obs_mean, pol.module.obs_std, meta
        )


def test_onnx_parity(trained, tmp_path):
    import onnxruntime as ort

    _, d, obs = trained
    pol = load_policy(d)
    path = export_onnx(pol, tmp_path / "policy.onnx")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (out,) = sess.run(["action"], {"obs": obs})
    assert out.shape == (257, 3)
    assert np.abs(out - pol.act(obs)).max() < 1e-5


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
def test_torchscript_parity(trained, tmp_path):
    _, d, obs = trained
    pol = load_policy(d)
    path = export_torchscript(pol, tmp_path / "policy.ts")
    mod = torch.jit.load(str(path))
    with torch.no_grad():
        out = mod(torch.from_numpy(obs)).numpy()
    assert np.abs(out - pol.act(obs)).max() < 1e-5


@pytest.fixture
def subset(tmp_path):
    """A policy that does not read columns 27-29 (IQLConfig.actor_exclude_obs), saved as training does."""
    g = torch.Generator().manual_seed(1)
    mean, std = torch.randn(30, generator=g), torch.rand(30, generator=g) + 0.5
    iql = IQL(30, 3, IQLConfig(hidden=(32, 32), seed=4, actor_exclude_obs=(27, 28, 29)), mean, std)
    assert iql.actor_columns == list(range(27))
    with torch.no_grad():
        for p in iql.actor.parameters():
            p.mul_(3.0)
    meta = _meta()
    meta["architecture"]["input_columns"] = iql.actor_columns
    save_policy(tmp_path / "sub", iql.actor.state_dict(), mean[:27], std[:27], meta)
    obs = np.random.default_rng(2).normal(size=(65, 30)).astype(np.float32) * 2
    return iql, tmp_path / "sub", obs


def test_input_columns_select_and_ignore_the_rest(subset):
    iql, d, obs = subset
    pol = load_policy(d)
    a = pol.act(obs)  # callers pass the whole observation
    with torch.no_grad():
        ref = iql.actor((torch.from_numpy(obs[:, :27]) - iql.obs_mean[:27]) / iql.obs_std[:27]).numpy()
    np.testing.assert_array_equal(a, ref)
    other = obs.copy()
    other[:, 27:] = np.random.default_rng(3).normal(size=(65, 3)) * 100  # hidden columns: no effect
    np.testing.assert_array_equal(pol.act(other), a)
    other[:, 0] += 1.0  # a read column: an effect
    assert np.abs(pol.act(other) - a).max() > 1e-4


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
def test_input_columns_export_parity(subset, tmp_path):
    import onnxruntime as ort

    _, d, obs = subset
    pol = load_policy(d)
    sess = ort.InferenceSession(
        str(export_onnx(pol, tmp_path / "p.onnx")), providers=["CPUExecutionProvider"]
    )
    (out,) = sess.run(["action"], {"obs": obs})
    assert np.abs(out - pol.act(obs)).max() < 1e-5
    mod = torch.jit.load(str(export_torchscript(pol, tmp_path / "p.ts")))
    with torch.no_grad():
        assert np.abs(mod(torch.from_numpy(obs)).numpy() - pol.act(obs)).max() < 1e-5


def test_bad_input_columns_one_line(subset):
    _, d, _ = subset
    side = json.loads((d / "policy.json").read_text())
    side["architecture"]["input_columns"] = [0, 5, 30]
    (d / "policy.json").write_text(json.dumps(side))
    with pytest.raises(CdprlError, match=r"policy\.json: policy: input_columns .* below obs_dim 30"):
        load_policy(d)
