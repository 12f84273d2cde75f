"""OpenAI (and any OpenAI-compatible endpoint) cause reasoner and hazard lister.

Official ``openai`` SDK, Chat Completions: keyframes go as ``image_url`` parts
holding PNG data URLs, each after a text part naming its role; the answer is
constrained with ``response_format={"type": "json_schema", ..., "strict": True}``.
``base_url`` points it at vLLM, Ollama, LM Studio or Gemini's OpenAI-compatible
endpoint (see docs/reasoning-backends.md); a local server takes any dummy key.
"""

from __future__ import annotations

from typing import Any

import openai

from dfm2.reasoning.images import to_data_url
from dfm2.reasoning.vlm_common import VlmAnswer, VlmRequest, token_usage
from dfm2.reasoning.vlm_stainless import StainlessSdkBackend


class RefusalError(RuntimeError):
    """The model refused to answer (OpenAI's ``message.refusal``)."""


def build_messages(request: VlmRequest) -> list[dict[str, Any]]:
    """Chat messages: system, user (text + labelled image parts), then any repair turns."""
    content: list[dict[str, Any]] = [{"type": "text", "text": request.user}]
    for image in request.images:
        content.append({"type": "text", "text": image.label})
        content.append({"type": "image_url", "image_url": {"url": to_data_url(image.png)}})
    messages: list[dict[str, Any]] = [
        {"role": "system", "content": request.system},
        {"role": "user", "content": content},
    ]
    for answer, followup in request.followups:
        messages.append({"role": "assistant", "content": answer})
        messages.append({"role": "user", "content": followup})
    return messages


class OpenAIReasoner(StainlessSdkBackend):
    """``openai`` backend: post-hoc causes (:meth:`infer`) and anticipative hazards."""

    name = "openai"
    default_model = "gpt-4o-mini"
    default_key_env = "OPENAI_API_KEY"
    sdk = openai
    client_class_name = "OpenAI"

    def _send(self, client: Any, request: VlmRequest, timeout_s: float) -> VlmAnswer:
        cfg = self.config
        kwargs: dict[str, Any] = {}
        if cfg.structured_output:
            kwargs["response_format"] = {
                "type": "json_schema",
                "json_schema": {
                    "name": request.tool_name,
                    "schema": request.schema,
                    "strict": True,
                },
            }
        if cfg.temperature is not None:
            kwargs["temperature"] = cfg.temperature
        if cfg.max_output_tokens is not None:
            kwargs["max_completion_tokens"] = cfg.max_output_tokens
        response = client.chat.completions.create(
            model=cfg.model, messages=build_messages(request), timeout=timeout_s, **kwargs
        )
        if not response.choices:
            return VlmAnswer(text="")
        message = response.choices[0].message
        if getattr(message, "refusal", None):
            raise RefusalError(message.refusal)
        usage = token_usage(response.usage, "prompt_tokens", "completion_tokens")
        return VlmAnswer(text=message.content or "", usage=usage)
