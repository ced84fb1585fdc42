"""Dataset file contract (docs/design.md §4.2): round trip, alignment, hashes, failures, merge, d3rlpy."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from cdprl.cli import main as cli_main
from cdprl.dataset import (
    ARRAY_KEYS,
    content_hash,
    merge_datasets,
    read_dataset,
    synthetic_dataset,
    write_dataset,
)
from cdprl.errors import CdprlError


def _write(path, **kw):
    compression = kw.pop("compression", "gzip")
    arrays, infos, attrs = synthetic_dataset(**kw)
    write_dataset(path, arrays, infos, attrs, compression=compression)
    return arrays, infos, attrs


def _one_line_error(exc_info, path) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg
    assert str(path) in msg
    return msg


def test_round_trip(tmp_path):
    p = tmp_path / "d.h5"
    arrays, infos, attrs = _write(p, reward_transform=(0.04, 2.8))
    ds = read_dataset(p)
    for k in ARRAY_KEYS:
        np.testing.assert_array_equal(getattr(ds, k), arrays[k])
    for k in infos:
        np.testing.assert_array_equal(ds.infos[k], infos[k])
    assert ds.observations.dtype == np.float32 and ds.terminals.dtype == np.bool_
    assert (ds.n, ds.obs_dim, ds.act_dim, ds.n_episodes) == (200, 30, 3, 4)
    assert ds.attrs["config"] == attrs["config"] and ds.attrs["seed"] == 0
    assert ds.attrs["action_scale_m"] == pytest.approx(3e-4)
    assert isinstance(ds.attrs["packages"], dict) and "numpy" in ds.attrs["packages"]
    assert ds.content_hash == content_hash(arrays, infos, 3e-4, ())
    assert not list(tmp_path.glob(".*tmp"))  # atomic: no temporary left behind


def test_next_obs_alignment_and_episode_ends(tmp_path):
    p = tmp_path / "d.h5"
    _write(p, n_episodes=3, steps=20)
    ds = read_dataset(p)
    same = ds.episode_ids[1:] == ds.episode_ids[:-1]
    np.testing.assert_array_equal(ds.next_observations[:-1][same], ds.observations[1:][same])
    # observation column 0 is the step number: s' of step t is step t+1
    np.testing.assert_array_equal(ds.next_observations[:, 0], ds.observations[:, 0] + 1)
    ends = [*np.flatnonzero(~same).tolist(), ds.n - 1]
    assert np.all((ds.terminals | ds.timeouts)[ends])
    assert (ds.terminals | ds.timeouts).sum() == 3


def test_misaligned_or_bad_arrays_refused_on_write(tmp_path):
    arrays, infos, attrs = synthetic_dataset(n_episodes=2, steps=10)
    p = tmp_path / "bad.h5"
    bad = dict(arrays, next_observations=arrays["next_observations"].copy())
    bad["next_observations"][3, 5] += 1.0
    with pytest.raises(CdprlError, match=r"next_observations\[3\]") as e:
        write_dataset(p, bad, infos, attrs)
    _one_line_error(e, p)
    bad = dict(arrays, actions=arrays["actions"] * 3)
    with pytest.raises(CdprlError, match="outside"):
        write_dataset(p, bad, infos, attrs)
    bad = dict(arrays, observations=arrays["observations"].copy())
    bad["observations"][0, 0] = np.nan
    with pytest.raises(CdprlError, match="non-finite"):
        write_dataset(p, bad, infos, attrs)
    bad = dict(arrays, timeouts=arrays["timeouts"].copy())
    bad["timeouts"][9] = False  # episode 0 ends without a flag
    with pytest.raises(CdprlError, match="without a terminal"):
        write_dataset(p, bad, infos, attrs)
    with pytest.raises(CdprlError, match="reward_transform"):
        write_dataset(p, arrays, infos, {k: v for k, v in attrs.items() if k != "reward_transform"})
    with pytest.raises(CdprlError, match="p_ref"):
        write_dataset(p, arrays, {"p": infos["p"]}, attrs)
    assert not p.exists()


def test_reward_transform_recorded(tmp_path):
    p = tmp_path / "d.h5"
    _write(p, reward_transform=(0.04, 2.8))
    ds = read_dataset(p)
    assert ds.reward_transform == (0.04, 2.8)
    np.testing.assert_allclose(ds.rewards, 0.04 * ds.infos["reward_raw"] + 2.8, rtol=1e-6)
    with h5py.File(p) as f:
        assert f.attrs["reward_transform"] == '{"scale": 0.04, "shift": 2.8}'


def test_same_content_same_hash_independent_of_storage(tmp_path):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    arrays, infos, attrs = synthetic_dataset(seed=3)
    ha = write_dataset(a, arrays, infos, attrs, compression="gzip")
    hb = write_dataset(b, arrays, infos, dict(attrs, git_commit="other"), compression=None)
    assert ha == hb == read_dataset(a).content_hash == read_dataset(b).content_hash
    assert a.read_bytes() != b.read_bytes()
    arrays2 = dict(arrays, rewards=arrays["rewards"] + np.float32(1e-3))
    assert content_hash(arrays2, infos, 3e-4) != ha


def test_missing_key_fails_one_line(tmp_path):
    p = tmp_path / "d.h5"
    _write(p)
    with h5py.File(p, "a") as f:
        del f["timeouts"]
    with pytest.raises(CdprlError, match="missing array 'timeouts'") as e:
        read_dataset(p)
    _one_line_error(e, p)
    _write(p)
    with h5py.File(p, "a") as f:
        del f.attrs["action_scale_m"]
    with pytest.raises(CdprlError, match="action_scale_m") as e:
        read_dataset(p)
    _one_line_error(e, p)
    with pytest.raises(CdprlError, match="not found") as e:
        read_dataset(tmp_path / "nope.h5")


def test_truncated_file_fails_one_line(tmp_path):
    p = tmp_path / "d.h5"
    _write(p)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(CdprlError) as e:
        read_dataset(p)
    _one_line_error(e, p)


def test_corrupt_file_fails_one_line(tmp_path):
    p = tmp_path / "d.h5"
    _write(p, compression=None)
    with h5py.File(p) as f:
        offset = f["rewards"].id.get_offset()
    data = bytearray(p.read_bytes())
    data[offset + 40 : offset + 44] = np.float32(1.0).tobytes()  # silently changes one reward
    p.write_bytes(bytes(data))
    with pytest.raises(CdprlError, match="hash mismatch") as e:
        read_dataset(p)
    _one_line_error(e, p)
    q = tmp_path / "garbage.h5"
    q.write_bytes(b"not an hdf5 file" * 100)
    with pytest.raises(CdprlError, match="cannot read") as e:
        read_dataset(q)
    _one_line_error(e, q)


def test_loads_into_d3rlpy_without_conversion(tmp_path):
    from d3rlpy.dataset import MDPDataset

    p = tmp_path / "d.h5"
    _write(p, n_episodes=4, steps=25)
    with h5py.File(p) as f:
        mdp = MDPDataset(
            f["observations"][()],
            f["actions"][()],
            f["rewards"][()],
            f["terminals"][()],
            f["timeouts"][()],
        )
    assert len(mdp.episodes) == 4
    assert sum(ep.transition_count for ep in mdp.episodes) >= 4 * 24
    np.testing.assert_array_equal(mdp.episodes[0].observations[:, 0], np.arange(25, dtype=np.float32))


def test_merge_renumbers_episodes_and_refuses_mismatch(tmp_path):
    a, b, out = tmp_path / "a.h5", tmp_path / "b.h5", tmp_path / "m.h5"
    aa, _, _ = _write(a, n_episodes=3, steps=10, seed=1)
    bb, _, _ = _write(b, n_episodes=2, steps=10, seed=2)
    merge_datasets([a, b], out)
    m = read_dataset(out)
    assert m.n == 50 and m.n_episodes == 5
    np.testing.assert_array_equal(np.unique(m.episode_ids), np.arange(5))
    np.testing.assert_array_equal(m.observations, np.concatenate([aa["observations"], bb["observations"]]))
    assert [x["seed"] for x in m.attrs["config"]["merged_from"]] == [1, 2]

    c = tmp_path / "c.h5"
    _write(c, reward_transform=(0.04, 2.8))
    with pytest.raises(CdprlError, match="reward_transform") as e:
        merge_datasets([a, c], tmp_path / "x.h5")
    _one_line_error(e, c)
    d = tmp_path / "d.h5"
    _write(d, obs_dim=9)
    with pytest.raises(CdprlError, match="obs_dim"):
        merge_datasets([a, d], tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists()


def test_merge_cli(tmp_path, capsys):
    a, b, out = tmp_path / "a.h5", tmp_path / "b.h5", tmp_path / "sub" / "m.h5"
    _write(a, n_episodes=2, steps=5)
    shutil.copy(a, b)
    assert cli_main(["merge", "--out", str(out), str(a), str(b)]) == 0
    assert "4 episodes" in capsys.readouterr().out
    assert read_dataset(out).n == 20
    assert cli_main(["merge", "--out", str(out), str(a), str(tmp_path / "missing.h5")]) == 1
    assert "missing.h5" in capsys.readouterr().err
