"""Trained policies on disk (docs/design.md §4.3): safetensors weights + JSON sidecar; load, act, export.

Directory layout: ``policy.safetensors`` (weights, never pickle) and ``policy.json`` (architecture,
observation normalisation, action scale in metres, full training config, dataset hash, reward transforms).
The deployed function is the Gaussian policy's mean (paper §3.4: evaluation uses the mean):

    a = tanh(MLP((s[cols] − obs_mean) / obs_std)) ∈ [−1, 1]^act_dim,     compensation [m] = a · action_scale_m

``cols`` (sidecar ``architecture.input_columns``; all when absent) are the observation features the policy
reads (IQLConfig.actor_exclude_obs); callers always pass the whole observation (``obs_dim`` values). With
``architecture.obs_features`` (derived features, :mod:`cdprl.features`) ``s`` is the extended observation
obs @ M and ``cols`` index into it.
With ``architecture.gain`` {feature, columns, max} (the gain head, IQLConfig.actor_gain) the network
gives a per-axis gain on the motion, and the deployed action is

    a = clip(max · tanh(MLP(...)) ⊙ s_ext[gain columns] / action_scale_m, −1, 1),

s_ext the extended observation (the feature in metres): a compensation proportional to the motion.
``architecture.has_log_std`` (default true) says whether the weights carry the state-independent ``log_std``
of a Gaussian policy; a deterministic actor, or one whose std depends on the state, has none.
"""

from __future__ import annotations

import itertools
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save_file
from torch import Tensor, nn

from cdprl.errors import CdprlError, NonFiniteError
from cdprl.features import arch_map, extended_dim, feature_map
from cdprl.io import atomic_path, sha256_file, write_json_atomic
from cdprl.weights import check_shapes, read_sidecar, read_weights

WEIGHTS, SIDECAR = "policy.safetensors", "policy.json"
FORMAT = "cdprl-policy"
FORMAT_VERSION = 1
_PICKLE_SUFFIXES = (".pt", ".pth", ".pkl", ".pickle", ".ckpt", ".bin")


class DeterministicActor(nn.Module):
    """Raw observation (N, obs_dim) → mean action (N, act_dim) in [−1, 1]; column selection and
    normalisation inside."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: tuple[int, ...],
        columns: list[int] | None = None,
        derived: np.ndarray | None = None,
        gain_map: np.ndarray | None = None,
    ) -> None:
        super().__init__()
        cols = list(range(obs_dim)) if columns is None else [int(c) for c in columns]
        n_in = len(cols)
        sizes = [n_in, *hidden, act_dim]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(sizes))
        self.register_buffer("obs_mean", torch.zeros(n_in))
        self.register_buffer("obs_std", torch.ones(n_in))
        self.features = derived is not None and np.asarray(derived).size > 0
        if self.features:  # extended observation and column choice in one linear map, obs @ M[:, cols]
            m = torch.from_numpy(feature_map(obs_dim, derived)[:, cols]).float()
            self.register_buffer("in_map", m, persistent=False)
        self.select = n_in < obs_dim and not self.features
        self.register_buffer("columns", torch.tensor(cols, dtype=torch.long), persistent=False)
        self.gain = gain_map is not None  # gain head: the action is tanh(f) ⊙ (obs @ gain_map), clipped
        if self.gain:
            self.register_buffer("gain_map", torch.from_numpy(np.asarray(gain_map)).float(), persistent=False)

    def inputs(self, obs: Tensor) -> Tensor:
        """Raw observations (N, obs_dim) → the network's normalised input (N, n_in)."""
        if self.features:
            obs = obs @ self.in_map
        elif self.select:
            obs = obs.index_select(-1, self.columns)
        return (obs - self.obs_mean) / self.obs_std

    def forward(self, obs: Tensor) -> Tensor:
        x = self.inputs(obs)
        for layer in self.layers[:-1]:
            x = torch.relu(layer(x))
        t = torch.tanh(self.layers[-1](x))
        return (t * (obs @ self.gain_map)).clamp(-1.0, 1.0) if self.gain else t


def gain_map(arch: dict[str, Any], action_scale_m: float) -> np.ndarray | None:
    """(obs_dim, act_dim) map of the raw observation to the gain head's max · u (``architecture.gain``),
    validated; None without a gain head."""
    gain = arch.get("gain")
    if gain is None:
        return None
    obs_dim, act_dim, d = int(arch["obs_dim"]), int(arch["act_dim"]), arch_map(arch)
    cols = [int(c) for c in gain.get("columns", [])] if isinstance(gain, dict) else []
    g_max = gain.get("max") if isinstance(gain, dict) else None
    if d is None or len(cols) != act_dim or not all(obs_dim <= c < extended_dim(obs_dim, d) for c in cols):
        raise CdprlError(f"policy: gain columns {cols} must be {act_dim} derived-feature columns")
    if not isinstance(g_max, int | float) or not g_max > 0 or not action_scale_m > 0:
        raise CdprlError(f"policy: gain max {g_max!r} and action_scale_m {action_scale_m!r} must be > 0")
    return feature_map(obs_dim, d)[:, cols] * (float(g_max) / action_scale_m)


