"""A local fake VLM endpoint that speaks just enough OpenAI, Anthropic and Gemini.

For tests and offline smoke runs of the VLM backends: a
:class:`http.server.ThreadingHTTPServer` on ``127.0.0.1`` (port 0 → a free
port) answers every POST with the next canned :class:`Reply` from a queue and
records each request (path, headers, JSON body). It never talks to the network.
An empty queue answers HTTP 500, so a test that under-provisions replies fails
loudly instead of hanging.

    with FakeVlmServer() as server:
        server.push(openai_reply('{"causes": []}'))
        cfg = VlmConfig(model="m", api_key_env="KEY", base_url=server.url + "/v1")

Wire paths the SDKs use with a custom base URL: OpenAI ``{base}/chat/completions``
(so pass ``url + "/v1"``), Anthropic ``{base}/v1/messages``, Gemini
``{base}/{api_version}/models/{model}:generateContent`` (pass ``url``; the version
segment is the SDK's default). :data:`BASE_PATHS` and :func:`answer_reply` cover
the differences.
"""

from __future__ import annotations

import contextlib
import json
import select
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from types import TracebackType
from typing import Any

import numpy as np

from dfm2.monitor.buffer import Frame
from dfm2.reasoning.base import Candidate, Experience, Keyframe

#: How a :class:`Reply` is sent: ``"whole"`` at once; ``"trickle"`` the whole response
#: (status line, headers, body) one byte every ``interval_s``; ``"trickle_body"`` the
#: headers at once, then the body one byte every ``interval_s``; ``"hang"`` the headers
#: (announcing the body's length), then nothing; ``"endless"`` the headers (announcing
#: a 1 TB body), then 1 KiB of whitespace every ``interval_s``, forever. Every mode but
#: ``"whole"`` stops when the client goes away or the server is stopped.
SEND_MODES = ("whole", "trickle", "trickle_body", "hang", "endless")


@dataclass(frozen=True)
class Reply:
    """One canned answer: HTTP status, JSON body (or raw bytes), extra headers, a delay
    [s] before answering (to provoke client timeouts), and how it is sent (``send``, one
    of :data:`SEND_MODES`, with its pace ``interval_s`` [s])."""

    status: int = 200
    body: Any = None
    raw: bytes | None = None
    headers: dict[str, str] = field(default_factory=dict)
    delay_s: float = 0.0
    send: str = "whole"
    interval_s: float = 1.0

    def __post_init__(self) -> None:
        if self.send not in SEND_MODES:
            raise ValueError(f"send: {self.send!r} is not one of {SEND_MODES}")

    def payload(self) -> bytes:
        if self.raw is not None:
            return self.raw
        return json.dumps(self.body if self.body is not None else {}).encode()


@dataclass(frozen=True)
class RecordedRequest:
    """What a client sent: method, path, lower-cased headers, parsed JSON body."""

    method: str
    path: str
    headers: dict[str, str]
    body: Any


