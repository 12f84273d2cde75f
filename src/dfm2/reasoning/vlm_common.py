"""What every VLM backend shares: config, request assembly, retries, repair, parsing.

A backend subclasses :class:`VlmBackend` and implements three small hooks — build
its SDK client, send one provider-neutral :class:`VlmRequest` and return the raw
answer text, and read the HTTP status off its SDK's exceptions. Everything else is
here so the three backends behave identically:

* Retries are our own loop (each SDK is built with its own retries off), so policy
  and tests are uniform: HTTP 408, 429 and 5xx, timeouts and connection errors are
  retried up to ``max_retries`` times after ``backoff_s · 2^k`` seconds (k = 0, 1,
  …), or the server's ``Retry-After`` if longer, capped at ``max_backoff_s``. Other
  errors (400, 401, 404, …) fail at once.
* One deadline: a whole call (all requests, retries, backoff sleeps and the repair
  turn) ends within ``deadline_s`` of its start whatever the server does — each
  request runs under :func:`~dfm2.reasoning.vlm_deadline.run_before`, and a call
  that runs out fails with :class:`~dfm2.reasoning.vlm_deadline.VlmDeadlineError`.
* Secrets: error messages and raw answers are passed through
  :func:`~dfm2.reasoning.redact.redact` (the API key's value and credential-shaped
  tokens), so text a server echoes back cannot leak the key.
* Repair: an answer that does not parse gets exactly one follow-up turn asking for
  valid JSON only; if that fails too, the attribution fails.
* :meth:`VlmBackend.infer` never raises for a backend failure: any exception becomes
  ``Attribution(ok=False, error="Type: message")`` with the latency measured.
"""

from __future__ import annotations

import math
import os
import time
from abc import abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, TypeVar

from dfm2.monitor.buffer import Frame
from dfm2.reasoning import prompts
from dfm2.reasoning.base import (
    Attribution,
    BackendReply,
    CauseReasoner,
    Experience,
    HazardLister,
    Keyframe,
    ListedHazard,
)
from dfm2.reasoning.images import to_png
from dfm2.reasoning.redact import redact
from dfm2.reasoning.vlm_config import (
    HazardListing,
    MissingApiKeyError,
    VlmAnswer,
    VlmConfig,
    VlmImage,
    VlmRequest,
)
from dfm2.reasoning.vlm_deadline import Deadline, VlmDeadlineError, run_before
from dfm2.reasoning.vlm_parse import ParseError, parse_causes, parse_hazards

__all__ = [
    "HazardListing",
    "MissingApiKeyError",
    "VlmAnswer",
    "VlmBackend",
    "VlmConfig",
    "VlmDeadlineError",
    "VlmImage",
    "VlmRequest",
    "limit_keyframes",
    "token_usage",
]

T = TypeVar("T")
R = TypeVar("R", bound=BackendReply)

#: Keyframe roles in the order they are kept when an event has more than ``max_images``.
ROLE_PRIORITY = ("onset", "peak", "pre_onset", "offset")


@dataclass
class _Trace:
    requests: int = 0
    repaired: bool = False
    raw: str = ""
    usage: dict[str, int] = field(default_factory=dict)


def limit_keyframes(keyframes: Sequence[Keyframe], max_images: int) -> tuple[Keyframe, ...]:
    """At most ``max_images`` keyframes, kept by :data:`ROLE_PRIORITY` (unknown roles
    last) and returned in their original (chronological) order."""
    rank = {role: i for i, role in enumerate(ROLE_PRIORITY)}
    order = sorted(range(len(keyframes)), key=lambda i: (rank.get(keyframes[i].role, 99), i))
    return tuple(keyframes[i] for i in sorted(order[:max_images]))


def error_text(exc: BaseException) -> str:
    """``"Type: message"`` (one line) for an Attribution's ``error``."""
    message = " ".join(str(exc).split()) or repr(exc)
    return f"{type(exc).__name__}: {message}"


def retry_after_s(exc: BaseException) -> float:
    """The ``Retry-After`` header (seconds form) of an HTTP error, or 0."""
    headers = getattr(getattr(exc, "response", None), "headers", None)
    try:
        value = float(headers.get("retry-after")) if headers is not None else 0.0
    except (TypeError, ValueError):
        return 0.0
    return value if math.isfinite(value) and value > 0 else 0.0


def token_usage(counts: Any, input_field: str, output_field: str) -> dict[str, int]:
    """``{"input_tokens", "output_tokens"}`` read from an SDK's usage object ``counts``
    (its fields ``input_field`` / ``output_field``, None counted as 0); ``{}`` if the
    answer carried no usage."""
    if counts is None:
        return {}
    return {
        "input_tokens": getattr(counts, input_field, None) or 0,
        "output_tokens": getattr(counts, output_field, None) or 0,
    }


