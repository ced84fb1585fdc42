"""Derived observation features: linear maps of the §2.4 state that a network may read besides it.

The state of an m-cable robot has 3 m + 6 values (30 for eight cables; :mod:`cdprl.rollout`):
encoders at t_{k-1} (columns 0 .. m-1, m), encoders at t_k (m .. 2m-1), the reference position when the
decided action completes (2m .. 2m+2, m), measured tensions (2m+3 .. 3m+2, N) and the action to be
performed / bound (3m+3 .. 3m+5). A derived feature is appended after these columns:

* ``enc_delta``: encoders at t_k minus encoders at t_{k-1} (m values, m per action cycle), the cable
  velocity x dt_action. It carries the motion of the reference (what eq. 15's dx_ref is made of) without
  the absolute encoder values, from which the cumulative compensation (and with it the behaviour
  episode's coefficient m) can be read.

Every feature is linear, so the extended observation is ``obs @ M`` with ``M = [I | D]``
(:func:`feature_map`): the same matrix in training, in the loaded policy and in its ONNX/TorchScript export.
Network inputs then select columns of the extended vector (``IQLConfig.actor_exclude_obs`` /
``critic_exclude_obs`` index into it).
"""

from __future__ import annotations

import numpy as np

from cdprl.errors import CdprlError

__all__ = ["FEATURES", "extend", "extended_dim", "feature_map"]


def _cables(obs_dim: int) -> int:
    m, rem = divmod(obs_dim - 6, 3)
    if rem or m < 1:
        raise CdprlError(f"features: an observation of {obs_dim} values is not a 3 m + 6 state")
    return m


def _enc_delta(obs_dim: int) -> np.ndarray:
    m = _cables(obs_dim)
    d = np.zeros((obs_dim, m))
    d[np.arange(m), np.arange(m)] = -1.0
    d[m + np.arange(m), np.arange(m)] = 1.0
    return d


FEATURES = {"enc_delta": _enc_delta}


def _check(names) -> tuple[str, ...]:
    names = tuple(str(n) for n in names)
    for n in names:
        if n not in FEATURES:
            raise CdprlError(f"obs_features: unknown feature '{n}' (choose from {sorted(FEATURES)})")
    if len(set(names)) != len(names):
        raise CdprlError(f"obs_features: a feature is listed twice in {list(names)}")
    return names


def feature_map(obs_dim: int, names) -> np.ndarray:
    """M (obs_dim, extended_dim): the extended observation is obs @ M = [obs | features...]."""
    blocks = [np.eye(obs_dim)] + [FEATURES[n](obs_dim) for n in _check(names)]
    return np.hstack(blocks)


def extended_dim(obs_dim: int, names) -> int:
    """Length of the extended observation."""
    return obs_dim + sum(FEATURES[n](obs_dim).shape[1] for n in _check(names))


def extend(obs: np.ndarray, names) -> np.ndarray:
    """[obs | derived features] for observations (..., obs_dim); ``obs`` itself when ``names`` is empty."""
    names = _check(names)
    if not names:
        return obs
    obs = np.asarray(obs)
    return np.concatenate([obs] + [obs @ FEATURES[n](obs.shape[-1]).astype(obs.dtype) for n in names], -1)
