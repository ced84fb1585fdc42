"""Behaviour policies (eq. 14, 15) and the truncated distribution they draw from."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import truncnorm

from cdprl.behaviour import ExperimentBehaviour, SimBehaviour, sample_truncated
from cdprl.errors import CdprlError


@pytest.mark.parametrize("sigma_frac", [0.25, 0.5, 1.0, 3.0])
def test_truncnorm_inverse_cdf_matches_scipy_stats(sigma_frac):
    lo, hi = 0.0, 1.2e-4
    u = np.random.default_rng(0).uniform(size=1000)
    got = sample_truncated(np.random.default_rng(0), lo, hi, 1000, "truncnorm", sigma_frac)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    s = sigma_frac * half
    want = truncnorm.ppf(u, (lo - mid) / s, (hi - mid) / s, loc=mid, scale=s)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * hi)
    assert got.min() >= lo and got.max() <= hi


def test_uniform_degenerate_and_unknown():
    x = sample_truncated(np.random.default_rng(1), -2.0, 2.0, 20000, "uniform", 0.5)
    assert -2 <= x.min() and x.max() <= 2 and abs(x.mean()) < 0.05 and abs(x.var() - 16 / 12) < 0.05
    np.testing.assert_array_equal(
        sample_truncated(np.random.default_rng(1), 3.0, 3.0, 4, "uniform", 0.5), 3.0
    )
    with pytest.raises(CdprlError, match=r"collect\.distribution: unknown 'cauchy'"):
        sample_truncated(np.random.default_rng(1), 0.0, 1.0, 4, "cauchy", 0.5)


def test_sim_behaviour_is_eq14():
    b = SimBehaviour(m_range=(0.0, 1.2e-4), eta=0.03)
    b.reset(np.random.default_rng(2))
    m = b.m[0]
    assert 0.0 <= m <= 1.2e-4
    acc = np.array([0.4, -0.2, 0.1])
    for _ in range(50):
        act = b(acc, np.zeros(3), False)
        ratio = act / (m * acc)  # (1 + eta), the same on every axis
        assert np.allclose(ratio, ratio[0]) and 0.97 <= ratio[0] <= 1.03


def test_experiment_behaviour_is_eq15():
    b = ExperimentBehaviour(m_range=(-0.02, 0.02), eta_frac=0.1)
    b.reset(np.random.default_rng(3))
    assert b.m.shape == (3,) and np.all(np.abs(b.m) <= 0.02)
    dx = np.array([1e-3, -2e-3, 5e-4])
    base = b.m * dx
    for _ in range(50):
        act = b(np.zeros(3), dx, False)
        assert np.all(np.abs(act - base) <= 0.1 * np.abs(base) + 1e-18)
    np.testing.assert_array_equal(b(np.zeros(3), dx, True), 0.0)  # no behaviour action while homing
