"""Collection on real (tiny) rollouts: the shard file obeys the dataset contract and the paper's reward.

Config: config/ci.yaml with ``collect.linear.repeats`` = 1 (two linear episodes of 300 x 10 ms), so
every shard here takes a few seconds.  The files are read with h5py directly where the point is that
other tools can do the same (d3rlpy's MDPDataset).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from cdprl.collect import collect_shard, finalise
from cdprl.config import load_config, merge_config_files
from cdprl.dataset import read_dataset
from cdprl.errors import CdprlError

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.timeout(300)


def ci_config(**collect: Any) -> dict[str, Any]:
    """config/ci.yaml with a dict override of collect.linear (default: one repeat = two episodes)."""
    raw = merge_config_files([REPO / "config" / "ci.yaml"])
    raw["collect"]["linear"].update({"repeats": 1, **collect})
    return load_config(raw, source="config/ci.yaml + test override")


@pytest.fixture(scope="module")
def cfg() -> dict[str, Any]:
    return ci_config()


@pytest.fixture(scope="module")
def shard(cfg: dict[str, Any], tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """One shard holding every episode of the linear set: (path, collect_shard summary)."""
    out = tmp_path_factory.mktemp("collect") / "linear_0.h5"
    summary = collect_shard(cfg, "linear", 0, 1, out, progress=False)
    return out, summary


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with h5py.File(path, "r") as f:
        out = {k: f[k][()] for k in f if isinstance(f[k], h5py.Dataset)}
        out.update({f"infos/{k}": f["infos"][k][()] for k in f["infos"]})
    return out


def _episodes(a: dict[str, np.ndarray]) -> dict[bytes, dict[str, np.ndarray]]:
    """Episodes keyed by their first observation (bytes), each a dict of its rows (episode_ids dropped)."""
    ids = a["episode_ids"]
    out = {}
    for e in np.unique(ids):
        rows = ids == e
        ep = {k: v[rows] for k, v in a.items() if k != "episode_ids"}
        out[ep["observations"][0].tobytes()] = ep
    return out


def test_summary_and_episode_count(shard: tuple[Path, dict[str, Any]], cfg: dict[str, Any]) -> None:
    path, summary = shard
    d = read_dataset(path)
    steps = cfg["collect"]["linear"]["steps"]
    assert summary["episodes"] == d.n_episodes == 2
    assert summary["transitions"] == d.n
    assert summary["content_hash"] == d.content_hash
    if summary["terminated"] == 0:  # full-length episodes; a terminated one stops early
        assert d.n == 2 * steps
    assert d.n <= 2 * steps
    assert d.reward_transform == (1.0, 0.0)  # shards hold raw rewards


def test_next_observations_follow_observations(shard: tuple[Path, dict[str, Any]]) -> None:
    a = _arrays(shard[0])
    ids = a["episode_ids"]
    same = ids[1:] == ids[:-1]
    assert same.sum() == ids.size - np.unique(ids).size
    np.testing.assert_array_equal(a["next_observations"][:-1][same], a["observations"][1:][same])
    # and a new episode does not continue the previous one's last observation
    assert not np.array_equal(a["next_observations"][:-1][~same], a["observations"][1:][~same])


def test_rewards_recomputed_from_infos(shard: tuple[Path, dict[str, Any]], cfg: dict[str, Any]) -> None:
    """Eq. (10) in mm: r = -||p - p_ref|| - c ||executed||^2 (p at the end of the action cycle)."""
    a = _arrays(shard[0])
    c = float(cfg["mdp"]["reward_action_weight"])
    assert c == 10.0
    err_mm = 1e3 * np.linalg.norm(a["infos/p"] - a["infos/p_ref"], axis=1)
    act_mm2 = np.sum((1e3 * a["infos/executed"]) ** 2, axis=1)
    r = -err_mm - c * act_mm2
    np.testing.assert_allclose(a["rewards"], r.astype(np.float32), rtol=1e-5, atol=1e-5)
    assert np.all(a["rewards"] <= 0) and np.ptp(a["rewards"]) > 0
    # the action term is really exercised: executed compensation is non-zero somewhere
    assert np.max(act_mm2) > 0


def test_episode_ends_and_actions(shard: tuple[Path, dict[str, Any]]) -> None:
    a = _arrays(shard[0])
    ids = a["episode_ids"]
    is_end = np.r_[ids[1:] != ids[:-1], True]
    done = a["terminals"] | a["timeouts"]
    np.testing.assert_array_equal(done, is_end)
    assert not np.any(a["terminals"] & a["timeouts"])
    assert a["actions"].dtype == np.float32 and a["actions"].shape[1] == 3
    assert np.all(np.abs(a["actions"]) <= 1.0)
    assert np.max(np.abs(a["actions"])) > 0.0


def test_loads_into_d3rlpy(shard: tuple[Path, dict[str, Any]]) -> None:
    d3rlpy = pytest.importorskip("d3rlpy")
    with h5py.File(shard[0], "r") as f:
        ds = d3rlpy.dataset.MDPDataset(
            observations=f["observations"][()],
            actions=f["actions"][()],
            rewards=f["rewards"][()],
            terminals=f["terminals"][()],
            timeouts=f["timeouts"][()],
        )
        rewards = f["rewards"][()]
        n_ep = np.unique(f["episode_ids"][()]).size
    assert len(ds.episodes) == n_ep
    # every row arrives, in order (d3rlpy's transition_count leaves out the last row of time-out episodes)
    assert sum(ep.size() for ep in ds.episodes) == rewards.shape[0]
    np.testing.assert_array_equal(np.concatenate([ep.rewards[:, 0] for ep in ds.episodes]), rewards)
    assert ds.dataset_info.action_signature.shape[0] == (3,)


def test_same_seed_same_hash(shard: tuple[Path, dict[str, Any]], cfg: dict[str, Any], tmp_path: Path) -> None:
    again = collect_shard(cfg, "linear", 0, 1, tmp_path / "again.h5", progress=False)
    assert again["content_hash"] == shard[1]["content_hash"]
    other = dict(cfg, collect=dict(cfg["collect"], seed=cfg["collect"]["seed"] + 1))
    changed = collect_shard(other, "linear", 0, 1, tmp_path / "other.h5", progress=False)
    assert changed["content_hash"] != shard[1]["content_hash"]


def test_two_shards_equal_one(
    shard: tuple[Path, dict[str, Any]], cfg: dict[str, Any], tmp_path: Path
) -> None:
    """Episodes are seeded by (seed, kind, trajectory, repeat): splitting into shards changes nothing."""
    parts = [tmp_path / f"linear_{k}.h5" for k in range(2)]
    for k, p in enumerate(parts):
        s = collect_shard(cfg, "linear", k, 2, p, progress=False)
        assert s["episodes"] == 1
    finalise(parts, tmp_path / "two.h5", "none")
    finalise([shard[0]], tmp_path / "one.h5", "none")
    one, two = _episodes(_arrays(tmp_path / "one.h5")), _episodes(_arrays(tmp_path / "two.h5"))
    assert one.keys() == two.keys() and len(one) == 2
    for key, ep in one.items():
        assert ep.keys() == two[key].keys()
        for name, v in ep.items():
            np.testing.assert_array_equal(two[key][name], v, err_msg=name)


def test_finalise_unit(shard: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    raw = read_dataset(shard[0])
    out = tmp_path / "unit.h5"
    digest = finalise([shard[0]], out, "unit")
    d = read_dataset(out)
    assert d.content_hash == digest
    assert float(d.rewards.min()) == pytest.approx(0.0, abs=1e-6)
    assert float(d.rewards.max()) == pytest.approx(1.0, abs=1e-6)
    scale, shift = d.reward_transform
    r = raw.rewards.astype(np.float64)
    assert scale == pytest.approx(1.0 / (r.max() - r.min()))
    assert shift == pytest.approx(-r.min() / (r.max() - r.min()))
    np.testing.assert_allclose(d.rewards, scale * r + shift, rtol=1e-5, atol=1e-6)
    # the transform is applied once: finalising an already transformed file is refused
    with pytest.raises(CdprlError, match="reward transform"):
        finalise([out], tmp_path / "twice.h5", "unit")


def test_truncated_file_one_clear_line(shard: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    bad = tmp_path / "truncated.h5"
    data = shard[0].read_bytes()
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(CdprlError) as exc:
        read_dataset(bad)
    msg = str(exc.value)
    assert "\n" not in msg and str(bad) in msg
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "cdprl.cli",
            "collect",
            "--finalise",
            str(bad),
            "--out",
            str(tmp_path / "x.h5"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "x.h5").exists()
