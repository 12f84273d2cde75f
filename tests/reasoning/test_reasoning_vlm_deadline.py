"""One wall-clock deadline per VLM call, and no secret in what comes back.

Every backend's official SDK is pointed at a local fake server (127.0.0.1) that
misbehaves the ways a real network or a hostile proxy can: trickling one byte a
second, sending headers and then nothing, streaming an endless body. Whatever it
does, the call must come back within ``deadline_s`` + 0.5 s as a failed
attribution that names the backend and the deadline; its worker thread and the
server's handler threads must end. Servers that echo the key get it redacted.
"""

from __future__ import annotations

import dataclasses
import string
import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import vlm_fake_server as fake
from hypothesis import given, settings
from hypothesis import strategies as st

from dfm2.reasoning.redact import REDACTED, redact
from dfm2.reasoning.vlm_common import VlmBackend
from dfm2.reasoning.vlm_deadline import (
    READ_GRACE_S,
    WORKER_THREAD_PREFIX,
    Deadline,
    VlmDeadlineError,
    run_before,
)
from dfm2.reasoning.vlm_registry import make_reasoner

BACKENDS = ("openai", "anthropic", "gemini")
KEY_ENV = "DFM2_TEST_VLM_KEY"
KEY = "dfm2-test-secret-0123456789"
DEADLINE_S = 1.0
SLACK_S = 0.5  # the acceptance bound: deadline + 0.5 s
GOOD = {"causes": [{"description": "industrial floor fan", "confidence": 0.9, "rationale": "r"}]}


@pytest.fixture(autouse=True)
def _local_only(monkeypatch: pytest.MonkeyPatch) -> None:
    fake.local_network_only(monkeypatch, KEY_ENV, KEY)


@pytest.fixture
def server() -> Iterator[fake.FakeVlmServer]:
    with fake.FakeVlmServer() as srv:  # leaving it fails the test if a handler is still alive
        yield srv


class Sleeps(list[float]):
    def __call__(self, seconds: float) -> None:
        self.append(seconds)


def backend(name: str, srv: fake.FakeVlmServer, **cfg: Any) -> VlmBackend:
    cfg = {"deadline_s": DEADLINE_S, "timeout_s": 10.0, "sleep": Sleeps(), **cfg}
    reasoner = make_reasoner(
        name,
        model="fake-model",
        api_key_env=KEY_ENV,
        base_url=srv.url + fake.BASE_PATHS[name],
        **cfg,
    )
    assert isinstance(reasoner, VlmBackend)
    return reasoner


def workers_alive() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith(WORKER_THREAD_PREFIX)]


def wait_for_workers(timeout_s: float = 3.0) -> list[threading.Thread]:
    end = time.monotonic() + timeout_s
    while (alive := workers_alive()) and time.monotonic() < end:
        time.sleep(0.02)
    return alive


def timed_infer(reasoner: VlmBackend) -> tuple[Any, float]:
    start = time.monotonic()
    with reasoner:
        att = reasoner.infer(fake.tiny_experience())
        return att, time.monotonic() - start


# -- the deadline against a misbehaving server, for each backend ------------------------
@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.parametrize(
    ("send", "interval_s"),
    [("trickle", 1.0), ("trickle_body", 1.0), ("hang", 1.0), ("endless", 0.01)],
)
def test_a_stalling_server_cannot_hold_a_call_past_its_deadline(
    name: str, send: str, interval_s: float, server: fake.FakeVlmServer
) -> None:
    # Per-read timeout 10 s and two retries: only the deadline can end this call early.
    server.push(
        *[dataclasses.replace(fake.answer_reply(name, GOOD), send=send, interval_s=interval_s)] * 3
    )
    att, elapsed_s = timed_infer(backend(name, server, max_retries=2))
    assert elapsed_s < DEADLINE_S + SLACK_S, (send, elapsed_s)
    assert not att.ok and att.causes == () and att.latency_s <= elapsed_s
    assert att.error is not None
    assert att.error.startswith(f"VlmDeadlineError: {name} backend: deadline of 1 s (deadline_s)")
    assert "request 1 still unanswered" in att.error and att.extra["requests"] == 1
    assert wait_for_workers() == []  # the closed connection ends the SDK's thread too


