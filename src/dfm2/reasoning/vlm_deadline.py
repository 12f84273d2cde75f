"""One wall-clock deadline for a whole VLM call, whatever the server does.

An SDK's ``timeout`` bounds each socket read, not the call: a server that sends one
byte a second, or streams an endless body, keeps a read "active" forever. So each
HTTP request runs in a daemon worker thread and the caller waits for it at most
until the deadline (:func:`run_before`). On expiry the caller gets
:class:`VlmDeadlineError` at once and ``abort`` is called — the backends close
their SDK client, which closes its connections — so the worker's next read fails
and the thread ends; its per-read timeout is also capped at the time that was left
when it started, plus :data:`READ_GRACE_S` (:meth:`Deadline.request_timeout_s`), so a
silent server releases it just after the deadline too — and the deadline, not a read
timeout racing it, is what ends the call.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

T = TypeVar("T")

#: How far past the deadline a request's per-read timeout may reach [s].
READ_GRACE_S = 0.25

#: Name prefix of the worker threads (tests look for leftovers by it).
WORKER_THREAD_PREFIX = "dfm2-vlm-"


class VlmDeadlineError(TimeoutError):
    """A VLM call ran out of its wall-clock deadline (``VlmConfig.deadline_s``)."""


@dataclass(frozen=True)
class Deadline:
    """A point on the monotonic clock: ``budget_s`` seconds after ``started_at``
    (both ``time.monotonic()`` seconds)."""

    started_at: float
    budget_s: float

    @classmethod
    def after(cls, budget_s: float) -> Deadline:
        """The deadline ``budget_s`` seconds from now."""
        return cls(time.monotonic(), float(budget_s))

    def remaining_s(self) -> float:
        """Seconds left (≤ 0 once expired)."""
        return self.started_at + self.budget_s - time.monotonic()

    def elapsed_s(self) -> float:
        """Seconds since the deadline was set."""
        return time.monotonic() - self.started_at

    def request_timeout_s(self, timeout_s: float) -> float:
        """The per-read timeout [s] for a request starting now: ``timeout_s``, or the
        time left plus :data:`READ_GRACE_S` if that is shorter (so never 0, which some
        SDKs read as "no limit")."""
        return min(timeout_s, max(0.0, self.remaining_s()) + READ_GRACE_S)


def run_before(
    deadline: Deadline,
    work: Callable[[], T],
    *,
    abort: Callable[[], object],
    describe: Callable[[bool], str],
    thread_name: str = "call",
) -> T:
    """``work()``'s result (or its exception) if it finishes before ``deadline``.

    ``work`` runs in a daemon thread named ``WORKER_THREAD_PREFIX + thread_name``.
    If the deadline passes first, ``abort()`` is called (it should make ``work``
    return soon, e.g. by closing its connection; its own errors are swallowed) and
    :class:`VlmDeadlineError` is raised with the message ``describe(True)``. Whatever
    ``work`` does afterwards is discarded. When the deadline has already passed it
    raises at once with ``describe(False)``, without starting ``work``.
    """
    if deadline.remaining_s() <= 0:
        raise VlmDeadlineError(describe(False))
    future: concurrent.futures.Future[T] = concurrent.futures.Future()

    def run() -> None:
        if not future.set_running_or_notify_cancel():
            return
        try:
            future.set_result(work())
        except BaseException as exc:  # handed to the caller (or dropped after expiry)
            future.set_exception(exc)

    worker = threading.Thread(target=run, name=WORKER_THREAD_PREFIX + thread_name, daemon=True)
    worker.start()
    done, _ = concurrent.futures.wait([future], timeout=max(0.0, deadline.remaining_s()))
    if done:
        return future.result()
    with contextlib.suppress(Exception):  # the call failed already; the deadline says why
        abort()
    raise VlmDeadlineError(describe(True))
