"""Anthropic (Claude) cause reasoner and hazard lister.

Official ``anthropic`` SDK, Messages API: keyframes go as base64 ``image`` blocks,
each after a text block naming its role. Structured output is a single forced tool
(``tool_choice={"type": "tool", "name": "report_causes"}``) whose ``input_schema``
is the JSON schema; the tool call's input is the answer. A forced tool cannot be
combined with extended thinking; set ``structured_output=False`` to ask for plain
JSON text instead. ``temperature`` is sent only if the installed SDK still takes it.
"""

from __future__ import annotations

import inspect
import json
from typing import Any

import anthropic

from dfm2.reasoning.images import PNG_MIME, to_base64
from dfm2.reasoning.vlm_common import VlmAnswer, VlmRequest, token_usage
from dfm2.reasoning.vlm_stainless import StainlessSdkBackend

DEFAULT_MAX_TOKENS = 2048  # the Messages API requires max_tokens

#: Recent SDKs dropped ``temperature`` from ``messages.create`` (newer Claude models
#: fix their sampling); it is sent only where the installed SDK still takes it.
SDK_TAKES_TEMPERATURE = (
    "temperature" in inspect.signature(anthropic.resources.Messages.create).parameters
)


def build_messages(request: VlmRequest) -> list[dict[str, Any]]:
    """Messages: user (text + labelled base64 image blocks), then any repair turns."""
    content: list[dict[str, Any]] = [{"type": "text", "text": request.user}]
    for image in request.images:
        content.append({"type": "text", "text": image.label})
        source = {"type": "base64", "media_type": PNG_MIME, "data": to_base64(image.png)}
        content.append({"type": "image", "source": source})
    messages: list[dict[str, Any]] = [{"role": "user", "content": content}]
    for answer, followup in request.followups:
        messages.append({"role": "assistant", "content": [{"type": "text", "text": answer}]})
        messages.append({"role": "user", "content": [{"type": "text", "text": followup}]})
    return messages


def build_tool(request: VlmRequest) -> dict[str, Any]:
    """The single tool the model is forced to call."""
    return {
        "name": request.tool_name,
        "description": "Report your answer. Call this exactly once.",
        "input_schema": request.schema,
    }


def answer_text(content: Any, tool_name: str) -> str:
    """The forced tool's input as JSON, or else the text blocks joined."""
    texts: list[str] = []
    for block in content or ():
        kind = getattr(block, "type", None)
        if kind == "tool_use" and getattr(block, "name", None) == tool_name:
            return json.dumps(block.input)
        if kind == "text":
            texts.append(block.text)
    return "\n".join(texts)


class AnthropicReasoner(StainlessSdkBackend):
    """``anthropic`` backend: post-hoc causes (:meth:`infer`) and anticipative hazards."""

    name = "anthropic"
    default_model = "claude-sonnet-4-5"
    default_key_env = "ANTHROPIC_API_KEY"
    sdk = anthropic
    client_class_name = "Anthropic"

    def _send(self, client: Any, request: VlmRequest, timeout_s: float) -> VlmAnswer:
        cfg = self.config
        kwargs: dict[str, Any] = {}
        if cfg.structured_output:
            kwargs["tools"] = [build_tool(request)]
            kwargs["tool_choice"] = {"type": "tool", "name": request.tool_name}
        if cfg.temperature is not None and SDK_TAKES_TEMPERATURE:
            kwargs["temperature"] = cfg.temperature
        response = client.messages.create(
            model=cfg.model,
            max_tokens=cfg.max_output_tokens or DEFAULT_MAX_TOKENS,
            system=request.system,
            messages=build_messages(request),
            timeout=timeout_s,
            **kwargs,
        )
        usage = token_usage(response.usage, "input_tokens", "output_tokens")
        return VlmAnswer(text=answer_text(response.content, request.tool_name), usage=usage)