def expected_shapes(arch: dict[str, Any]) -> dict[str, list[int]]:
    """Tensor name → shape implied by the sidecar's architecture."""
    n_in = len(input_columns(arch))
    sizes = [n_in, *(int(h) for h in arch["hidden"]), int(arch["act_dim"])]
    shapes = {"obs_mean": [sizes[0]], "obs_std": [sizes[0]]}
    if has_log_std(arch):
        shapes["log_std"] = [sizes[-1]]
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        shapes[f"layers.{i}.weight"] = [b, a]
        shapes[f"layers.{i}.bias"] = [b]
    return shapes


def has_log_std(arch: dict[str, Any]) -> bool:
    """Whether the weights hold a state-independent ``log_std`` (sidecar ``has_log_std``, default true)."""
    flag = arch.get("has_log_std", True)
    if not isinstance(flag, bool):
        raise CdprlError(f"policy: has_log_std must be true or false, got {flag!r}")
    return flag


def input_columns(arch: dict[str, Any]) -> list[int]:
    """Columns of the (extended) observation the network reads (``input_columns``, default all), validated."""
    feats = arch.get("obs_features", ())
    n = extended_dim(int(arch["obs_dim"]), arch_map(arch))
    cols = arch.get("input_columns")
    if cols is None:
        return list(range(n))
    cols = [int(c) for c in cols]
    if not cols and arch.get("gain") is not None:
        return cols  # a gain head without inputs: a constant gain
    if not cols or sorted(set(cols)) != cols or cols[0] < 0 or cols[-1] >= n:
        what = f"obs_dim {n}" if not feats else f"the extended observation's {n} (obs_features {list(feats)})"
        raise CdprlError(f"policy: input_columns {cols} must be increasing indices below {what}")
    return cols


@dataclass
class Policy:
    """A loaded policy: ``act(obs)`` gives the mean action in [−1, 1] for raw observations."""

    module: DeterministicActor
    meta: dict[str, Any]
    log_std: Tensor | None  # None for a policy without a state-independent log-std (has_log_std false)
    source: str = "policy"  # the weights file it was loaded from (named in errors)

    @property
    def obs_dim(self) -> int:
        return int(self.meta["architecture"]["obs_dim"])

    @property
    def act_dim(self) -> int:
        return int(self.meta["architecture"]["act_dim"])

    @property
    def action_scale_m(self) -> float:
        return float(self.meta["action_scale_m"])

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """obs (N, obs_dim) (or (obs_dim,)) → action (N, act_dim) float32 in [−1, 1].

        A non-finite observation or action raises :class:`NonFiniteError` naming :attr:`source` and the
        observation row (step) ``i``: nothing non-finite leaves the policy.
        """
        obs = np.asarray(obs, dtype=np.float32)
        single = obs.ndim == 1
        obs2 = obs[None] if single else obs
        if obs2.ndim != 2 or obs2.shape[1] != self.obs_dim:
            raise CdprlError(f"policy: observations must have shape (N, {self.obs_dim}), got {obs.shape}")
        _check_finite(obs2, f"{self.source}: non-finite observation")
        out = self.module(torch.from_numpy(np.ascontiguousarray(obs2))).numpy()
        _check_finite(out, f"{self.source}: non-finite action")
        return out[0] if single else out

    @torch.no_grad()
    def inputs(self, obs: np.ndarray) -> np.ndarray:
        """obs (N, obs_dim) → the network's normalised input (N, n_in) float32 (diagnostics)."""
        obs = np.ascontiguousarray(np.asarray(obs, dtype=np.float32))
        return self.module.inputs(torch.from_numpy(obs)).numpy()

    def compensation_m(self, obs: np.ndarray) -> np.ndarray:
        """Compensation in metres, act(obs) · action_scale_m (docs/design.md §3.8: |act| < 0.3 mm)."""
        return self.act(obs).astype(np.float64) * self.action_scale_m


