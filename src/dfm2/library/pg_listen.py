"""Hearing a fleet-mate's new entry: a ``LISTEN`` thread on the fleet database.

Every committed write to a namespace sends ``NOTIFY dfm2_library, '<library_id>
<version>'`` (:mod:`dfm2.library.pg_store`). A :class:`ChangeListener` holds its own
connection, listening on that channel, in a daemon thread that waits on the socket
(``Connection.notifies``, no polling of the tables): a notification for its namespace
with a version newer than the store has seen calls ``on_change()`` within
milliseconds of the commit. Notifications of the store's own writes, and of writes
the store has already read, are skipped.

If the connection drops (server restart, network), the thread reconnects (every
``retry_s``) and, once listening again, calls ``on_change()`` once: what was committed
while it was deaf is taken in then. An exception from ``on_change`` is kept in
:attr:`ChangeListener.errors` (the latest 20) and the thread goes on listening.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import psycopg

from dfm2.library.base import Subscription
from dfm2.library.pg_schema import NOTIFY_CHANNEL

_KEPT_ERRORS = 20


class ChangeListener(Subscription):
    """Calls ``on_change()`` when another writer commits to namespace ``library_id``
    of the database at ``url`` (module docstring); ``seen_version()`` is the version
    the store last read or wrote (``None``: never)."""

    def __init__(
        self,
        url: str,
        library_id: int,
        seen_version: Callable[[], int | None],
        on_change: Callable[[], None],
        *,
        wake_s: float = 0.5,
        retry_s: float = 1.0,
    ) -> None:
        if not callable(on_change):
            raise ValueError(f"on_change: must be callable, got {on_change!r}")
        self._url = url
        self._library_id = int(library_id)
        self._seen_version = seen_version
        self._on_change = on_change
        self._wake_s, self._retry_s = float(wake_s), float(retry_s)
        self._stop = threading.Event()
        self._listening = threading.Event()
        self.errors: list[str] = []
        self.calls = 0  # on_change calls so far
        self._thread = threading.Thread(target=self._run, name="dfm2-library-listen", daemon=True)
        self._thread.start()

    def wait_ready(self, timeout_s: float) -> bool:
        """Block until the listener's ``LISTEN`` is in effect (or ``timeout_s`` passed)."""
        return self._listening.wait(timeout_s)

    def _call(self) -> None:
        try:
            self._on_change()
        except Exception as exc:  # a failed refresh must not end the listening
            self.errors = [*self.errors[-(_KEPT_ERRORS - 1) :], f"{type(exc).__name__}: {exc}"]
        self.calls += 1

    def _is_news(self, payload: str) -> bool:
        try:
            library_id, version = (int(part) for part in payload.split())
        except ValueError:
            return False
        seen = self._seen_version()
        return library_id == self._library_id and (seen is None or version > seen)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                with psycopg.connect(
                    self._url, autocommit=True, application_name="dfm2", connect_timeout=5
                ) as conn:
                    conn.execute(f"LISTEN {NOTIFY_CHANNEL}")
                    self._listening.set()
                    self._call()  # anything committed before the LISTEN took effect
                    while not self._stop.is_set():
                        news = False
                        for note in conn.notifies(timeout=self._wake_s):
                            news = news or self._is_news(note.payload)
                            if news:
                                break
                        if news:
                            self._call()
            except psycopg.Error as exc:
                self._listening.clear()
                self.errors = [*self.errors[-(_KEPT_ERRORS - 1) :], f"connection: {exc}"]
                self._stop.wait(self._retry_s)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=self._wake_s + 5.0)
