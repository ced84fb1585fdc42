"""The SLURM profile on a real (throw-away, single-node, loopback) SLURM cluster.

Runs the CI-profile workflow's two collection shards, the linear dataset and one training job (4 jobs)
once locally and once through ``snakemake --profile profiles/slurm`` (executor ``slurm``) in a copy of
the repository, and checks that the outputs are the same: dataset content hashes, and the policy tensors
byte for byte.  The daemons (munged, MariaDB, slurmdbd, slurmctld, slurmd; tests/slurm/cluster.py) are
started for this module and stopped afterwards, also on failure.  The executor plugin is installed from
envs/cluster.txt into a folder of its own (on PYTHONPATH for the SLURM run only), so the project venv's
snakemake stays free of the plugin's start-up cost.

Skipped (with the reason) when not root or the Debian packages are missing, unless CI is set: under
``CI=true`` a missing prerequisite fails the test (.ci/run installs the packages before ``make test``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from cdprl.dataset import read_dataset

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent / "slurm"))
from cluster import ACCOUNT, PARTITION, LocalSlurm, missing_programs  # noqa: E402

pytestmark = [pytest.mark.timeout(600)]

COPY = ("Snakefile", "config", "workflow", "src", "envs", "profiles", "pyproject.toml")
CI_CFG = "config/ci.yaml"


def _targets(outdir: str) -> list[str]:
    return [
        f"{outdir}/sim/shards/linear_0.h5",
        f"{outdir}/sim/shards/circular_0.h5",
        f"{outdir}/sim/datasets/linear.h5",
        f"{outdir}/sim/policies/linear/seed0/policy.safetensors",
    ]


def _unavailable(reason: str) -> None:
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"SLURM test cannot run under CI: {reason}")
    pytest.skip(reason)


def _snakemake(
    args: list[str], cwd: Path, env: dict[str, str], timeout: float
) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "snakemake", *args]
    r = subprocess.run(
        cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL
    )
    if r.returncode != 0:
        raise AssertionError(
            f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-6000:]}"
        )
    return r


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the workflow (the package itself is the editable install the jobs import)."""
    if os.geteuid() != 0:
        _unavailable("needs root to start the SLURM daemons")
    missing = missing_programs()
    if missing:
        _unavailable(
            f"missing {', '.join(missing)} (apt-get install slurm-wlm slurmdbd mariadb-server munge)"
        )
    wd = tmp_path_factory.mktemp("slurm-repo")
    for name in COPY:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, wd / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        elif src.exists():
            shutil.copy2(src, wd / name)
    return wd


@pytest.fixture(scope="module")
def plugin_path(workdir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The executor plugin from envs/cluster.txt, installed into a folder of its own."""
    target = tmp_path_factory.mktemp("slurm-plugin")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--disable-pip-version-check",
            "--no-deps",
            "--target",
            str(target),
            "-r",
            str(REPO / "envs" / "cluster.txt"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if r.returncode != 0:
        pytest.fail(f"pip install -r envs/cluster.txt failed: {r.stderr.strip()[-2000:]}")
    return target


@pytest.fixture(scope="module")
def slurm(workdir: Path) -> Iterator[LocalSlurm]:
    """A running single-node cluster; every daemon it started is stopped afterwards."""
    cluster = LocalSlurm()
    try:
        cluster.start()
    except Exception as exc:
        logs = cluster.logs()
        cluster.cleanup()
        pytest.fail(f"could not start the SLURM test cluster: {exc}\n{logs}")
    try:
        yield cluster
    finally:
        cluster.stop()
        assert not cluster.running(), f"daemons still running: {cluster.running()}"
        cluster.cleanup()


def _base_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SLURM_", "SNAKEMAKE_"))}
    env.pop("PYTHONPATH", None)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


def _policy_bytes(path: Path) -> dict[str, bytes]:
    from safetensors.numpy import load_file

    return {k: np.ascontiguousarray(v).tobytes() for k, v in sorted(load_file(str(path)).items())}


def test_slurm_matches_local(workdir: Path, plugin_path: Path, slurm: LocalSlurm) -> None:
    t0 = time.monotonic()
    # targets first: --configfile and --config take any number of values
    _snakemake(
        [
            *_targets("results/local"),
            "--cores",
            "2",
            "--configfile",
            CI_CFG,
            "--config",
            "outdir=results/local",
        ],
        workdir,
        _base_env(),
        300,
    )
    t_local = time.monotonic() - t0

    env = slurm.env(_base_env())
    env["PYTHONPATH"] = str(plugin_path)
    env["CDPRL_SLURM_PARTITION"] = PARTITION
    env["CDPRL_SLURM_ACCOUNT"] = ACCOUNT
    t1 = time.monotonic()
    r = _snakemake(
        [
            *_targets("results/slurm"),
            "--profile",
            "profiles/slurm",
            "--jobs",
            "4",
            "--latency-wait",
            "5",
            "--slurm-init-seconds-before-status-checks",
            "2",
            "--configfile",
            CI_CFG,
            "--config",
            "outdir=results/slurm",
        ],
        workdir,
        env,
        480,
    )
    t_slurm = time.monotonic() - t1

    # the jobs really went through SLURM: accounting lists them as completed on our cluster
    acct = subprocess.run(
        ["sacct", "-X", "-n", "-P", "--format=JobID,JobName,State,Partition,Account"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    ).stdout.split()
    done = [line for line in acct if "|COMPLETED|" in line]
    assert len(done) >= 4, f"sacct shows {acct!r}\n{r.stderr[-3000:]}"
    assert all(line.endswith(f"|{PARTITION}|{ACCOUNT}") for line in done), acct

    for local, remote in zip(_targets("results/local"), _targets("results/slurm"), strict=True):
        a, b = workdir / local, workdir / remote
        assert b.is_file(), f"{remote} missing after the SLURM run"
        if a.suffix == ".h5":
            assert read_dataset(a).content_hash == read_dataset(b).content_hash, (
                f"{remote} differs from {local}"
            )
        else:
            assert _policy_bytes(a) == _policy_bytes(b), f"{remote} differs from {local}"
    print(f"local run {t_local:.1f} s, SLURM run {t_slurm:.1f} s, {len(done)} SLURM jobs")
