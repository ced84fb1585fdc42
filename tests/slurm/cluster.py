"""A throw-away single-node SLURM cluster on loopback, for tests/test_slurm.py (and by hand).

Starts, under one scratch folder and on free 127.0.0.1 ports: munged (own key and socket), MariaDB
(own datadir, no grant tables), slurmdbd (job accounting: the snakemake SLURM executor polls ``sacct``),
slurmctld and slurmd (one node, all CPUs, proctrack/linuxproc, task/none, select/cons_tres CR_Core),
then registers the cluster, an account and root with ``sacctmgr``.  Every daemon runs in the foreground
as a child process of ours, so :meth:`LocalSlurm.stop` ends exactly the processes it started (terminate,
then kill after a grace period).  Client commands find the cluster through ``SLURM_CONF`` (see
:meth:`LocalSlurm.env`).  Needs root and the Debian packages slurm-wlm, slurmdbd, mariadb-server, munge.

By hand::

    python tests/slurm/cluster.py   # starts the cluster, prints the env to export, waits for Ctrl-C
"""

from __future__ import annotations

import ctypes
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path
from types import TracebackType

REQUIRED_PROGRAMS = (
    "munged",
    "mariadbd",
    "mariadb-install-db",
    "slurmdbd",
    "slurmctld",
    "slurmd",
    "sacctmgr",
    "sbatch",
    "sacct",
    "srun",
)
CLUSTER = "cdprltest"
ACCOUNT = "cdprl"
PARTITION = "debug"
NODE = "cdprl-node"


def missing_programs() -> list[str]:
    """The programs of :data:`REQUIRED_PROGRAMS` that are not on PATH (or in /usr/sbin)."""
    path = os.environ.get("PATH", "") + os.pathsep + "/usr/sbin" + os.pathsep + "/usr/bin"
    return [p for p in REQUIRED_PROGRAMS if shutil.which(p, path=path) is None]


def _die_with_parent() -> None:
    """In the child before exec: SIGTERM when the process that started us dies (even by SIGKILL)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    except OSError:
        pass


def free_port() -> int:
    """A TCP port on 127.0.0.1 nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_port(port: int, timeout: float, proc: subprocess.Popen, what: str, log: Path) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"{what} exited with {proc.returncode}; log {log}: {_tail(log)}")
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.settimeout(0.5)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise RuntimeError(
        f"{what} did not listen on 127.0.0.1:{port} within {timeout:.0f} s; log {log}: {_tail(log)}"
    )


def _tail(path: Path, n: int = 5) -> str:
    try:
        return " | ".join(path.read_text(errors="replace").strip().splitlines()[-n:])
    except OSError:
        return "(no log)"


