"""A real, throw-away PostgreSQL for the tests: ``initdb`` + ``pg_ctl`` in a temp folder.

It listens on a unix socket in that folder only (no TCP port to collide with), trusts local
connections, and runs with ``fsync=off``: the tests never crash Postgres itself, and the server's
own crash safety is tested on SQLite. ``initdb`` refuses to run as root, so as root the cluster
runs as Debian's ``postgres`` user (made by the ``postgresql`` package), else as ``nobody``.

The binaries come from ``PATH`` or Debian's ``/usr/lib/postgresql/<version>/bin``
(``.ci/run`` installs the ``postgresql`` package). Without them the tests skip, except in CI
(``CI`` set), where they fail: there the Postgres suite must run.
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import shutil
import subprocess
import tempfile
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import psycopg

PROGRAMS = ("initdb", "pg_ctl", "postgres")
SUPERUSER = "slam"
SOCKET_PORT = 5432  # only names the socket file: the cluster opens no TCP port
START_TIMEOUT_S = 60
SERVER_OPTIONS = (
    "-c listen_addresses='' -c fsync=off -c synchronous_commit=off -c full_page_writes=off "
    "-c max_connections=100"
)


class PostgresUnavailable(RuntimeError):
    """No PostgreSQL binaries, or no user to run them as."""


def find_binaries() -> Path | None:
    """The folder holding initdb, pg_ctl and postgres: PATH first, then Debian's, newest first."""
    initdb = shutil.which("initdb")
    candidates = [Path(os.path.realpath(initdb)).parent] if initdb else []
    debian = glob.glob("/usr/lib/postgresql/*/bin")
    candidates += sorted((Path(p) for p in debian), key=lambda p: _version(p), reverse=True)
    for folder in candidates:
        if all((folder / program).is_file() for program in PROGRAMS):
            return folder
    return None


def _version(folder: Path) -> int:
    name = folder.parent.name
    return int(name) if name.isdigit() else 0


def _run_as() -> pwd.struct_passwd | None:
    """The user the cluster runs as: ``None`` (ourselves) unless we are root."""
    if os.geteuid() != 0:
        return None
    for name in ("postgres", "nobody"):
        with contextlib.suppress(KeyError):
            return pwd.getpwnam(name)
    raise PostgresUnavailable("running as root and there is no postgres or nobody user")


@dataclass
class PostgresCluster:
    """A running cluster; :meth:`new_database` gives each test its own empty database."""

    folder: Path
    binaries: Path
    user: pwd.struct_passwd | None

    @property
    def socket_dir(self) -> Path:
        return self.folder

    def url(self, database: str = "postgres") -> str:
        """The SQLAlchemy URL (psycopg 3, over the unix socket) of ``database``."""
        return f"postgresql+psycopg://{SUPERUSER}@/{database}?host={self.socket_dir}"

    def new_database(self) -> str:
        """Create an empty database; its URL."""
        name = f"test_{uuid.uuid4().hex[:12]}"
        with psycopg.connect(host=str(self.socket_dir), user=SUPERUSER, dbname="postgres",
                             autocommit=True) as connection:  # fmt: skip
            connection.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def _pg(self, program: str, *args: str) -> subprocess.CompletedProcess:
        user = self.user
        return subprocess.run(
            [str(self.binaries / program), *args],
            cwd=self.folder,
            user=None if user is None else user.pw_uid,
            group=None if user is None else user.pw_gid,
            extra_groups=None if user is None else [],  # not root's groups
            env={"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "LC_ALL": "C.UTF-8"},
            capture_output=True,
            text=True,
            timeout=START_TIMEOUT_S,
        )

    def start(self) -> None:
        data = str(self.folder / "data")
        steps = (
            ("initdb", "-D", data, "-U", SUPERUSER, "-A", "trust", "-E", "UTF8",
             "--locale=C.UTF-8"),
            ("pg_ctl", "-D", data, "-l", str(self.folder / "postgres.log"), "-w",
             "-t", str(START_TIMEOUT_S), "-o",
             f"-p {SOCKET_PORT} -k {self.socket_dir} {SERVER_OPTIONS}", "start"),
        )  # fmt: skip
        for step in steps:
            done = self._pg(*step)
            if done.returncode != 0:
                log = self.folder / "postgres.log"
                tail = log.read_text()[-2000:] if log.exists() else ""
                raise RuntimeError(f"{step[0]} failed: {done.stdout}{done.stderr}{tail}")

    def stop(self) -> None:
        self._pg("pg_ctl", "-D", str(self.folder / "data"), "-m", "immediate", "-w", "stop")


@contextlib.contextmanager
def postgres_cluster() -> Iterator[PostgresCluster]:
    """Start a throw-away cluster; stop and delete it on exit.

    Raises :class:`PostgresUnavailable` when it cannot run here at all.
    """
    binaries = find_binaries()
    if binaries is None:
        raise PostgresUnavailable(
            "PostgreSQL binaries (initdb, pg_ctl, postgres) not found on PATH or in "
            "/usr/lib/postgresql/*/bin: install Debian's postgresql (.ci/run does)"
        )
    user = _run_as()
    # Under /tmp, not pytest's tmp_path: its parents are private to us, and as root the
    # cluster runs as another user, who must reach its folder.
    folder = Path(tempfile.mkdtemp(prefix="slam-pg-"))
    if user is not None:
        os.chown(folder, user.pw_uid, user.pw_gid)
    cluster = PostgresCluster(folder, binaries, user)
    try:
        cluster.start()
        yield cluster
    finally:
        with contextlib.suppress(Exception):
            cluster.stop()
        shutil.rmtree(folder, ignore_errors=True)