def _check_finite(x: np.ndarray, what: str) -> None:
    """Raise :class:`NonFiniteError` ``what ... at observation step i of n`` for the first row of ``x``
    (n, d) holding a NaN or an infinity."""
    bad = ~np.isfinite(x).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        vals = ", ".join(f"{float(v):.4g}" for v in x[i][~np.isfinite(x[i])][:3])
        raise NonFiniteError(f"{what} ({vals}) at observation step {i} of {len(x)}")


def save_policy(
    out_dir: str | os.PathLike,
    actor_state: dict[str, Tensor],
    obs_mean: Tensor,
    obs_std: Tensor,
    meta: dict[str, Any],
) -> Path:
    """Write policy.safetensors + policy.json; ``actor_state``: GaussianPolicy state dict (net.*, log_std;
    no log_std when ``architecture.has_log_std`` is false).

    ``meta`` must hold ``architecture`` {obs_dim, act_dim, hidden, ...} and ``action_scale_m``; any other
    keys (config, dataset hash, reward transforms, normalisation settings) are copied into the sidecar.
    """
    out = Path(out_dir)

    def cpu(t: Tensor) -> Tensor:  # a float32 CPU copy, whatever device the training used
        return t.detach().to("cpu", torch.float32).contiguous().clone()

    tensors = {k.removeprefix("net."): cpu(v) for k, v in actor_state.items()}
    tensors["obs_mean"] = cpu(obs_mean)
    tensors["obs_std"] = cpu(obs_std)
    shapes = expected_shapes(meta["architecture"])
    got = {k: list(v.shape) for k, v in tensors.items()}
    if got != shapes:
        raise CdprlError(f"{out}: policy tensors {got} do not match the architecture {shapes}")
    with atomic_path(out / WEIGHTS) as tmp:
        save_file(tensors, str(tmp), metadata={"format": FORMAT})
    sidecar = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        **meta,
        "tensors": shapes,
        "obs_normalization": {
            **meta.get("obs_normalization", {}),
            "mean": tensors["obs_mean"].tolist(),
            "std": tensors["obs_std"].tolist(),
        },
        "weights_sha256": sha256_file(out / WEIGHTS),
    }
    write_json_atomic(out / SIDECAR, sidecar)
    return out


def _positive_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x >= 1


def check_architecture(arch: Any, act_dim: int | None = None) -> None:
    """The sidecar's ``architecture``: obs_dim and act_dim positive integers (act_dim equal to ``act_dim``
    when given), hidden a list of positive integer widths (empty: a linear policy)."""
    if not isinstance(arch, dict):
        raise CdprlError(f"policy: architecture must be an object, got {arch!r}")
    for key in ("obs_dim", "act_dim", "hidden"):
        if key not in arch:
            raise CdprlError(f"policy: architecture.{key} missing")
    for key in ("obs_dim", "act_dim"):
        if not _positive_int(arch[key]):
            raise CdprlError(f"policy: architecture.{key} = {arch[key]!r} must be a positive integer")
    hidden = arch["hidden"]
    if not isinstance(hidden, list) or not all(_positive_int(h) for h in hidden):
        raise CdprlError(f"policy: architecture.hidden = {hidden!r} must be a list of positive integers")
    if act_dim is not None and arch["act_dim"] != act_dim:
        raise CdprlError(
            f"policy: architecture.act_dim = {arch['act_dim']}, the controller needs {act_dim} "
            "(one compensation per axis x, y, z)"
        )


def load_policy(path: str | os.PathLike, act_dim: int | None = None) -> Policy:
    """Load a policy directory (or its policy.json); checks format, architecture, hash and every tensor
    shape. ``act_dim``: the action size the caller needs (3 for this robot's controllers), refused else."""
    path = Path(path)
    d = path.parent if path.suffix == ".json" else path
    side, weights = d / SIDECAR, d / WEIGHTS
    if not side.is_file():
        raise CdprlError(f"{side}: policy sidecar not found")
    if not weights.is_file():
        pickles = sorted(p.name for p in d.glob("*") if p.suffix in _PICKLE_SUFFIXES)
        extra = f" (found {', '.join(pickles)}: pickle files are refused)" if pickles else ""
        raise CdprlError(f"{weights}: policy weights not found{extra}")
    meta = read_sidecar(side, FORMAT, ("architecture", "action_scale_m", "weights_sha256"))
    tensors = read_weights(weights, meta["weights_sha256"], SIDECAR)
    arch = meta["architecture"]
    try:
        check_architecture(arch, act_dim)
        scale = meta["action_scale_m"]
        if isinstance(scale, bool) or not isinstance(scale, int | float) or not 0 < scale < float("inf"):
            raise CdprlError(f"policy: action_scale_m = {scale!r} must be a positive number of metres")
        cols = input_columns(arch)
        has_log_std(arch)
        gains = gain_map(arch, float(scale))
        feats = arch_map(arch)
        shapes = expected_shapes(arch)
    except CdprlError as exc:
        raise CdprlError(f"{side}: {exc}") from None
    except (TypeError, ValueError, KeyError, AttributeError) as exc:  # a value of the wrong type
        why = " ".join(f"{type(exc).__name__}: {exc}".split())
        raise CdprlError(f"{side}: malformed architecture ({why})") from None
    check_shapes(weights, tensors, shapes)
    module = DeterministicActor(
        int(arch["obs_dim"]), int(arch["act_dim"]), tuple(arch["hidden"]), cols, feats, gains
    )
    module.load_state_dict({k: v for k, v in tensors.items() if k != "log_std"})
    module.eval()
    return Policy(module=module, meta=meta, log_std=tensors.get("log_std"), source=str(weights))


