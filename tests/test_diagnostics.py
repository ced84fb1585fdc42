"""Filtered behaviour cloning: episode selection per trajectory (known answer)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from cdprl.diagnostics import best_episodes


def test_best_episodes_per_trajectory():
    """Two reference paths x three episodes with known constant errors: keep the best of each path."""
    steps, ids, p_ref, p = 6, [], [], []
    errors_mm = {0: 3.0, 1: 1.0, 2: 2.0, 3: 0.5, 4: 4.0, 5: 0.7}  # episodes 0-2: path A, 3-5: path B
    for e, err in errors_mm.items():
        end = np.array([1.0, 0.0, 0.0]) if e < 3 else np.array([0.0, 1.0, 0.0])
        ref = np.linspace(0, 1, steps)[:, None] * end
        ids += [e] * steps
        p_ref.append(ref)
        p.append(ref + np.array([0.0, 0.0, 1e-3 * err]))
    ds = SimpleNamespace(
        episode_ids=np.array(ids), infos={"p_ref": np.concatenate(p_ref), "p": np.concatenate(p)}
    )
    np.testing.assert_array_equal(best_episodes(ds, 1 / 3), [1, 3])
    np.testing.assert_array_equal(best_episodes(ds, 2 / 3), [1, 2, 3, 5])
    np.testing.assert_array_equal(best_episodes(ds, 0.01), [1, 3])  # at least one per path
