"""A private, throwaway PostgreSQL server for tests of optuna's PostgreSQL storage.

``PostgresServer.start()`` finds the server binaries (Debian keeps them in
``/usr/lib/postgresql/<version>/bin``), installs Debian's ``postgresql`` package with apt when
they are missing and the tests run as root (as in CI, ``make test`` on a fresh machine), then
runs ``initdb`` and ``pg_ctl`` in a temporary directory: a cluster of its own on a free
localhost port with its unix socket in that directory, password authentication and fsync off,
owned by an unprivileged user (the server refuses to run as root: ``postgres`` if the package
made it, else ``nobody``). ``stop()`` shuts it down and removes the directory. Before an apt
install it tells Debian's postgresql-common not to create (and start) the usual system cluster
on port 5432, so the test leaves no server running behind it.
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import re
import secrets
import shutil
import socket
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

APT_TIMEOUT_S = 900
START_TIMEOUT_S = 60
# postgresql-common reads this directory when a server package creates its default cluster.
CREATECLUSTER_DIR = Path("/etc/postgresql-common/createcluster.d")
NO_MAIN_CLUSTER = (
    "# Written by the payload study's tests/_postgres.py before installing postgresql:\n"
    "# the tests start private clusters, so no system cluster is created or started.\n"
    "create_main_cluster = false\n"
)


class PostgresUnavailableError(RuntimeError):
    """No PostgreSQL server can be found or installed here (the reason is the message)."""


def _version_key(path: str) -> tuple[int, ...]:
    return tuple(int(part) for part in re.findall(r"\d+", path))


def find_bindir() -> Path | None:
    """Directory holding ``initdb``, ``pg_ctl`` and ``postgres``, newest version first."""
    candidates = sorted(glob.glob("/usr/lib/postgresql/*/bin"), key=_version_key, reverse=True)
    on_path = shutil.which("initdb")
    if on_path:
        candidates.append(str(Path(on_path).resolve().parent))
    for candidate in candidates:
        if all((Path(candidate) / tool).is_file() for tool in ("initdb", "pg_ctl", "postgres")):
            return Path(candidate)
    return None


def install_with_apt() -> None:
    """``apt-get install postgresql`` (after ``apt-get update`` if the first try fails)."""
    if os.geteuid() != 0:
        raise PostgresUnavailableError(
            "PostgreSQL is not installed and the tests do not run as root"
        )
    if shutil.which("apt-get") is None:
        raise PostgresUnavailableError(
            "PostgreSQL is not installed and there is no apt-get to install it"
        )
    CREATECLUSTER_DIR.mkdir(parents=True, exist_ok=True)
    (CREATECLUSTER_DIR / "50-no-main-cluster.conf").write_text(NO_MAIN_CLUSTER)
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    lock = ["-o", "DPkg::Lock::Timeout=300"]
    install = ["apt-get", *lock, "install", "-y", "-q", "--no-install-recommends", "postgresql"]
    outputs = []
    for commands in ([install], [["apt-get", *lock, "update", "-q"], install]):
        for command in commands:
            done = subprocess.run(
                command, env=env, capture_output=True, text=True, timeout=APT_TIMEOUT_S
            )
            outputs.append(done.stdout[-1500:] + done.stderr[-1500:])
            if done.returncode != 0:
                break
        else:
            return
    raise PostgresUnavailableError(f"apt-get could not install postgresql:\n{outputs[-1]}")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@dataclass
class PostgresServer:
    """One private cluster; ``url()`` gives SQLAlchemy/optuna URLs of its databases."""

    bindir: Path
    base: Path
    port: int = 0
    password: str = field(default_factory=lambda: secrets.token_hex(16))
    user: str | None = None  # OS user running the server; None: the current one

    @classmethod
    def start(cls) -> PostgresServer:
        """Find or install the binaries, then initdb and start a cluster (module docstring)."""
        bindir = find_bindir()
        if bindir is None:
            install_with_apt()
            bindir = find_bindir()
            if bindir is None:
                raise PostgresUnavailableError(
                    "apt-get installed postgresql but no initdb was found"
                )
        user = None
        if os.geteuid() == 0:
            try:
                user = pwd.getpwnam("postgres").pw_name
            except KeyError:
                user = "nobody"
        # /tmp itself: pytest's root-owned 0700 temp folders are closed to the server's user.
        base = Path(tempfile.mkdtemp(prefix="pg-optuna-", dir="/tmp" if user else None))
        server = cls(bindir=bindir, base=base, user=user)
        try:
            server._init_and_start()
        except BaseException:
            server.stop()
            raise
        return server

    def _run(self, *args: str) -> subprocess.CompletedProcess[str]:
        """Run a server binary as the server's user; raise with its output if it fails."""
        extra = {}
        if self.user is not None:
            entry = pwd.getpwnam(self.user)
            extra = {"user": entry.pw_uid, "group": entry.pw_gid, "extra_groups": []}
        done = subprocess.run(
            [str(self.bindir / args[0]), *args[1:]],
            cwd=self.base,
            env={"PATH": os.environ.get("PATH", ""), "HOME": str(self.base), "LC_ALL": "C"},
            capture_output=True,
            text=True,
            timeout=START_TIMEOUT_S + 30,
            **extra,
        )
        if done.returncode != 0:
            log = self.base / "server.log"
            tail = log.read_text()[-2000:] if log.exists() else ""
            raise RuntimeError(f"{args[0]} failed:\n{done.stdout}\n{done.stderr}\n{tail}")
        return done

    def _init_and_start(self) -> None:
        if self.user is not None:
            entry = pwd.getpwnam(self.user)
            os.chown(self.base, entry.pw_uid, entry.pw_gid)
        pwfile = self.base / "pwfile"
        pwfile.write_text(self.password + "\n")
        if self.user is not None:
            os.chown(pwfile, pwd.getpwnam(self.user).pw_uid, -1)
        self._run(
            "initdb", "-D", str(self.base / "data"), "-U", "postgres", "--pwfile", str(pwfile),
            "--auth", "scram-sha-256", "-E", "UTF8", "--no-locale", "--no-sync",
        )  # fmt: skip
        for attempt in range(3):  # another process may take the free port before us
            self.port = free_port()
            options = (
                f"-p {self.port} -k {self.base} -c listen_addresses=127.0.0.1 -c fsync=off "
                "-c synchronous_commit=off -c full_page_writes=off -c shared_buffers=16MB"
            )
            try:
                self._run(
                    "pg_ctl", "-D", str(self.base / "data"), "-l", str(self.base / "server.log"),
                    "-w", "-t", str(START_TIMEOUT_S), "-o", options, "start",
                )  # fmt: skip
                return
            except RuntimeError:
                if attempt == 2:
                    raise

    def url(self, database: str = "postgres") -> str:
        """A plain ``postgresql://`` URL, as a user would write one (SQLAlchemy's default
        driver for it: psycopg 3 from SQLAlchemy 2.1 on)."""
        return f"postgresql://postgres:{self.password}@127.0.0.1:{self.port}/{database}"

    def create_database(self, name: str) -> str:
        """A new empty database; its URL."""
        import psycopg

        with psycopg.connect(self.url(), autocommit=True) as connection:
            connection.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def stop(self) -> None:
        """Stop the server (if it runs) and delete its directory."""
        if (self.base / "data" / "postmaster.pid").exists():
            with contextlib.suppress(RuntimeError, subprocess.TimeoutExpired):  # best effort
                self._run("pg_ctl", "-D", str(self.base / "data"), "-m", "immediate", "-w", "stop")
        shutil.rmtree(self.base, ignore_errors=True)