# ----------------------------------------------------------------------------------------------- export


def export_torchscript(policy: Policy, path: str | os.PathLike) -> Path:
    """TorchScript (traced) module for libtorch/C++: raw obs (N, obs_dim) float32 → mean action (N, act_dim).

    torch 2.13 marks torch.jit deprecated (in favour of torch.export); the format still loads in libtorch,
    so the warning is silenced here. ONNX (:func:`export_onnx`) is the forward-looking deployment format.
    """
    path = Path(path)
    example = torch.zeros(2, policy.obs_dim)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        with torch.no_grad():
            traced = torch.jit.trace(policy.module, example)
        with atomic_path(path) as tmp:
            torch.jit.save(traced, str(tmp))
    return path


def export_onnx(policy: Policy, path: str | os.PathLike, opset: int = 17) -> Path:
    """ONNX graph, node by node: [Gather | MatMul (features)], Sub, Div, (Gemm, Relu)*, Gemm, Tanh
    [, MatMul, Mul, Clip (gain head)]; input "obs" [N, obs_dim]."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    sd = {k: v.detach().numpy().astype(np.float32) for k, v in policy.module.state_dict().items()}
    n_layers = len(policy.module.layers)
    inits = [
        numpy_helper.from_array(sd["obs_mean"], "obs_mean"),
        numpy_helper.from_array(sd["obs_std"], "obs_std"),
    ]
    nodes, x_in = [], "obs"
    if policy.module.features:
        inits.append(numpy_helper.from_array(policy.module.in_map.numpy(), "in_map"))
        nodes.append(helper.make_node("MatMul", ["obs", "in_map"], ["obs_sel"]))
        x_in = "obs_sel"
    elif policy.module.select:
        inits.append(numpy_helper.from_array(policy.module.columns.numpy().astype(np.int64), "columns"))
        nodes.append(helper.make_node("Gather", ["obs", "columns"], ["obs_sel"], axis=1))
        x_in = "obs_sel"
    nodes += [
        helper.make_node("Sub", [x_in, "obs_mean"], ["x_c"]),
        helper.make_node("Div", ["x_c", "obs_std"], ["h0"]),
    ]
    x = "h0"
    for i in range(n_layers):
        w, b = f"layers.{i}.weight", f"layers.{i}.bias"
        inits += [numpy_helper.from_array(sd[w], w), numpy_helper.from_array(sd[b], b)]
        nodes.append(helper.make_node("Gemm", [x, w, b], [f"z{i}"], transB=1))
        x = f"z{i}"
        if i < n_layers - 1:
            nodes.append(helper.make_node("Relu", [x], [f"h{i + 1}"]))
            x = f"h{i + 1}"
    if policy.module.gain:
        inits += [
            numpy_helper.from_array(policy.module.gain_map.numpy(), "gain_map"),
            numpy_helper.from_array(np.float32(-1.0), "lo"),
            numpy_helper.from_array(np.float32(1.0), "hi"),
        ]
        nodes += [
            helper.make_node("Tanh", [x], ["t"]),
            helper.make_node("MatMul", ["obs", "gain_map"], ["u"]),
            helper.make_node("Mul", ["t", "u"], ["a_raw"]),
            helper.make_node("Clip", ["a_raw", "lo", "hi"], ["action"]),
        ]
    else:
        nodes.append(helper.make_node("Tanh", [x], ["action"]))
    graph = helper.make_graph(
        nodes,
        "cdprl_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", policy.obs_dim])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["N", policy.act_dim])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", opset)], producer_name="cdprl")
    model.ir_version = 8
    onnx.checker.check_model(model)
    path = Path(path)
    with atomic_path(path) as tmp:
        onnx.save(model, str(tmp))
    return path
