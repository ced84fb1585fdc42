"""A real full disk: the HDF5 writers of ``merge``, ``collect`` (a shard and ``--finalise``) and ``lab
dataset`` run as child processes into a 2 MB tmpfs filled up to the last 64 KiB.

``tests/test_faults.py`` fakes ENOSPC in Python; here the C library (HDF5) meets the full device itself,
which used to end in 26 "Exception ignored" tracebacks and a segfault after the one-line error. The tmpfs
is mounted by the fixture where this process may mount (root), else inside a private user and mount
namespace (``unshare -rm``); a machine allowing neither skips, except under ``CI=true``, where it fails.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(300)

SIZE = "2m"
FREE = 64 * 1024  # bytes left free: less than each output, so HDF5 meets the full device mid-file
FILLER = "filler"

# run inside the mount (argv[1]: JSON {"dir", "mount", "argv"}): mount (namespace mode), fill the device
# up to FREE bytes, run the command, then report its status, stderr and the files left, as one JSON line
RUNNER = f"""
import json, os, subprocess, sys
a = json.loads(sys.argv[1])
d = a["dir"]
if a["mount"]:
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size={SIZE}", "tmpfs", d], check=True)
st = os.statvfs(d)
with open(os.path.join(d, "{FILLER}"), "wb") as f:
    f.write(bytes(max(st.f_bavail * st.f_frsize - {FREE}, 0)))
res = subprocess.run(a["argv"], capture_output=True, text=True, stdin=subprocess.DEVNULL)
files = sorted(os.path.relpath(os.path.join(r, n), d) for r, _, ns in os.walk(d) for n in ns)
keep = [os.path.relpath(p, d) for p in a["keep"]]
kept = {{r: open(os.path.join(d, r)).read() for r in keep if r in files}}
print(json.dumps({{"rc": res.returncode, "err": res.stderr, "files": files, "kept": kept}}))
"""


class FullDisk:
    """A 2 MB tmpfs at ``path``; :meth:`run` fills it to :data:`FREE` bytes and runs one command in it."""

    def __init__(self, path: Path, namespace: bool) -> None:
        self.path = path
        self.namespace = namespace  # mounted by each run inside ``unshare -rm``, not by the fixture

    def run(self, argv: list[str], keep: tuple[Path, ...] = ()) -> dict:
        """Run ``argv``; its rc, stderr, the files left in the tmpfs and the text of ``keep``."""
        args = {"dir": str(self.path), "mount": self.namespace, "argv": argv, "keep": list(map(str, keep))}
        prefix = ["unshare", "-rm"] if self.namespace else []
        res = subprocess.run(
            [*prefix, sys.executable, "-c", RUNNER, json.dumps(args)],
            capture_output=True,
            text=True,
            timeout=240,
            stdin=subprocess.DEVNULL,
        )
        assert res.returncode == 0, res.stderr[-3000:]
        return json.loads(res.stdout.splitlines()[-1])


def _mount(path: Path) -> str | None:
    """Mount the tmpfs at ``path``; None when done, else why it could not be."""
    if shutil.which("mount") is None:
        return "no mount command"
    res = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={SIZE}", "tmpfs", str(path)], capture_output=True, text=True
    )
    return None if res.returncode == 0 else (res.stderr.strip() or f"mount exited {res.returncode}")


def _namespace_works(path: Path) -> str | None:
    """None when ``unshare -rm`` may mount a tmpfs at ``path``, else why not."""
    if shutil.which("unshare") is None:
        return "no unshare command"
    res = subprocess.run(
        ["unshare", "-rm", "mount", "-t", "tmpfs", "-o", f"size={SIZE}", "tmpfs", str(path)],
        capture_output=True,
        text=True,
    )
    return None if res.returncode == 0 else (res.stderr.strip() or f"unshare exited {res.returncode}")


@pytest.fixture
def full_disk(tmp_path: Path) -> Iterator[FullDisk]:
    """A real 2 MB tmpfs (``mount -t tmpfs -o size=2m``), unmounted after the test."""
    path = tmp_path / "disk"
    path.mkdir()
    why = _mount(path)
    if why is None:
        try:
            yield FullDisk(path, namespace=False)
        finally:
            if subprocess.run(["umount", str(path)], capture_output=True).returncode != 0:
                subprocess.run(["umount", "-l", str(path)], check=True)
        return
    why_ns = _namespace_works(path)
    if why_ns is None:
        yield FullDisk(path, namespace=True)
        return
    reason = f"cannot mount a tmpfs here (mount: {why}; unshare -rm: {why_ns})"
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason}; CI runs as root and must run the real full-disk tests")
    pytest.skip(reason)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    """A linear shard (ci: 4 episodes, ~320 kB) and the emulated lab's recordings (2 episodes)."""
    from cdprl.collect import collect_shard
    from cdprl.config import load_config
    from cdprl.lab.record import record_shard

    root = tmp_path_factory.mktemp("inputs")
    cfg = load_config("config/ci.yaml")
    collect_shard(cfg, "linear", 0, 1, root / "linear.h5", progress=False)
    cfg["collect"]["experiment"]["repeats"] = 1
    record_shard(cfg, root / "rec", 0, 1, progress=False)
    return {"shard": root / "linear.h5", "recordings": root / "rec"}


