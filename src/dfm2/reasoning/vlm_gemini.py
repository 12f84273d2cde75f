"""Google Gemini cause reasoner and hazard lister.

Official ``google-genai`` SDK (``from google import genai``), ``generate_content``:
keyframes go as inline-bytes PNG parts, each after a text part naming its role;
the answer is constrained with ``response_mime_type="application/json"`` and
``response_json_schema`` (full JSON Schema, so ``additionalProperties`` and
bounds survive). The key is read from GEMINI_API_KEY, then GOOGLE_API_KEY; the
client is always the Gemini Developer API (``vertexai=False``), whatever
GOOGLE_GENAI_USE_VERTEXAI says.
"""

from __future__ import annotations

import importlib
from typing import Any

from google import genai
from google.genai import errors, types

from dfm2.reasoning.images import PNG_MIME
from dfm2.reasoning.vlm_common import VlmAnswer, VlmBackend, VlmRequest, token_usage


class BlockedError(RuntimeError):
    """Gemini blocked the prompt (``prompt_feedback.block_reason``)."""


def _transport_errors() -> tuple[type[BaseException], ...]:
    # google-genai runs on httpx or its fork httpx2 and lets their errors through.
    found: list[type[BaseException]] = []
    for module in ("httpx2", "httpx"):
        try:
            found.append(importlib.import_module(module).TransportError)
        except (ImportError, AttributeError):
            continue
    return tuple(found)


def _milliseconds(seconds: float) -> int:
    """google-genai's ``HttpOptions.timeout`` unit (whole ms, at least 1)."""
    return max(1, round(seconds * 1000))


def build_contents(request: VlmRequest) -> list[types.Content]:
    """Contents: user (text + labelled inline images), then any repair turns."""
    parts = [types.Part.from_text(text=request.user)]
    for image in request.images:
        parts.append(types.Part.from_text(text=image.label))
        parts.append(types.Part.from_bytes(data=image.png, mime_type=PNG_MIME))
    contents = [types.Content(role="user", parts=parts)]
    for answer, followup in request.followups:
        contents.append(types.Content(role="model", parts=[types.Part.from_text(text=answer)]))
        contents.append(types.Content(role="user", parts=[types.Part.from_text(text=followup)]))
    return contents


def answer_text(response: types.GenerateContentResponse) -> str:
    """Text of the first candidate's non-thought parts; raises :class:`BlockedError`."""
    if not response.candidates:
        feedback = response.prompt_feedback
        if feedback is not None and feedback.block_reason is not None:
            raise BlockedError(f"prompt blocked: {feedback.block_reason}")
        return ""
    content = response.candidates[0].content
    parts = (content.parts if content is not None else None) or []
    return "".join(p.text for p in parts if p.text and not p.thought)


class GeminiReasoner(VlmBackend):
    """``gemini`` backend: post-hoc causes (:meth:`infer`) and anticipative hazards."""

    name = "gemini"
    default_model = "gemini-2.5-flash"
    default_key_env = "GEMINI_API_KEY"
    default_fallback_key_envs = ("GOOGLE_API_KEY",)
    transport_errors = _transport_errors()

    def _make_client(self, api_key: str) -> genai.Client:
        http_options = types.HttpOptions(
            base_url=self.config.base_url,
            timeout=_milliseconds(self.config.timeout_s),
            retry_options=types.HttpRetryOptions(attempts=1),  # retries are VlmBackend's loop
        )
        return genai.Client(api_key=api_key, vertexai=False, http_options=http_options)

    def _status_code(self, exc: BaseException) -> int | None:
        return exc.code if isinstance(exc, errors.APIError) and isinstance(exc.code, int) else None

    def _send(self, client: Any, request: VlmRequest, timeout_s: float) -> VlmAnswer:
        cfg = self.config
        config = types.GenerateContentConfig(
            system_instruction=request.system,
            temperature=cfg.temperature,
            max_output_tokens=cfg.max_output_tokens,
            http_options=types.HttpOptions(timeout=_milliseconds(timeout_s)),
        )
        if cfg.structured_output:
            config.response_mime_type = "application/json"
            config.response_json_schema = request.schema
        response = client.models.generate_content(
            model=cfg.model, contents=build_contents(request), config=config
        )
        usage = token_usage(response.usage_metadata, "prompt_token_count", "candidates_token_count")
        return VlmAnswer(text=answer_text(response), usage=usage)