@pytest.mark.parametrize("name", BACKENDS)
def test_the_deadline_spans_retries_and_the_repair_turn(
    name: str, server: fake.FakeVlmServer
) -> None:
    # A slow 503, a slow unparsable answer, then a repair request the server never answers.
    server.push(
        dataclasses.replace(fake.error_reply(503), delay_s=0.2),
        dataclasses.replace(fake.answer_reply(name, "no JSON here"), delay_s=0.2),
        dataclasses.replace(fake.answer_reply(name, GOOD), send="hang"),
    )
    att, elapsed_s = timed_infer(backend(name, server, backoff_s=0.0))
    assert elapsed_s < DEADLINE_S + SLACK_S
    assert not att.ok and "VlmDeadlineError" in (att.error or "")
    assert "request 3 still unanswered" in (att.error or "")
    assert att.extra["repaired"] and att.extra["requests"] == 3 and len(server.requests) == 3


def test_a_backoff_past_the_deadline_fails_at_once_naming_the_last_error(
    server: fake.FakeVlmServer,
) -> None:
    server.push(fake.error_reply(503, "overloaded"), fake.answer_reply("openai", GOOD))
    sleeps = Sleeps()
    att, elapsed_s = timed_infer(backend("openai", server, backoff_s=5.0, sleep=sleeps))
    assert elapsed_s < DEADLINE_S and sleeps == [] and len(server.requests) == 1
    assert att.error is not None and att.error.startswith("VlmDeadlineError: openai backend")
    assert "before retry 1 (it would start after a 5 s backoff)" in att.error
    assert "503" in att.error and "overloaded" in att.error


def test_a_fast_server_is_unaffected_and_the_client_is_reused(server: fake.FakeVlmServer) -> None:
    server.push(fake.answer_reply("gemini", GOOD), fake.answer_reply("gemini", GOOD))
    with backend("gemini", server) as reasoner:
        first = reasoner.infer(fake.tiny_experience())
        client = reasoner._client
        second = reasoner.infer(fake.tiny_experience())
        assert first.ok and second.ok and first.causes == second.causes
        assert client is not None and reasoner._client is client
    assert wait_for_workers() == []


def test_after_an_expiry_the_next_call_gets_a_fresh_client(server: fake.FakeVlmServer) -> None:
    server.push(
        fake.answer_reply("openai", GOOD),
        dataclasses.replace(fake.answer_reply("openai", GOOD), send="hang"),
    )
    server.push(fake.answer_reply("openai", GOOD))
    with backend("openai", server) as reasoner:
        assert reasoner.infer(fake.tiny_experience()).ok
        first_client = reasoner._client
        assert not reasoner.infer(fake.tiny_experience()).ok
        assert reasoner._client is None  # closed and dropped at the deadline
        att = reasoner.infer(fake.tiny_experience())
        assert att.ok, att.error
        assert [c.description for c in att.causes] == ["industrial floor fan"]
        assert reasoner._client is not None and reasoner._client is not first_client


# -- run_before itself --------------------------------------------------------------------
def describe(started: bool) -> str:
    return "expired while running" if started else "expired before starting"


def test_run_before_returns_the_result_or_the_exception_of_the_work() -> None:
    deadline = Deadline.after(5.0)
    assert run_before(deadline, lambda: 42, abort=lambda: None, describe=describe) == 42

    def fail() -> None:
        raise KeyError("from the worker")

    with pytest.raises(KeyError, match="from the worker"):
        run_before(deadline, fail, abort=lambda: None, describe=describe)