class LocalSlurm:
    """Context manager: ``with LocalSlurm() as c: subprocess.run(["sbatch", ...], env=c.env())``."""

    def __init__(
        self, root: str | os.PathLike | None = None, cpus: int | None = None, mem_mb: int | None = None
    ) -> None:
        self._own_root = root is None
        self.root = Path(root if root is not None else tempfile.mkdtemp(prefix="cdprl-slurm-"))
        self.cpus = int(cpus or os.cpu_count() or 1)
        phys = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2**20
        self.mem_mb = int(mem_mb if mem_mb is not None else 0.8 * phys)  # slurmd refuses more than it has
        self.procs: list[tuple[str, subprocess.Popen]] = []
        self.ports = {k: free_port() for k in ("mysql", "dbd", "ctld", "slurmd")}
        self.slurm_conf = self.root / "etc" / "slurm.conf"
        self.munge_socket = self.root / "munge" / "munge.socket"

    # ------------------------------------------------------------------------------------------ helpers
    def env(self, base: dict[str, str] | None = None) -> dict[str, str]:
        """``base`` (default os.environ) plus SLURM_CONF pointing at this cluster."""
        env = dict(os.environ if base is None else base)
        env["SLURM_CONF"] = str(self.slurm_conf)
        env["PATH"] = f"{self.root / 'bin'}{os.pathsep}{env.get('PATH', '')}{os.pathsep}/usr/sbin"
        return env

    def _start(self, name: str, argv: list[str], log: Path) -> subprocess.Popen:
        fh = open(log, "ab")  # the daemon keeps writing after we return
        proc = subprocess.Popen(
            argv,
            stdout=fh,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=self.env(),
            start_new_session=True,
            preexec_fn=_die_with_parent,  # no daemon outlives a killed test run
        )
        fh.close()
        self.procs.append((name, proc))
        return proc

    def _run(self, argv: list[str], timeout: float = 60) -> str:
        r = subprocess.run(argv, capture_output=True, text=True, env=self.env(), timeout=timeout)
        if r.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)} failed ({r.returncode}): {(r.stderr or r.stdout).strip()}")
        return r.stdout

    # ------------------------------------------------------------------------------------------- daemons
    def _munge(self) -> None:
        d = self.root / "munge"
        d.mkdir(parents=True)
        os.chmod(d, 0o755)  # clients need to reach the socket
        key = d / "munge.key"
        key.write_bytes(os.urandom(1024))
        os.chmod(key, 0o600)
        log = self.root / "log" / "munged.log"
        proc = self._start(
            "munged",
            [
                "munged",
                "--foreground",
                "--force",
                f"--key-file={key}",
                f"--socket={self.munge_socket}",
                f"--pid-file={d / 'munged.pid'}",
                f"--seed-file={d / 'munged.seed'}",
                f"--log-file={log}",
            ],
            log,
        )
        deadline = time.monotonic() + 20
        while not self.munge_socket.exists():
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"munged did not start; log {log}: {_tail(log)}")
            time.sleep(0.1)

    def _mariadb(self) -> None:
        data = self.root / "mysql"
        log = self.root / "log" / "mariadb.log"
        subprocess.run(
            [
                "mariadb-install-db",
                "--no-defaults",
                "--user=root",
                f"--datadir={data}",
                "--auth-root-authentication-method=normal",
                "--skip-test-db",
            ],
            check=True,
            capture_output=True,
            timeout=120,
        )
        proc = self._start(
            "mariadbd",
            [
                "mariadbd",
                "--no-defaults",
                "--user=root",
                f"--datadir={data}",
                f"--socket={self.root / 'mysql.sock'}",
                f"--port={self.ports['mysql']}",
                "--bind-address=127.0.0.1",
                "--skip-grant-tables",
                "--skip-name-resolve",
                f"--pid-file={self.root / 'mariadbd.pid'}",
                "--innodb-buffer-pool-size=64M",
                f"--log-error={log}",
            ],
            log,
        )
        _wait_port(self.ports["mysql"], 60, proc, "mariadbd", log)

    def _write_confs(self) -> None:
        etc, spool, state = self.root / "etc", self.root / "spool", self.root / "state"
        for d in (etc, spool, state):
            d.mkdir(parents=True, exist_ok=True)
        log = self.root / "log"
        auth = f"AuthType=auth/munge\nAuthInfo=socket={self.munge_socket}\n"
        dbd = etc / "slurmdbd.conf"
        dbd.write_text(
            auth + f"DbdHost=localhost\nDbdAddr=127.0.0.1\nDbdPort={self.ports['dbd']}\nSlurmUser=root\n"
            f"PidFile={self.root / 'slurmdbd.pid'}\nLogFile={log / 'slurmdbd.log'}\n"
            f"StorageType=accounting_storage/mysql\nStorageHost=127.0.0.1\nStoragePort={self.ports['mysql']}\n"
            "StorageUser=root\nStorageLoc=slurm_acct_db\n"
        )
        os.chmod(dbd, 0o600)
        self.slurm_conf.write_text(
            f"ClusterName={CLUSTER}\nSlurmctldHost={socket.gethostname()}(127.0.0.1)\n"
            + auth
            + f"SlurmctldPort={self.ports['ctld']}\nSlurmdPort={self.ports['slurmd']}\n"
            "SlurmUser=root\nSlurmdUser=root\n"
            f"StateSaveLocation={state}\nSlurmdSpoolDir={spool}/slurmd-%n\n"
            f"SlurmctldPidFile={self.root / 'slurmctld.pid'}\nSlurmdPidFile={self.root / 'slurmd-%n.pid'}\n"
            f"SlurmctldLogFile={log / 'slurmctld.log'}\nSlurmdLogFile={log / 'slurmd.log'}\n"
            "ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n"
            "SelectType=select/cons_tres\nSelectTypeParameters=CR_Core\n"
            "SchedulerType=sched/backfill\nMpiDefault=none\nReturnToService=2\n"
            "JobAcctGatherType=jobacct_gather/none\nJobCompType=jobcomp/none\n"
            "AccountingStorageType=accounting_storage/slurmdbd\n"
            f"AccountingStorageHost=localhost\nAccountingStoragePort={self.ports['dbd']}\n"
            # clients authenticate to slurmdbd through this munge socket (AuthInfo covers slurmctld only)
            f"AccountingStoragePass={self.munge_socket}\n"
            "MinJobAge=300\nSlurmctldTimeout=30\nSlurmdTimeout=60\nInactiveLimit=0\nKillWait=5\n"
            f"NodeName={NODE} NodeHostname={socket.gethostname()} NodeAddr=127.0.0.1 "
            f"CPUs={self.cpus} RealMemory={self.mem_mb} State=UNKNOWN\n"
            f"PartitionName={PARTITION} Nodes={NODE} Default=YES MaxTime=INFINITE State=UP\n"
        )

    def _write_shims(self) -> None:
        """bin/srun: the real srun with SLURM_CONF set. The snakemake job step removes every SLURM_*
        variable but a few before its nested ``srun``; on a real cluster srun then reads
        /etc/slurm/slurm.conf, which this throw-away cluster must not touch."""
        real = shutil.which("srun", path="/usr/bin:/usr/local/bin:/bin")
        if real is None:
            raise RuntimeError("srun not found (apt-get install slurm-client)")
        shim = self.root / "bin" / "srun"
        shim.parent.mkdir(parents=True, exist_ok=True)
        shim.write_text(f'#!/bin/sh\nSLURM_CONF={self.slurm_conf} exec {real} "$@"\n')
        os.chmod(shim, 0o755)

    def _wait_node_idle(self, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        out = ""
        while time.monotonic() < deadline:
            r = subprocess.run(
                ["sinfo", "-h", "-N", "-o", "%t"], capture_output=True, text=True, env=self.env()
            )
            out = (r.stdout or r.stderr).strip()
            if r.returncode == 0 and out.startswith("idle"):
                return
            time.sleep(0.5)
        raise RuntimeError(
            f"node {NODE} not idle within {timeout:.0f} s (sinfo: {out!r}); "
            f"slurmd log: {_tail(self.root / 'log' / 'slurmd.log')}"
        )

    def start(self) -> LocalSlurm:
        """Start every daemon (stops the started ones again when a later one fails)."""
        (self.root / "log").mkdir(parents=True, exist_ok=True)
        try:
            self._munge()
            self._mariadb()
            self._write_confs()
            self._write_shims()
            # slurmdbd has no -f: it reads slurmdbd.conf next to $SLURM_CONF
            dbd = self._start("slurmdbd", ["slurmdbd", "-D"], self.root / "log" / "slurmdbd.out")
            _wait_port(self.ports["dbd"], 60, dbd, "slurmdbd", self.root / "log" / "slurmdbd.log")
            self._run(["sacctmgr", "-i", "add", "cluster", CLUSTER])
            ctld = self._start(
                "slurmctld",
                ["slurmctld", "-D", "-i", "-f", str(self.slurm_conf)],
                self.root / "log" / "slurmctld.out",
            )
            _wait_port(self.ports["ctld"], 60, ctld, "slurmctld", self.root / "log" / "slurmctld.log")
            self._run(
                [
                    "sacctmgr",
                    "-i",
                    "add",
                    "account",
                    ACCOUNT,
                    f"cluster={CLUSTER}",
                    "description=cdprl test",
                    "organization=cdprl",
                ]
            )
            self._run(["sacctmgr", "-i", "add", "user", "root", f"account={ACCOUNT}", f"cluster={CLUSTER}"])
            self._start(
                "slurmd",
                ["slurmd", "-D", "-N", NODE, "-f", str(self.slurm_conf)],
                self.root / "log" / "slurmd.out",
            )
            self._wait_node_idle()
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self, grace: float = 10.0) -> None:
        """Stop the daemons we started, last started first (SIGTERM, then SIGKILL after ``grace`` s)."""
        while self.procs:
            _, proc = self.procs.pop()
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=grace)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=grace)

    def running(self) -> list[str]:
        """Names of the started daemons still alive."""
        return [n for n, p in self.procs if p.poll() is None]

    def logs(self) -> str:
        """The last lines of every log, for a failure message."""
        return "\n".join(f"--- {p.name}: {_tail(p, 15)}" for p in sorted((self.root / "log").glob("*")))

    def cleanup(self) -> None:
        """Remove the scratch folder if this object created it (daemons must be stopped first)."""
        if self._own_root and not self.running():
            shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self) -> LocalSlurm:
        return self.start()

    def __exit__(
        self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()


if __name__ == "__main__":
    c = LocalSlurm().start()
    print(f"export SLURM_CONF={c.slurm_conf}   # scratch: {c.root}")
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        c.stop()
