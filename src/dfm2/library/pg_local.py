"""A throwaway PostgreSQL server on this machine, for tests, benchmarks and trying the
fleet library out: ``initdb`` and ``pg_ctl`` on a temporary directory, listening on a
Unix socket in it only (no TCP port), trust authentication (no password).

    with LocalPostgres() as server:
        url = server.create_database("fleet")  # postgresql://dfm2@/fleet?host=/tmp/…

``python -m dfm2.library.pg_local`` starts one, prints its URL and keeps it running
until Ctrl-C. PostgreSQL refuses to run as root: run as root, the cluster belongs to
the unprivileged ``postgres`` user (or ``nobody``), and its directory is made for it.
"""

from __future__ import annotations

import os
import pwd
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from glob import glob
from pathlib import Path
from typing import Any

SUPERUSER = "dfm2"  # the cluster's bootstrap superuser (trust auth: no password)
_SEARCH = ("/usr/lib/postgresql/*/bin", "/usr/local/pgsql/bin", "/opt/homebrew/opt/postgresql*/bin")


def find_server_binaries() -> Path | None:
    """The directory holding ``initdb`` and ``pg_ctl``: on ``PATH``, else the newest of
    the usual install places (Debian's ``/usr/lib/postgresql/N/bin``); ``None`` if absent."""
    on_path = shutil.which("initdb"), shutil.which("pg_ctl")
    if all(on_path):
        return Path(on_path[0]).resolve().parent  # type: ignore[arg-type]
    candidates = [Path(d) for pattern in _SEARCH for d in glob(pattern)]
    found = [d for d in candidates if (d / "initdb").is_file() and (d / "pg_ctl").is_file()]
    return max(found, key=lambda d: d.as_posix()) if found else None


def _run_as() -> pwd.struct_passwd | None:
    """The unprivileged user to run the server as when this process is root, else None."""
    if os.geteuid() != 0:
        return None
    for name in ("postgres", "nobody"):
        try:
            return pwd.getpwnam(name)
        except KeyError:
            continue
    raise RuntimeError("running as root, and there is no 'postgres' or 'nobody' user to run as")


class LocalPostgres:
    """A PostgreSQL cluster in ``directory`` (a fresh temporary one if ``None``, removed
    on :meth:`stop`), started by :meth:`start` (or ``with``). ``durable=False`` (the
    default) turns off fsync: fast, and fine for throwaway data."""

    def __init__(
        self,
        directory: str | os.PathLike[str] | None = None,
        *,
        bin_dir: str | os.PathLike[str] | None = None,
        durable: bool = False,
    ) -> None:
        found = Path(bin_dir) if bin_dir is not None else find_server_binaries()
        if found is None:
            raise RuntimeError(
                "PostgreSQL server binaries (initdb, pg_ctl) not found; install them "
                "(Debian/Ubuntu: apt-get install postgresql)"
            )
        self.bin_dir = found
        self._owned = directory is None
        self.directory = Path(directory or tempfile.mkdtemp(prefix="dfm2-pg-"))
        self.durable = durable
        self._user = _run_as()
        self._running = False

    @property
    def socket_dir(self) -> Path:
        """Where the server's Unix socket lives."""
        return self.directory

    def url(self, dbname: str = "postgres") -> str:
        """The URL of database ``dbname`` on this server."""
        return f"postgresql://{SUPERUSER}@/{dbname}?host={self.socket_dir}"

    def _run(self, args: Sequence[str], timeout_s: float = 120.0) -> None:
        options: dict[str, Any] = {}
        if self._user is not None:
            options = {"user": self._user.pw_uid, "group": self._user.pw_gid, "extra_groups": []}
        proc = subprocess.run(
            [str(self.bin_dir / args[0]), *args[1:]],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
            cwd=self.directory,
            **options,
        )
        if proc.returncode != 0:
            raise RuntimeError(f"{args[0]} failed ({proc.returncode}): {proc.stderr.strip()}")

    def start(self) -> LocalPostgres:
        """initdb (if the directory holds no cluster yet) and start; returns self."""
        if self._running:
            return self
        self.directory.mkdir(parents=True, exist_ok=True)
        if self._user is not None:
            os.chown(self.directory, self._user.pw_uid, self._user.pw_gid)
        data = self.directory / "data"
        if not (data / "PG_VERSION").is_file():
            init = ["initdb", "-D", str(data), "-U", SUPERUSER, "--auth=trust", "--no-sync"]
            self._run([*init, "-E", "UTF8", "--locale=C"])
        settings = f"-c listen_addresses='' -c unix_socket_directories='{self.socket_dir}'"
        if not self.durable:
            settings += " -c fsync=off -c full_page_writes=off -c synchronous_commit=off"
        log = self.directory / "server.log"
        self._run(["pg_ctl", "-D", str(data), "-l", str(log), "-o", settings, "-w", "start"])
        self._running = True
        return self

    def create_database(self, name: str) -> str:
        """Create database ``name`` (a plain identifier) and return its URL."""
        import psycopg

        if not name.isidentifier():
            raise ValueError(f"name: {name!r} is not a plain database name")
        with psycopg.connect(self.url(), autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def stop(self) -> None:
        """Stop the server (fast shutdown) and remove a temporary directory."""
        if self._running:
            self._run(["pg_ctl", "-D", str(self.directory / "data"), "-m", "fast", "-w", "stop"])
            self._running = False
        if self._owned:
            shutil.rmtree(self.directory, ignore_errors=True)

    def __enter__(self) -> LocalPostgres:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def main() -> None:
    """Start a throwaway server, print its URL, stop it at Ctrl-C."""
    import time

    with LocalPostgres() as server:
        print(server.create_database("fleet"), flush=True)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass


if __name__ == "__main__":
    main()