def test_run_before_aborts_the_work_at_the_deadline() -> None:
    release = threading.Event()
    aborted: list[bool] = []

    def abort() -> None:
        aborted.append(True)
        release.set()
        raise OSError("closing failed too")  # swallowed: the deadline error says why

    start = time.monotonic()
    with pytest.raises(VlmDeadlineError, match="^expired while running$"):
        run_before(Deadline.after(0.2), lambda: release.wait(30), abort=abort, describe=describe)
    assert 0.2 <= time.monotonic() - start < 0.2 + SLACK_S and aborted == [True]
    assert wait_for_workers() == []


def test_run_before_an_expired_deadline_starts_nothing() -> None:
    started: list[bool] = []
    with pytest.raises(VlmDeadlineError, match="^expired before starting$"):
        run_before(Deadline.after(0.0), lambda: started.append(True), abort=list, describe=describe)
    assert started == [] and Deadline(0.0, 1.0).request_timeout_s(30.0) == READ_GRACE_S
    assert Deadline.after(10.0).request_timeout_s(2.5) == 2.5
    assert 1.0 < Deadline.after(1.0).request_timeout_s(30.0) <= 1.0 + READ_GRACE_S


# -- secrets ------------------------------------------------------------------------------
ECHO = f"invalid x-api-key {KEY}; you sent Authorization: Bearer tok-9f8e7d6c5b4a"


@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.parametrize(
    "reply",
    [
        fake.error_reply(401, ECHO),
        fake.error_reply(500, ECHO),
        dataclasses.replace(fake.error_reply(500, ECHO), send="trickle_body", interval_s=0.001),
    ],
    ids=["401", "500", "trickled-500"],
)
def test_a_server_echoing_the_key_gets_it_redacted(
    name: str, reply: fake.Reply, server: fake.FakeVlmServer
) -> None:
    server.push(reply)
    att, _ = timed_infer(backend(name, server, max_retries=0, deadline_s=5.0))
    assert not att.ok and att.error is not None and str(reply.status) in att.error
    assert KEY not in att.error and "tok-9f8e7d6c5b4a" not in att.error, att.error
    assert f"x-api-key {REDACTED}" in att.error and f"Bearer {REDACTED}" in att.error


@pytest.mark.parametrize("name", BACKENDS)
def test_an_answer_echoing_the_key_is_stored_redacted(
    name: str, server: fake.FakeVlmServer
) -> None:
    server.push(
        fake.answer_reply(name, f"my key is {KEY}"), fake.answer_reply(name, f"still {KEY}")
    )
    att, _ = timed_infer(backend(name, server))
    assert not att.ok and att.raw_response == f"still {REDACTED}"
    assert KEY not in (att.error or "") and KEY not in repr(att)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("authorization: Bearer abc.def-123", f"authorization: Bearer {REDACTED}"),
        ('{"api_key": "zz-top"}', f'{{"api_key": "{REDACTED}"}}'),
        ("x-goog-api-key=AIza0123", f"x-goog-api-key={REDACTED}"),
        ("GET /v1/m?alt=sse&key=abc123&x=1", f"GET /v1/m?alt=sse&key={REDACTED}&x=1"),
        (
            "Incorrect API key provided: sk-proj-abc***wxyz",
            f"Incorrect API key provided: {REDACTED}",
        ),
        ("key AIzaSyA1234567890123456789012345 rejected", f"key {REDACTED} rejected"),
        ("none of the 3 items had a description", "none of the 3 items had a description"),
    ],
)
def test_redact_removes_credential_shaped_tokens(text: str, expected: str) -> None:
    assert redact(text, ["none"]) == expected  # "none": a dummy key, too short to be one


_KEY_CHARS = string.ascii_letters + string.digits + "-_"


@settings(max_examples=100, deadline=None)
@given(
    prefix=st.text(max_size=40),
    suffix=st.text(max_size=40),
    secret=st.text(alphabet=_KEY_CHARS, min_size=8, max_size=40),
)
def test_redact_never_leaves_the_secret(prefix: str, suffix: str, secret: str) -> None:
    text = redact(f"{prefix}{secret}{suffix}{secret}", [secret, None])
    assert secret not in text and text.count(REDACTED) >= 2