def openai_reply(
    content: str | None, *, model: str = "fake-model", refusal: str | None = None
) -> Reply:
    """A chat.completions answer whose assistant message content is ``content``."""
    message = {"role": "assistant", "content": content, "refusal": refusal}
    return Reply(
        body={
            "id": "chatcmpl-fake",
            "object": "chat.completion",
            "created": 0,
            "model": model,
            "choices": [{"index": 0, "message": message, "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 10, "completion_tokens": 5, "total_tokens": 15},
        }
    )


def anthropic_reply(
    tool_input: dict[str, Any] | None = None,
    *,
    text: str | None = None,
    tool_name: str = "report_causes",
) -> Reply:
    """A messages answer with one forced ``tool_use`` block (and/or a text block)."""
    content: list[dict[str, Any]] = []
    if text is not None:
        content.append({"type": "text", "text": text})
    if tool_input is not None:
        content.append(
            {"type": "tool_use", "id": "toolu_fake", "name": tool_name, "input": tool_input}
        )
    return Reply(
        body={
            "id": "msg_fake",
            "type": "message",
            "role": "assistant",
            "model": "fake-model",
            "content": content,
            "stop_reason": "tool_use" if tool_input is not None else "end_turn",
            "stop_sequence": None,
            "usage": {"input_tokens": 10, "output_tokens": 5},
        }
    )


def gemini_reply(text: str) -> Reply:
    """A generateContent answer with one text part."""
    return Reply(
        body={
            "candidates": [
                {"content": {"role": "model", "parts": [{"text": text}]}, "finishReason": "STOP"}
            ],
            "usageMetadata": {"promptTokenCount": 10, "candidatesTokenCount": 5},
        }
    )


def error_reply(
    status: int, message: str = "fake error", headers: dict[str, str] | None = None
) -> Reply:
    """An error answer in the shape all three APIs roughly share."""
    body = {"error": {"code": status, "message": message, "type": "fake_error", "status": "FAKE"}}
    return Reply(status=status, body=body, headers=dict(headers or {}))


def tiny_frame(t_s: float, value: int, size: int = 16) -> Frame:
    """A ``size``×``size`` frame whose rgb is a gradient offset by ``value``."""
    ramp = np.arange(size * size * 3, dtype=np.int64).reshape(size, size, 3)
    rgb = ((ramp + value) % 256).astype(np.uint8)
    depth = np.full((size, size), 3.0, np.float32)
    K = np.array([[size, 0.0, size / 2], [0.0, size, size / 2], [0.0, 0.0, 1.0]])
    return Frame(t_s=t_s, rgb=rgb, depth_m=depth, K=K, T_world_cam=np.eye(4))


def tiny_experience(roles: tuple[str, ...] = ("pre_onset", "onset", "peak")) -> Experience:
    """A deterministic small experience (16×16 keyframes, a fan and a shelf nearby)."""
    keyframes = tuple(Keyframe(role, tiny_frame(10.0 + i, 40 * i)) for i, role in enumerate(roles))
    candidates = (
        Candidate("industrial floor fan", (4.0, 2.5, 0.5), (2.0, -0.5, 0.0), 2.1, views=3),
        Candidate("metal shelf", (1.0, 6.0, 1.0), (-1.0, 3.0, 0.5), 3.2),
    )
    return Experience(
        event_id="evt-0001",
        signal_kind="tracking_error",
        narrative="The quadrotor drifted 0.8 m to its left while flying down the aisle.",
        facts={"peak_nu_m": np.float64(0.8), "duration_s": 1.5, "drift_direction": "left"},
        keyframes=keyframes,
        candidates=candidates,
        robot="quadrotor",
    )


#: Path to append to :attr:`FakeVlmServer.url` for each backend's ``base_url``.
BASE_PATHS = {"openai": "/v1", "anthropic": "", "gemini": ""}


def answer_reply(
    backend: str, answer: dict[str, Any] | str, tool_name: str = "report_causes"
) -> Reply:
    """A successful reply in ``backend``'s wire format carrying ``answer``: a dict is
    the JSON answer (for Anthropic: the forced tool's input), a str is raw text."""
    if backend == "anthropic":
        if isinstance(answer, dict):
            return anthropic_reply(answer, tool_name=tool_name)
        return anthropic_reply(text=answer)
    text = answer if isinstance(answer, str) else json.dumps(answer)
    if backend == "openai":
        return openai_reply(text)
    if backend == "gemini":
        return gemini_reply(text)
    raise KeyError(f"backend: no fake wire format for {backend!r}; known: {sorted(BASE_PATHS)}")


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False  # FakeVlmServer joins its handlers itself, with a bound

    def __init__(self, address: tuple[str, int], handler: type[BaseHTTPRequestHandler]) -> None:
        super().__init__(address, handler)
        self.connections: dict[threading.Thread, socket.socket] = {}
        self.connections_lock = threading.Lock()

    def finish_request(self, request: Any, client_address: Any) -> None:
        # Runs in the connection's handler thread: remember it until it ends.
        with self.connections_lock:
            self.connections[threading.current_thread()] = request
        try:
            super().finish_request(request, client_address)
        finally:
            with self.connections_lock:
                self.connections.pop(threading.current_thread(), None)


#: Body length announced by an ``"endless"`` reply [bytes].
ENDLESS_LENGTH = 10**12


def _head(reply: Reply, length: int) -> bytes:
    """Status line and headers of ``reply`` for a body of ``length`` bytes."""
    lines = [
        f"HTTP/1.1 {reply.status} {HTTPStatus(reply.status).phrase}",
        "content-type: application/json",
        f"content-length: {length}",
        *(f"{key}: {value}" for key, value in reply.headers.items()),
    ]
    return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1")


class FakeVlmServer:
    """Queue-driven fake endpoint; use as a context manager (starts and stops it).

    Leaving the context stops every handler: slow replies stop at their next pause,
    open connections are shut down, and the handler threads are joined — a handler
    still alive after ``join_timeout_s`` is an error (the fake must not leak threads).
    """

    def __init__(self, join_timeout_s: float = 5.0) -> None:
        self._replies: deque[Reply] = deque()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._join_timeout_s = join_timeout_s
        self.requests: list[RecordedRequest] = []
        self._httpd = _Server(("127.0.0.1", 0), self._handler_class())
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True
        )

    @property
    def url(self) -> str:
        """``http://127.0.0.1:PORT`` (no trailing slash)."""
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}"

    def push(self, *replies: Reply) -> None:
        """Queue replies, answered in order."""
        with self._lock:
            self._replies.extend(replies)

    def handler_threads(self) -> list[threading.Thread]:
        """The connection handler threads still running."""
        with self._httpd.connections_lock:
            return [t for t in self._httpd.connections if t.is_alive()]

    def _next(self, request: RecordedRequest) -> Reply:
        with self._lock:
            self.requests.append(request)
            return self._replies.popleft() if self._replies else error_reply(500, "queue empty")

    def __enter__(self) -> FakeVlmServer:
        self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._stop.set()
        self._httpd.shutdown()
        with self._httpd.connections_lock:
            open_connections = list(self._httpd.connections.items())
        for _, conn in open_connections:
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)  # wakes a handler waiting to read
        deadline = time.monotonic() + self._join_timeout_s
        for thread, _ in open_connections:
            thread.join(timeout=max(0.0, deadline - time.monotonic()))
        self._httpd.server_close()
        self._thread.join(timeout=5)
        alive = self.handler_threads()
        if alive and exc_type is None:
            raise RuntimeError(f"FakeVlmServer: {len(alive)} handler thread(s) did not stop")

    def _handler_class(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def do_POST(self) -> None:
                length = int(self.headers.get("content-length") or 0)
                data = self.rfile.read(length) if length else b""
                try:
                    body: Any = json.loads(data) if data else None
                except ValueError:
                    body = data.decode(errors="replace")
                headers = {k.lower(): v for k, v in self.headers.items()}
                reply = server._next(RecordedRequest("POST", self.path, headers, body))
                if reply.delay_s > 0 and server._stop.wait(reply.delay_s):
                    return
                try:
                    self._answer(reply)
                except (BrokenPipeError, ConnectionResetError):
                    self.close_connection = True  # the client gave up: nothing to tell it

            def _answer(self, reply: Reply) -> None:
                payload = reply.payload()
                endless = reply.send == "endless"
                head = _head(reply, ENDLESS_LENGTH if endless else len(payload))
                if reply.send == "whole":
                    self._write(head + payload)
                    return
                self.close_connection = True  # a stalled exchange is never reused
                if reply.send == "trickle":
                    self._trickle(head + payload, reply.interval_s)
                    return
                self._write(head)
                if reply.send == "trickle_body":
                    self._trickle(payload, reply.interval_s)
                elif endless:
                    while not server._stop.wait(reply.interval_s):
                        self._write(b" " * 1024)
                else:  # hang: wait until the client goes away or the server stops
                    while not server._stop.wait(0.02) and not self._client_gone():
                        pass

            def _write(self, data: bytes) -> None:
                self.wfile.write(data)
                self.wfile.flush()

            def _trickle(self, data: bytes, interval_s: float) -> None:
                for i in range(len(data)):
                    self._write(data[i : i + 1])
                    if server._stop.wait(interval_s):
                        return

            def _client_gone(self) -> bool:
                readable, _, _ = select.select([self.connection], [], [], 0)
                return bool(readable) and not self.connection.recv(1, socket.MSG_PEEK)

            def log_message(self, format: str, *args: Any) -> None:
                pass

        return Handler


def local_network_only(monkeypatch, key_env: str, key: str) -> None:
    """Make the SDKs talk to 127.0.0.1 directly (no proxy) and set a dummy API key."""
    for var in ("HTTP_PROXY", "HTTPS_PROXY", "ALL_PROXY", "http_proxy", "https_proxy", "all_proxy"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    monkeypatch.setenv(key_env, key)
