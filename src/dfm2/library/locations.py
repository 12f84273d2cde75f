"""Where a danger library lives — a SQLite file or a fleet server — behind one factory.

``location`` is a file path (``robot.db``: :class:`SqliteLibraryStore`) or a URL
whose scheme picks the store (``postgresql://…`` or ``postgres://…``:
:class:`~dfm2.library.pg_store.PostgresLibraryStore`, which needs ``psycopg``).
Everywhere a library is taken (``--library`` of ``dfm2 demo`` / ``dfm2 replay``,
``--db`` of ``dfm2 library``) goes through here.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dfm2.library.base import LibraryStore, redacted_url
from dfm2.library.danger_library import DangerLibrary
from dfm2.library.sqlite_store import SqliteLibraryStore

_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*)://")


def url_scheme(location: str) -> str | None:
    """The scheme of a URL location (``"postgresql"``), ``None`` for a file path."""
    found = _SCHEME.match(str(location))
    return None if found is None else found.group(1).lower()


def _postgres() -> Any:
    try:
        from dfm2.library import pg_store
    except ImportError as exc:
        raise ValueError(
            f"a postgresql:// library needs psycopg 3 ({exc}); install it with "
            "pip install 'dfm2[fleet]'"
        ) from None
    return pg_store


def _open_postgres(location: str, encoder_id: str, dim: int, **options: Any) -> LibraryStore:
    if options.get("embodiment") is None:
        raise ValueError(
            f"embodiment: the fleet library {shown(location)} is namespaced by embodiment; "
            "name the robot's (e.g. 'quadrotor', 'wheeled robot')"
        )
    return _postgres().PostgresLibraryStore(location, encoder_id, dim, **options)


def _open_existing_postgres(location: str, **options: Any) -> LibraryStore:
    return _postgres().PostgresLibraryStore.open_existing(location, **options)


# scheme -> (open or create a namespace, open an existing one)
_URL_STORES: dict[str, tuple[Callable[..., LibraryStore], Callable[..., LibraryStore]]] = {
    "postgresql": (_open_postgres, _open_existing_postgres),
    "postgres": (_open_postgres, _open_existing_postgres),
}


def _url_store(location: str) -> tuple[Callable[..., LibraryStore], Callable[..., LibraryStore]]:
    scheme = url_scheme(location)
    if scheme not in _URL_STORES:
        raise ValueError(
            f"library: {shown(location)} has an unknown scheme {scheme!r}; give a file path "
            f"or a URL of {sorted(_URL_STORES)}"
        )
    return _URL_STORES[scheme]


def shown(location: str | Path) -> str:
    """``location`` for messages and saved configs: a URL without its password."""
    text = str(location)
    if url_scheme(text) is None:
        return text
    return redacted_url(text)


def open_store(
    location: str | Path,
    encoder_id: str,
    embedding_dim: int,
    *,
    embodiment: str | None = None,
    timeout_s: float = 5.0,
) -> LibraryStore:
    """The store at ``location`` for this feature space and embodiment, created if
    absent (a file; a fleet namespace). A fleet URL needs ``embodiment``."""
    if url_scheme(str(location)) is None:
        return SqliteLibraryStore(
            location, encoder_id, embedding_dim, embodiment=embodiment, timeout_s=timeout_s
        )
    opener, _ = _url_store(str(location))
    return opener(
        str(location), encoder_id, embedding_dim, embodiment=embodiment, timeout_s=timeout_s
    )


def open_existing_store(
    location: str | Path,
    *,
    embodiment: str | None = None,
    encoder_id: str | None = None,
    read_only: bool = False,
) -> LibraryStore:
    """An existing library at ``location``, its feature space read from it; a fleet
    database holding several libraries needs ``embodiment`` / ``encoder_id`` to pick
    one; given for a file, they must match it. A missing file raises
    ``FileNotFoundError``."""
    if url_scheme(str(location)) is not None:
        _, existing = _url_store(str(location))
        return existing(
            str(location), embodiment=embodiment, encoder_id=encoder_id, read_only=read_only
        )
    store = SqliteLibraryStore.open_existing(location, embodiment=embodiment, read_only=read_only)
    if encoder_id is not None and store.encoder_id != encoder_id:
        store.close()
        raise ValueError(
            f"encoder_id: library {location} stores encoder_id={store.encoder_id!r}, "
            f"not {encoder_id!r}"
        )
    return store


def open_library(
    location: str | Path,
    encoder_id: str,
    embedding_dim: int,
    *,
    embodiment: str | None = None,
    follow: bool | None = None,
) -> DangerLibrary:
    """A :class:`DangerLibrary` over :func:`open_store`; ``follow`` (default: whenever
    the store announces changes, i.e. a fleet server) keeps it current with other
    writers' commits as they happen (:meth:`DangerLibrary.follow`)."""
    store = open_store(location, encoder_id, embedding_dim, embodiment=embodiment)
    try:
        library = DangerLibrary(encoder_id, embedding_dim, store)
        if follow if follow is not None else store.announces_changes:
            library.follow()
    except BaseException:
        store.close()
        raise
    return library
