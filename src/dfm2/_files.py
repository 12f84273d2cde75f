"""Writing the files a command produces without losing what is there, and finding out
before the work starts that an output path cannot be used.

Every error is an ``OSError`` whose ``filename`` is the path concerned, so the
``dfm2`` command prints it as ``path: reason`` (``dfm2.cli.error_line``), a full disk
included (whose error from ``write`` names no file by itself).
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def naming(path: str | os.PathLike[str]) -> Iterator[None]:
    """Re-raise an ``OSError`` that names no file (``ENOSPC`` from a write) as one
    naming ``path``, same type and errno."""
    try:
        yield
    except OSError as exc:
        if exc.filename is not None or exc.errno is None:
            raise
        raise type(exc)(exc.errno, exc.strerror or os.strerror(exc.errno), str(path)) from exc


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file in the same folder,
    flushed to disk and renamed over it: a failed write (full disk, killed process)
    leaves the old file whole and no temporary behind. A symbolic link is written
    through (its target is replaced); a path that exists and is not a regular file (a
    directory, a device such as ``/dev/null``, a pipe) is refused, since the rename
    would put a file in its place. Returns ``path``."""
    target = Path(os.path.realpath(path))
    mode = _new_file_mode()
    with contextlib.suppress(FileNotFoundError):
        old = target.stat().st_mode
        if stat.S_ISDIR(old):
            raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(path))
        if not stat.S_ISREG(old):
            raise OSError(errno.EEXIST, "exists and is not a regular file", str(path))
        mode = stat.S_IMODE(old)  # a replaced file keeps its permissions
    with naming(path):
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
        try:
            os.fchmod(fd, mode)
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    return Path(path)


def _new_file_mode() -> int:
    """The permissions ``open(path, "w")`` gives a new file: 0o666 less the umask."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def check_output_dir(path: str | os.PathLike[str], flag: str) -> Path:
    """Raise unless ``path`` is a folder a command can write into or create, before it
    starts work (a benchmark that runs for an hour must not fail on its output at the
    end): if it exists it must be a directory, else its nearest existing parent must
    be a writable directory. ``flag`` (``"--out"``) names the option in the message.
    Creates nothing; returns ``path`` as a ``Path``."""
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise NotADirectoryError(
                errno.ENOTDIR, f"not a directory ({flag} names a folder)", str(p)
            )
        where = p
    else:
        where = next(a for a in p.absolute().parents if a.exists())
        if not where.is_dir():
            raise NotADirectoryError(
                errno.ENOTDIR, f"not a directory, so {flag} {p} cannot be created", str(where)
            )
    if not os.access(where, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, f"Permission denied ({flag} {p})", str(where))
    return p
