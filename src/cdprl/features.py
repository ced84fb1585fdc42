"""Derived observation features: linear maps of the §2.4 state that a network may read besides it.

The state of an m-cable robot has 3 m + 6 values, its parts named and laid out by :mod:`cdprl.state`
(encoders at t_{k-1} and at t_k, the reference, the tensions, the action to be performed). A derived
feature is appended after these columns:

* ``enc_delta``: encoders at t_k minus encoders at t_{k-1} (m values, m per action cycle), the cable
  velocity x dt_action. It carries the motion of the reference (what eq. 15's dx_ref is made of) without
  the absolute encoder values, from which the cumulative compensation (and with it the behaviour
  episode's coefficient m) can be read.
* ``xyz_delta``: the same motion in Cartesian coordinates, J^+ (enc_k - enc_{k-1}) (3 values, m), with
  J the translational part of the nominal length Jacobian dl/dq (eq. 1) at the robot's home pose and J^+
  its pseudo-inverse: the commanded platform displacement over the last action cycle, linearised at
  home. It needs the robot model (the dataset's robot) and is the input on which eq. (15)'s
  per-axis compensation act_j = m_j dx_j is a linear function.

Every feature is linear, so the extended observation is ``obs @ M`` with ``M = [I | D]``
(:func:`feature_map`); D (:func:`derived_map`) is computed once when training starts and stored in the
policy's and the critics' sidecars, so the loaded policy, its ONNX/TorchScript export and the critics
apply the same matrix without the robot model.
Network inputs then select columns of the extended vector (``IQLConfig.actor_exclude_obs`` /
``critic_exclude_obs`` index into it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from cdprl.errors import CdprlError
from cdprl.state import cables, layout

if TYPE_CHECKING:
    from cdprl.robot import Robot

__all__ = [
    "FEATURES",
    "ROBOT_FEATURES",
    "arch_entries",
    "arch_map",
    "derived_map",
    "extend",
    "extended_dim",
    "feature_columns",
    "feature_map",
]


def _enc_delta(obs_dim: int, robot: Robot | None = None) -> np.ndarray:
    m = cables(obs_dim)
    parts = layout(m)
    d = np.zeros((obs_dim, m))
    d[list(parts["encoders_prev"]), np.arange(m)] = -1.0
    d[list(parts["encoders"]), np.arange(m)] = 1.0
    return d


def _xyz_delta(obs_dim: int, robot: Robot | None = None) -> np.ndarray:
    from cdprl.kinematics import length_jacobian

    if robot is None:
        raise CdprlError("obs_features: 'xyz_delta' needs the robot model (the dataset names none)")
    m = cables(obs_dim)
    if m != robot.n_cables:
        raise CdprlError(
            f"obs_features: {m} encoders in the state, {robot.n_cables} cables on '{robot.name}'"
        )
    jt = length_jacobian(robot, np.asarray(robot.home, float))[:, :3]  # (m, 3): dl = J dp
    return _enc_delta(obs_dim) @ np.linalg.pinv(jt).T  # (obs_dim, 3): J^+ (enc_k - enc_{k-1})


FEATURES = {"enc_delta": _enc_delta, "xyz_delta": _xyz_delta}  # columns: cdprl.state.FEATURE_WIDTHS
ROBOT_FEATURES = frozenset({"xyz_delta"})  # features that need the robot model


def _check(names) -> tuple[str, ...]:
    names = tuple(str(n) for n in names)
    for n in names:
        if n not in FEATURES:
            raise CdprlError(f"obs_features: unknown feature '{n}' (choose from {sorted(FEATURES)})")
    if len(set(names)) != len(names):
        raise CdprlError(f"obs_features: a feature is listed twice in {list(names)}")
    return names


def derived_map(obs_dim: int, names, robot: Robot | None = None) -> np.ndarray:
    """D (obs_dim, k): the derived features ``names`` are obs @ D (k = 0 when ``names`` is empty)."""
    blocks = [FEATURES[n](obs_dim, robot) for n in _check(names)]
    return np.hstack(blocks) if blocks else np.zeros((obs_dim, 0))


def feature_columns(obs_dim: int, names, name: str) -> list[int]:
    """Columns of the derived feature ``name`` in the extended observation [obs | features ``names``]."""
    names = _check(names)
    if name not in names:
        raise CdprlError(f"obs_features: '{name}' is not among the derived features {list(names)}")
    return list(layout(cables(obs_dim), names)[name])


def feature_map(obs_dim: int, derived: np.ndarray) -> np.ndarray:
    """M (obs_dim, obs_dim + k) = [I | D]: the extended observation is obs @ M = [obs | obs @ D]."""
    return np.hstack([np.eye(obs_dim), np.asarray(derived, float).reshape(obs_dim, -1)])


def extended_dim(obs_dim: int, derived: np.ndarray | None) -> int:
    """Length of the extended observation for the derived map D (None: no derived features)."""
    return obs_dim + (0 if derived is None else np.asarray(derived).reshape(obs_dim, -1).shape[1])


def extend(obs: np.ndarray, derived: np.ndarray | None) -> np.ndarray:
    """[obs | obs @ D] for observations (..., obs_dim); ``obs`` itself when D is None or has no column."""
    if derived is None or np.asarray(derived).size == 0:
        return obs
    obs = np.asarray(obs)
    return np.concatenate([obs, obs @ np.asarray(derived).astype(obs.dtype)], -1)


def arch_entries(names, derived: np.ndarray) -> dict:
    """The sidecar entries (policy and critics ``architecture``) recording the derived features."""
    if not names:
        return {}
    return {"obs_features": list(names), "obs_feature_map": np.asarray(derived).tolist()}


def arch_map(arch: dict) -> np.ndarray | None:
    """D of a sidecar ``architecture`` (None without derived features); a sidecar that names robot-free
    features only may omit the matrix, it is rebuilt from the names."""
    names = tuple(arch.get("obs_features", ()))
    if not names:
        return None
    obs_dim = int(arch["obs_dim"])
    if "obs_feature_map" in arch:
        d = np.asarray(arch["obs_feature_map"], dtype=float)
        if d.ndim != 2 or d.shape[0] != obs_dim or not np.isfinite(d).all():
            raise CdprlError(f"obs_feature_map: must be a finite ({obs_dim}, k) matrix, got shape {d.shape}")
        return d
    if set(names) & ROBOT_FEATURES:
        raise CdprlError(f"obs_features {list(names)}: the sidecar lacks obs_feature_map")
    return derived_map(obs_dim, names)