CLI = [sys.executable, "-m", "cdprl.cli"]
CASES = {
    "merge": lambda i, d: ["merge", "--out", str(d / "m.h5"), str(i["shard"])],
    "collect": lambda i, d: [
        *("collect", "--config", "config/ci.yaml", "--kind", "linear", "--quiet"),
        *("--out", str(d / "m.h5")),
    ],
    "collect --finalise": lambda i, d: ["collect", "--finalise", str(i["shard"]), "--out", str(d / "m.h5")],
    "lab dataset": lambda i, d: [
        *("lab", "dataset", "--config", "config/ci.yaml", "--recordings", str(i["recordings"])),
        *("--out", str(d / "m.h5"), "--report", str(d / "report.csv")),
    ],
}


@pytest.mark.parametrize("command", list(CASES))
def test_a_real_full_disk_is_one_line_and_leaves_nothing_half_written(full_disk, inputs, command):
    out = full_disk.path / "m.h5"
    report = full_disk.path / "report.csv"
    res = full_disk.run([*CLI, *CASES[command](inputs, full_disk.path)], keep=(report,))
    name = command.split()[0]
    assert res["rc"] == 1, res["err"][-3000:]  # was 139 (a segfault) after 26 h5py tracebacks
    assert res["err"].strip().splitlines() == [
        f"cdprl {name}: error: {out}: no space left on device (nothing written under this name)"
    ], res["err"][-3000:]
    if command == "lab dataset":  # the match report, written before the dataset, is whole
        assert res["files"] == [FILLER, "report.csv"]
        rows = list(csv.DictReader(res["kept"]["report.csv"].splitlines()))
        assert [r["ok"] for r in rows] == ["1", "1"]
    else:
        assert res["files"] == [FILLER]


def test_what_hdf5_writes_after_the_failure_stays_readable_to_it(tmp_path):
    """The writes after the failed one go to memory: the file HDF5 sees (disk then memory) stays whole,
    so it finishes and closes without an error of its own."""
    import errno
    import io

    import h5py

    from cdprl.dataset import _SpillFile, synthetic_dataset

    class Device(io.BytesIO):  # room for `free` bytes
        free = 20_000

        def write(self, data) -> int:
            room = max(self.free - self.tell(), 0)
            if not room:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return super().write(bytes(memoryview(data)[:room]))

    arrays, infos, _ = synthetic_dataset(n_episodes=4, steps=100)
    sink = _SpillFile(Device())
    with h5py.File(sink, "w") as f:
        for k, v in {**arrays, **{f"infos/{k}": v for k, v in infos.items()}}.items():
            f.create_dataset(k, data=v, compression="gzip")
        f.attrs["x"] = "y"
    assert isinstance(sink.error, OSError) and sink.error.errno == errno.ENOSPC
    image = tmp_path / "image.h5"
    size = sink.seek(0, os.SEEK_END)
    sink.seek(0)
    image.write_bytes(sink.read(size))
    with h5py.File(image, "r") as f:
        assert f.attrs["x"] == "y"
        for k, v in arrays.items():
            assert (f[k][()] == v).all(), k
        assert (f["infos/p"][()] == infos["p"]).all()
