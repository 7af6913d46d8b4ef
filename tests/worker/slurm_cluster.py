"""A real single-node Slurm for the tests: munged, slurmctld and slurmd on localhost, with a
generated slurm.conf, a fresh munge key and every file in one temporary folder.

Debian's ``slurm-wlm`` and ``munge`` packages provide the daemons (``.ci/run`` installs them).
Nothing system-wide is touched: the daemons get their own sockets, ports, spool and state
folders, so a machine's own Slurm (if any) is left alone. The commands (``sbatch``,
``squeue``, ``scancel``, ``sacct``-free) find this cluster through ``SLURM_CONF``."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

from tests.service.helpers import stop_processes

DAEMONS = ("munged", "mungekey", "slurmctld", "slurmd", "sbatch", "squeue", "scancel", "sinfo")


def missing_programs() -> list[str]:
    return [p for p in DAEMONS if shutil.which(p) is None and not Path("/usr/sbin", p).exists()]


def _program(name: str) -> str:
    return shutil.which(name) or str(Path("/usr/sbin", name))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


SLURM_CONF = """\
ClusterName=beacontest
SlurmctldHost={host}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort={ctld_port}
SlurmdPort={slurmd_port}
AuthType=auth/munge
AuthInfo=socket={munge_socket}
CredType=cred/munge
StateSaveLocation={root}/state
SlurmdSpoolDir={root}/spool
SlurmctldPidFile={root}/slurmctld.pid
SlurmdPidFile={root}/slurmd.pid
SlurmctldLogFile={root}/slurmctld.log
SlurmdLogFile={root}/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
SlurmdParameters=config_overrides
# a worker's drain takes seconds: the time between Slurm's SIGTERM and SIGKILL
KillWait={kill_wait}
MinJobAge=300
SchedulerParameters=sched_interval=2
MessageTimeout=20
NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory=1000 State=UNKNOWN
PartitionName=beacon Nodes=ALL Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
"""


class SlurmCluster:
    """The running daemons (``env``: the variables a Slurm command needs)."""

    def __init__(self, root: Path, env: dict[str, str], partition: str):
        self.root, self.env, self.partition = root, env, partition

    def run(self, *args: str, check: bool = True, timeout: float = 60) -> subprocess.CompletedProcess:
        res = subprocess.run([_program(args[0]), *args[1:]], env=self.env, capture_output=True, text=True,
                             timeout=timeout)
        if check and res.returncode != 0:
            raise RuntimeError(f"{' '.join(args)}: {res.stderr.strip() or res.stdout.strip()}")
        return res

    def jobs(self) -> dict[str, str]:
        """Job id (``123_4`` for array tasks) -> state, for the jobs slurmctld still knows."""
        res = self.run("squeue", "--noheader", "--states=all", "--format=%i %T")
        return dict(line.split() for line in res.stdout.splitlines() if line.strip())

    def log(self) -> str:
        return "\n".join((self.root / f).read_text(errors="replace")[-3000:]
                         for f in ("slurmctld.log", "slurmd.log") if (self.root / f).exists())


def _wait(predicate, timeout: float, what: str, logs=lambda: "") -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.25)
    raise TimeoutError(f"{what} within {timeout:.0f} s\n{logs()}")


@contextmanager
def slurm_cluster(root: Path, *, cpus: int = 8, kill_wait: int = 10):
    """Start munged, slurmctld and slurmd under ``root``; stop them (and every job) after.
    ``cpus`` is what the node declares (``config_overrides``: more than the machine has, so
    several one-thread workers fit on a 2-core test machine)."""
    root.mkdir(parents=True, exist_ok=True)
    for sub in ("state", "spool", "munge"):
        (root / sub).mkdir(exist_ok=True)
    os.chmod(root / "munge", 0o700)
    key, munge_socket = root / "munge" / "munge.key", root / "munge" / "munge.socket"
    subprocess.run([_program("mungekey"), "--create", "--keyfile", str(key)], check=True, capture_output=True)
    os.chmod(key, 0o600)
    host = socket.gethostname()
    conf = root / "slurm.conf"
    conf.write_text(SLURM_CONF.format(host=host, ctld_port=_free_port(), slurmd_port=_free_port(),
                                      munge_socket=munge_socket, root=root, cpus=cpus, kill_wait=kill_wait))
    env = {**os.environ, "SLURM_CONF": str(conf)}
    procs: list[subprocess.Popen] = []
    cluster = SlurmCluster(root, env, "beacon")
    try:
        procs.append(subprocess.Popen(
            [_program("munged"), "--foreground", "--force", f"--socket={munge_socket}", f"--key-file={key}",
             f"--pid-file={root / 'munge' / 'munged.pid'}", f"--log-file={root / 'munge' / 'munged.log'}",
             f"--seed-file={root / 'munge' / 'munged.seed'}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        _wait(munge_socket.exists, 20, "munged did not open its socket")
        procs.append(subprocess.Popen([_program("slurmctld"), "-D", "-i", "-f", str(conf)], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        procs.append(subprocess.Popen([_program("slurmd"), "-D", "-f", str(conf)], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))

        def node_idle() -> bool:
            if any(p.poll() is not None for p in procs):
                raise RuntimeError("a Slurm daemon exited:\n" + cluster.log())
            res = cluster.run("sinfo", "--noheader", "--format=%T", check=False, timeout=10)
            return res.returncode == 0 and res.stdout.strip() in ("idle", "mixed", "allocated")

        _wait(node_idle, 60, "the Slurm node did not come up", cluster.log)
        yield cluster
    finally:
        subprocess.run([_program("scancel"), "--full", "--user", "root"], env=env, capture_output=True, timeout=30)
        stop_processes(*reversed(procs), grace=20)
