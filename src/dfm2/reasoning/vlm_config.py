"""Typed config and provider-neutral messages of the VLM backends (see vlm_common)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from dfm2.reasoning.base import BackendReply, ListedHazard


@dataclass(frozen=True)
class VlmConfig:
    """Settings of one VLM backend (written beside results: holds no secret).

    model: provider model id; api_key_env: environment variable holding the key
    (``fallback_key_envs`` are tried after it); base_url: another endpoint (an
    OpenAI-compatible server, a proxy, a local fake) or None for the provider's;
    timeout_s: per socket read of one HTTP request [s]; deadline_s: wall-clock bound
    of one whole call — every request, retry, backoff and the repair turn — [s],
    whatever the server does (see vlm_deadline); max_retries: retries after the
    first try; backoff_s / max_backoff_s: exponential retry delay and its cap [s];
    max_images: keyframes attached at most (0: text only); image_max_side: PNG
    downscale [px] (None: full size); temperature: None omits it (reasoning models
    such as o4-mini accept only their default); max_output_tokens: None leaves the
    API's default (Anthropic, which requires one, gets 2048) — reasoning/thinking
    models spend part of it on hidden reasoning; structured_output: send the JSON
    schema (json_schema response format, forced tool, response schema) — turn it off
    for endpoints that reject it; fallback_key_envs: more variables for the key.
    """

    model: str
    api_key_env: str
    base_url: str | None = None
    timeout_s: float = 30.0
    deadline_s: float = 120.0
    max_retries: int = 3
    backoff_s: float = 1.0
    max_backoff_s: float = 30.0
    max_images: int = 4
    image_max_side: int | None = 512
    temperature: float | None = 0.0
    max_output_tokens: int | None = None
    structured_output: bool = True
    fallback_key_envs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.model, str) or not self.model.strip():
            raise ValueError("model: must be a non-empty model id")
        if not isinstance(self.api_key_env, str) or not self.api_key_env.strip():
            raise ValueError("api_key_env: must name an environment variable")
        for name in ("timeout_s", "deadline_s", "backoff_s", "max_backoff_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name}: must be a number, got {value!r}")
            positive = name in ("timeout_s", "deadline_s")
            if not math.isfinite(value) or value < 0 or (positive and value == 0):
                raise ValueError(
                    f"{name}: must be a finite number ≥ 0 (> 0 for timeout_s and deadline_s), "
                    f"got {value!r}"
                )
        for name in ("max_retries", "max_images"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}: must be an integer ≥ 0, got {value!r}")
        if self.image_max_side is not None and self.image_max_side < 16:
            raise ValueError(f"image_max_side: must be ≥ 16 px or None, got {self.image_max_side}")
        if self.temperature is not None and not 0.0 <= self.temperature <= 2.0:
            raise ValueError(f"temperature: must be in [0, 2] or None, got {self.temperature}")
        if self.max_output_tokens is not None and self.max_output_tokens < 1:
            raise ValueError(
                f"max_output_tokens: must be ≥ 1 or None, got {self.max_output_tokens}"
            )
        object.__setattr__(self, "fallback_key_envs", tuple(self.fallback_key_envs))

    def key_envs(self) -> tuple[str, ...]:
        """Environment variables searched for the API key, in order."""
        return (self.api_key_env, *self.fallback_key_envs)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able resolved config."""
        return asdict(self)


class MissingApiKeyError(RuntimeError):
    """No API key in any of the configured environment variables."""


@dataclass(frozen=True)
class VlmImage:
    """One attached image: the label sent just before it, and its PNG bytes."""

    label: str
    png: bytes


@dataclass(frozen=True)
class VlmRequest:
    """A provider-neutral request: system text, user text, labelled images, the output
    schema and its tool name, and for a repair the turns to append after the first
    user turn — (assistant's previous answer, our follow-up) pairs."""

    system: str
    user: str
    images: tuple[VlmImage, ...]
    schema: dict[str, Any]
    tool_name: str
    followups: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class VlmAnswer:
    """The raw text of one answer (for a forced tool: its input as JSON) and token usage."""

    text: str
    usage: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class HazardListing(BackendReply):
    """An anticipative query's full answer; ``ok`` False means it failed (``error``)."""

    hazards: tuple[ListedHazard, ...]
    backend: str
