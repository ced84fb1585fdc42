"""cdprl bench iql: the fp32 efficiency figure's arithmetic."""

from __future__ import annotations

import pytest

from cdprl.bench.iql import fp32_efficiency
from cdprl.errors import CdprlError


def test_fp32_efficiency_is_the_ratio_of_the_rates():
    assert fp32_efficiency(71.6, 105.0) == pytest.approx(71.6 / 105.0)  # 0.682
    assert fp32_efficiency(85.0, 100.0) == pytest.approx(0.85)
    assert fp32_efficiency(50.0, 50.0) == 1.0


def test_fp32_efficiency_needs_a_positive_cap():
    for cap in (0.0, -1.0, float("nan")):
        with pytest.raises(CdprlError, match="fp32_gemm_cap_steps_per_s"):
            fp32_efficiency(10.0, cap)