class VlmBackend(CauseReasoner, HazardLister):
    """Shared behaviour of the SDK backends; see the module docstring.

    ``sleep`` is what waits between retries (tests pass a recorder). ``last_error``
    holds the latest failure of :meth:`list_hazards`, which can only return ().
    """

    name: ClassVar[str] = "vlm"
    default_model: ClassVar[str] = ""
    default_key_env: ClassVar[str] = ""
    default_fallback_key_envs: ClassVar[tuple[str, ...]] = ()
    transport_errors: ClassVar[tuple[type[BaseException], ...]] = ()

    def __init__(
        self, config: VlmConfig | None = None, *, sleep: Callable[[float], None] = time.sleep
    ) -> None:
        self.config = config if config is not None else self.default_config()
        self._sleep = sleep
        self._client: Any = None
        self._client_key: str | None = None
        self.last_error: str | None = None

    @classmethod
    def default_config(cls, **overrides: Any) -> VlmConfig:
        """This backend's defaults (model, key variable), with ``overrides`` applied."""
        base = VlmConfig(
            model=cls.default_model,
            api_key_env=cls.default_key_env,
            fallback_key_envs=cls.default_fallback_key_envs,
        )
        return replace(base, **overrides)

    # -- hooks ---------------------------------------------------------------------
    @abstractmethod
    def _make_client(self, api_key: str) -> Any:
        """The SDK client, built with its own retries off and ``timeout_s``."""

    @abstractmethod
    def _send(self, client: Any, request: VlmRequest, timeout_s: float) -> VlmAnswer:
        """One API call whose socket reads each wait at most ``timeout_s`` [s]; raises
        the SDK's exceptions. Runs in a worker thread (see :meth:`_send_before`)."""

    @abstractmethod
    def _status_code(self, exc: BaseException) -> int | None:
        """The HTTP status carried by one of the SDK's exceptions, if any."""

    # -- public --------------------------------------------------------------------
    def api_key(self) -> str | None:
        """The key from the first configured environment variable that is set."""
        for env in self.config.key_envs():
            if value := os.environ.get(env, "").strip():
                return value
        return None

    def check(self) -> None:
        """Raise :class:`MissingApiKeyError` naming the variable(s) when no key is set."""
        if self.api_key() is None:
            envs = " or ".join(self.config.key_envs())
            raise MissingApiKeyError(
                f"{self.name} backend: no API key — set the environment variable {envs} "
                "(for a local OpenAI-compatible server any non-empty value works)"
            )

    def infer(self, experience: Experience) -> Attribution:
        """Ranked causes of one event; failures come back as ``ok=False``, never raised."""

        def request() -> VlmRequest:
            kept = limit_keyframes(experience.keyframes, self.config.max_images)
            images = tuple(self._image(k.frame, k.role, i, len(kept)) for i, k in enumerate(kept))
            return VlmRequest(
                system=prompts.CAUSE_SYSTEM,
                user=prompts.cause_user_text(experience, [k.role for k in kept]),
                images=images,
                schema=prompts.CAUSES_SCHEMA,
                tool_name=prompts.CAUSE_TOOL_NAME,
            )

        return self._reply(request, parse_causes, Attribution)

    def query_hazards(
        self, frames: Sequence[Frame], visible_labels: Sequence[str] = (), robot: str = "quadrotor"
    ) -> HazardListing:
        """Anticipative listing of the latest ``max_images`` frames; never raises."""

        def request() -> VlmRequest:
            kept = list(frames)[-self.config.max_images :] if self.config.max_images else []
            images = tuple(self._image(f, "view", i, len(kept)) for i, f in enumerate(kept))
            return VlmRequest(
                system=prompts.HAZARD_SYSTEM,
                user=prompts.hazard_user_text(robot, visible_labels, len(images)),
                images=images,
                schema=prompts.HAZARDS_SCHEMA,
                tool_name=prompts.HAZARD_TOOL_NAME,
            )

        return self._reply(request, parse_hazards, HazardListing)

    def list_hazards(
        self, frames: Sequence[Frame], visible_labels: Sequence[str], robot: str = "quadrotor"
    ) -> tuple[ListedHazard, ...]:
        """:meth:`query_hazards`' hazards; on failure () and ``last_error`` set."""
        listing = self.query_hazards(frames, visible_labels, robot)
        self.last_error = listing.error
        return listing.hazards

    def close(self) -> None:
        """Close the SDK client's connection pool (a later call opens a new one)."""
        self._drop_client(self._client)

    def __enter__(self) -> VlmBackend:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- machinery -----------------------------------------------------------------
    def _backend_id(self) -> str:
        return f"{self.name}:{self.config.model}"

    def _image(self, frame: Frame, role: str, index: int, count: int) -> VlmImage:
        png = to_png(frame, self.config.image_max_side, name=f"{role} frame rgb")
        label = prompts.IMAGE_LABEL.format(index=index + 1, count=count, role=role, t_s=frame.t_s)
        return VlmImage(label=label, png=png)

    def _extra(self, trace: _Trace) -> dict[str, Any]:
        return {
            "prompt_version": prompts.PROMPT_VERSION,
            "model": self.config.model,
            "requests": trace.requests,
            "repaired": trace.repaired,
            "usage": dict(trace.usage),
        }

    def _secrets(self) -> list[str | None]:
        return [os.environ.get(env) for env in self.config.key_envs()]

    def _failure(self, exc: Exception, trace: _Trace) -> str:
        text = error_text(exc)
        if isinstance(exc, ParseError) and trace.repaired:
            text += " (after one repair request)"
        return redact(text, self._secrets())

    def _reply(
        self,
        request: Callable[[], VlmRequest],
        parse: Callable[[str], tuple[T, ...]],
        reply: Callable[..., R],
    ) -> R:
        """``reply(items, backend, ...)`` of one request, timed from building it (image
        encoding included); any exception becomes ``reply((), ..., ok=False, error=...)``."""
        start, trace = time.perf_counter(), _Trace()
        deadline = Deadline.after(self.config.deadline_s)
        try:
            items = self._ask(request(), parse, trace, deadline)
        except Exception as exc:
            return reply(
                (),
                self._backend_id(),
                raw_response=redact(trace.raw, self._secrets()),
                latency_s=time.perf_counter() - start,
                ok=False,
                error=self._failure(exc, trace),
                extra=self._extra(trace),
            )
        return reply(
            items,
            self._backend_id(),
            raw_response=redact(trace.raw, self._secrets()),
            latency_s=time.perf_counter() - start,
            extra=self._extra(trace),
        )

    def _get_client(self) -> Any:
        self.check()
        key = self.api_key()
        if self._client is None or key != self._client_key:
            self._client, self._client_key = self._make_client(str(key)), key
        return self._client

    def _drop_client(self, client: Any) -> None:
        """Close ``client`` (and forget it if it is the cached one)."""
        if client is None:
            return
        if client is self._client:
            self._client, self._client_key = None, None
        if callable(getattr(client, "close", None)):
            client.close()

    def _ask(
        self, request: VlmRequest, parse: Callable[[str], T], trace: _Trace, deadline: Deadline
    ) -> T:
        answer = self._send_with_retries(request, trace, deadline)
        try:
            return parse(answer.text)
        except ParseError as err:
            trace.repaired = True
            repair = prompts.repair_text(str(err), request.schema)
            followup = replace(request, followups=((answer.text or "(empty answer)", repair),))
            return parse(self._send_with_retries(followup, trace, deadline).text)

    def _deadline_text(self, deadline: Deadline, what: str) -> str:
        return (
            f"{self.name} backend: deadline of {deadline.budget_s:g} s (deadline_s) passed "
            f"{what}; {deadline.elapsed_s():.2f} s after the call began"
        )

    def _send_before(self, request: VlmRequest, number: int, deadline: Deadline) -> VlmAnswer:
        """Request number ``number`` of this call, in a worker thread, given up (its
        client closed) when ``deadline`` passes; see :func:`run_before`."""
        client = self._get_client()
        timeout_s = deadline.request_timeout_s(self.config.timeout_s)

        def describe(started: bool) -> str:
            if not started:
                return self._deadline_text(deadline, f"before request {number} could start")
            what = f"with request {number} still unanswered (its connection was closed)"
            return self._deadline_text(deadline, what)

        return run_before(
            deadline,
            lambda: self._send(client, request, timeout_s),
            abort=lambda: self._drop_client(client),
            describe=describe,
            thread_name=self.name,
        )

    def _send_with_retries(
        self, request: VlmRequest, trace: _Trace, deadline: Deadline
    ) -> VlmAnswer:
        cfg = self.config
        for attempt in range(cfg.max_retries + 1):
            trace.requests += 1
            try:
                answer = self._send_before(request, trace.requests, deadline)
            except VlmDeadlineError:
                raise
            except Exception as exc:
                if attempt >= cfg.max_retries or not self._is_transient(exc):
                    raise
                delay = min(
                    cfg.max_backoff_s, max(cfg.backoff_s * 2.0**attempt, retry_after_s(exc))
                )
                if delay >= deadline.remaining_s():
                    what = (
                        f"before retry {attempt + 1} (it would start after a {delay:g} s "
                        f"backoff) — last error: {error_text(exc)}"
                    )
                    raise VlmDeadlineError(self._deadline_text(deadline, what)) from exc
                self._sleep(delay)
                continue
            trace.raw = answer.text
            for key, value in answer.usage.items():
                trace.usage[key] = trace.usage.get(key, 0) + int(value)
            return answer
        raise AssertionError("unreachable")  # pragma: no cover

    def _is_transient(self, exc: BaseException) -> bool:
        status = self._status_code(exc)
        if status is not None:
            return status in (408, 429) or status >= 500
        return isinstance(exc, (TimeoutError, ConnectionError, *self.transport_errors))
