"""Behaviour policies that explore the compensation space for the offline datasets (paper §3.5, §4.1).

Each returns the position compensation act (3,) [m] to execute for one action cycle, from reference
quantities only (the behaviour policies are open loop in the state):

* simulation, eq. (14): act = (1 + eta) m a, with a the reference acceleration [m/s^2], m [s^2] drawn once
  per episode on ``m_range`` and eta drawn per action on [-eta, eta];
* experiment, eq. (15): act_j = m_j dx_j + eta_j per axis j, with dx the reference displacement over the
  action cycle [m], m_j per episode on ``m_range`` and eta_j per action on [-f m_j dx_j, f m_j dx_j]
  (f = ``eta_frac``); no behaviour action on a homing segment. Beyond the paper (exploration that varies
  within an episode): ``redraw_cycles`` = N > 0 redraws m every N action cycles; ``walk_frac`` = w > 0
  lets m follow a random walk, m += N(0, (w h)^2) per cycle (h the half-width of ``m_range``), reflected
  at the range's ends.

"Truncated distribution" [32]: a normal centred on the interval with sigma = ``sigma_frac`` x half-width,
truncated to the interval (or uniform), sampled by inverse CDF from the episode's generator:
x = mid + sigma Phi^-1(Phi(a) + u (Phi(b) - Phi(a))), with Phi from ``math.erfc`` and Phi^-1 from
``statistics.NormalDist`` (Wichura's AS241, ~1e-16 relative): the standard library, because scipy.special
costs ~0.3 s of import in every collection process (scipy.stats ~1.5 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist
from typing import ClassVar

import numpy as np

from cdprl.errors import CdprlError

__all__ = ["ExperimentBehaviour", "SimBehaviour", "sample_truncated"]

_STANDARD_NORMAL = NormalDist()


def sample_truncated(
    rng: np.random.Generator, lo: float, hi: float, size, dist: str, sigma_frac: float
) -> np.ndarray:
    """Draw from the truncated distribution on [lo, hi] (``truncnorm`` or ``uniform``)."""
    u = rng.uniform(size=size)
    if hi <= lo:
        return np.full(size, lo, dtype=float)
    if dist == "uniform":
        return lo + (hi - lo) * u
    if dist != "truncnorm":
        raise CdprlError(f"collect.distribution: unknown '{dist}' (truncnorm | uniform)")
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    sigma = sigma_frac * half
    a, b = (lo - mid) / sigma, (hi - mid) / sigma  # symmetric, |a| = 1 / sigma_frac: no tail cancellation
    pa, pb = (0.5 * math.erfc(-x / math.sqrt(2.0)) for x in (a, b))
    inv = _STANDARD_NORMAL.inv_cdf
    # scalar math (one to three draws per action cycle: numpy's per-call cost would dominate), the same
    # IEEE operations as the array form mid + sigma * inv(pa + u (pb - pa)) clipped to [lo, hi]
    x = [min(max(mid + sigma * inv(pa + v * (pb - pa)), lo), hi) for v in u.ravel().tolist()]
    return np.array(x).reshape(np.shape(u))


@dataclass
class _Behaviour:
    """Shared: the coefficient m (``m_size`` values), drawn per episode and, with ``redraw_cycles`` or
    ``walk_frac`` (module docstring; 0 = the paper), varied within it; the truncated draws."""

    m_range: tuple[float, float]
    dist: str = "truncnorm"
    sigma_frac: float = 0.5
    redraw_cycles: int = 0
    walk_frac: float = 0.0
    m_size = 1
    _noise: ClassVar[tuple[str, ...]] = ()  # the subclass's noise settings, checked finite and >= 0

    def __post_init__(self) -> None:
        lo, hi = (float(x) for x in self.m_range)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise CdprlError(f"collect: m_range {list(self.m_range)} must be finite with low <= high")
        for name in ("sigma_frac", "walk_frac", *self._noise):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0) or (name == "sigma_frac" and v == 0):
                raise CdprlError(f"collect: {name} = {v} must be a finite number >= 0 (sigma_frac > 0)")
        if self.redraw_cycles < 0 or self.walk_frac < 0 or (self.redraw_cycles and self.walk_frac):
            raise CdprlError(
                "collect: m_redraw_cycles and m_walk_frac must be >= 0 and not both set "
                f"(got {self.redraw_cycles}, {self.walk_frac})"
            )

    def draw(self, lo: float, hi: float, size: int) -> np.ndarray:
        return sample_truncated(self.rng, lo, hi, size, self.dist, self.sigma_frac)

    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.m = self.draw(*self.m_range, self.m_size)
        self.cycle = 0

    def vary_m(self) -> None:
        """The within-episode change of m for the current action cycle (called after its noise draws;
        no draw at all when neither variation is set, so eq. 14/15 keep their random streams)."""
        if not (self.redraw_cycles or self.walk_frac):
            return
        if self.redraw_cycles and self.cycle % self.redraw_cycles == 0 and self.cycle:
            self.m = self.draw(*self.m_range, self.m_size)
        elif self.walk_frac:
            lo, hi = self.m_range
            m = self.m + self.rng.normal(0.0, self.walk_frac * 0.5 * (hi - lo), self.m_size)
            m = np.where(m > hi, 2 * hi - m, m)  # reflect at the ends (a step is far below the width)
            self.m = np.clip(np.where(m < lo, 2 * lo - m, m), lo, hi)
        self.cycle += 1


@dataclass
class SimBehaviour(_Behaviour):
    """Eq. (14): act = (1 + eta) m a_ref."""

    eta: float = 0.03
    _noise = ("eta",)

    def __call__(self, acc_ref: np.ndarray, dx_ref: np.ndarray, homing: bool) -> np.ndarray:
        eta = self.draw(-self.eta, self.eta, 1)[0]
        self.vary_m()
        return (1.0 + eta) * self.m[0] * np.asarray(acc_ref[:3], float)


@dataclass
class ExperimentBehaviour(_Behaviour):
    """Eq. (15): act_j = m_j dx_j + eta_j, eta_j on [-f m_j dx_j, f m_j dx_j]; zero on homing segments."""

    eta_frac: float = 0.1
    m_size = 3
    _noise = ("eta_frac",)

    def __call__(self, acc_ref: np.ndarray, dx_ref: np.ndarray, homing: bool) -> np.ndarray:
        xi = self.draw(-self.eta_frac, self.eta_frac, 3)
        self.vary_m()
        if homing:
            return np.zeros(3)
        base = self.m * np.asarray(dx_ref[:3], float)
        return base + xi * np.abs(base)
