"""Hosts with their own addresses for the tests: network namespaces (``ip netns``) joined by
veth links to one bridge, and a private PostgreSQL server reached over that network.

``hosts(root, names)`` makes a bridge in the root namespace with the subnet's first address
(``.1``: the "database host", where the private PostgreSQL listens) and one namespace per
name, each with a veth link to the bridge and the next address. ``Host.cut()`` takes its
link down (packets are dropped, as when a cable is pulled: no reset, no error, only
silence) and ``Host.mend()`` brings it back. Names are random, so runs side by side do not
meet; everything is removed afterwards.

``private_postgres(root, host)`` is a PostgreSQL cluster of the test's own (``initdb`` in a
temporary folder, its own port, listening on ``host`` only, trust for that subnet), so a
test can restart it without touching the machine's shared server."""

from __future__ import annotations

import glob
import os
import random
import shutil
import socket
import subprocess
import tempfile
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    res = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if check and res.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {res.stderr.strip()}")
    return res


def namespaces_unavailable() -> str | None:
    """Why this machine cannot make network namespaces, or None when it can."""
    if shutil.which("ip") is None:
        return "no ip command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"blprobe{os.getpid()}"
    res = _ip("netns", "add", probe, check=False)
    if res.returncode != 0:
        return f"ip netns add failed: {res.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


@dataclass
class Host:
    name: str  # the namespace
    address: str
    link: str  # the veth end on the bridge: down is a cut cable

    def command(self, argv: list[str]) -> list[str]:
        """``argv`` run inside this host's namespace."""
        return ["ip", "netns", "exec", self.name, *argv]

    def cut(self) -> None:
        _ip("link", "set", self.link, "down")

    def mend(self) -> None:
        _ip("link", "set", self.link, "up")


@contextmanager
def hosts(names: list[str]):
    """(the root namespace's address on the bridge, {name: Host}); all removed after."""
    tag = f"{random.randrange(16**5):05x}"
    subnet = f"10.{random.randrange(100, 250)}.{random.randrange(1, 250)}"
    bridge = f"blb{tag}"
    made: list[str] = []
    try:
        _ip("link", "add", bridge, "type", "bridge")
        _ip("addr", "add", f"{subnet}.1/24", "dev", bridge)
        _ip("link", "set", bridge, "up")
        out: dict[str, Host] = {}
        for i, name in enumerate(names):
            ns, outer, inner = f"bl{tag}-{name}", f"bl{tag}{i}h", f"bl{tag}{i}n"
            _ip("netns", "add", ns)
            made.append(ns)
            _ip("link", "add", outer, "type", "veth", "peer", "name", inner)
            _ip("link", "set", inner, "netns", ns)
            _ip("link", "set", outer, "master", bridge)
            _ip("link", "set", outer, "up")
            address = f"{subnet}.{i + 2}"
            _ip("netns", "exec", ns, "ip", "addr", "add", f"{address}/24", "dev", inner)
            _ip("netns", "exec", ns, "ip", "link", "set", inner, "up")
            _ip("netns", "exec", ns, "ip", "link", "set", "lo", "up")
            out[name] = Host(ns, address, outer)
        yield f"{subnet}.1", out
    finally:
        for ns in made:
            _ip("netns", "del", ns, check=False)  # takes its veth pair with it
        _ip("link", "del", bridge, check=False)


def postgres_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(found[-1]).parent if found else None


class PrivatePostgres:
    def __init__(self, bindir: Path, data: Path, host: str, port: int, user: str | None):
        self.bindir, self.data, self.host, self.port, self.user = bindir, data, host, port, user

    @property
    def url(self) -> str:
        return f"postgresql+psycopg://postgres@{self.host}:{self.port}/beacon"

    def _ctl(self, *args: str) -> None:
        options = f"-p {self.port} -k {self.data.parent / 'sock'} -c listen_addresses={self.host} -c fsync=off"
        argv = [str(self.bindir / "pg_ctl"), "-D", str(self.data), "-o", options, "-l",
                str(self.data.parent / "postgres.log"), "-w", "-t", "60", *args]
        res = subprocess.run(_as(self.user, argv), capture_output=True, text=True, timeout=120)
        if res.returncode != 0:
            raise RuntimeError(f"pg_ctl {' '.join(args)}: {res.stderr.strip() or res.stdout.strip()}")

    def start(self) -> None:
        self._ctl("start")

    def stop(self) -> None:
        self._ctl("stop", "-m", "fast")

    def restart(self) -> None:
        """A fast restart: every connection cut, the server down for a moment."""
        self._ctl("restart", "-m", "fast")


def _as(user: str | None, argv: list[str]) -> list[str]:
    return ["runuser", "-u", user, "--", *argv] if user else argv


@contextmanager
def private_postgres(host: str, subnet: str):
    """A PostgreSQL server of the caller's own at ``host`` (a free port), with an empty
    database ``beacon``, in a new temporary folder; stopped and removed after. As root, the
    server runs as the ``postgres`` user (PostgreSQL refuses root; pytest's own temporary
    folders are root's alone, so this one is made apart)."""
    bindir = postgres_bin()
    if bindir is None:
        raise FileNotFoundError("no PostgreSQL server binaries under /usr/lib/postgresql/*/bin")
    user = "postgres" if os.geteuid() == 0 else None
    folder = Path(tempfile.mkdtemp(prefix="beacon-pg-"))
    (folder / "sock").mkdir()
    if user:
        shutil.chown(folder, user)
        shutil.chown(folder / "sock", user)
    data = folder / "data"
    subprocess.run(_as(user, [str(bindir / "initdb"), "-D", str(data), "-U", "postgres", "--auth=trust",
                              "--no-sync", "-E", "UTF8"]), check=True, capture_output=True, timeout=120)
    with open(data / "pg_hba.conf", "a") as hba:
        hba.write(f"host all all {subnet}.0/24 trust\n")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = PrivatePostgres(bindir, data, host, port, user)
    server.start()
    try:
        subprocess.run(_as(user, [str(bindir / "createdb"), "-h", host, "-p", str(port), "-U", "postgres",
                                  "beacon"]), check=True, capture_output=True, timeout=60)
        yield server
    finally:
        try:
            server.stop()
        except RuntimeError:
            pass
        shutil.rmtree(folder, ignore_errors=True)
