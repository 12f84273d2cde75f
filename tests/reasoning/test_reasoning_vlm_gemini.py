"""Gemini backend: what goes over the wire to a local fake models/{model}:generateContent."""

from __future__ import annotations

import base64
import io
import json
from collections.abc import Iterator

import pytest
from PIL import Image
from vlm_fake_server import (
    FakeVlmServer,
    Reply,
    gemini_reply,
    local_network_only,
    tiny_experience,
    tiny_frame,
)

from dfm2.reasoning import prompts
from dfm2.reasoning.vlm_gemini import GeminiReasoner

GOOD = {"causes": [{"description": "industrial floor fan", "confidence": 0.8, "rationale": "r"}]}


@pytest.fixture(autouse=True)
def _local_only(monkeypatch: pytest.MonkeyPatch) -> None:
    local_network_only(monkeypatch, "GOOGLE_API_KEY", "g-local")  # the fallback variable
    monkeypatch.setenv("GOOGLE_GENAI_USE_VERTEXAI", "true")  # must be ignored
    monkeypatch.delenv("GEMINI_API_KEY", raising=False)


_OPEN: list[GeminiReasoner] = []


@pytest.fixture
def server() -> Iterator[FakeVlmServer]:
    with FakeVlmServer() as srv:
        yield srv
        while _OPEN:
            _OPEN.pop().close()


def reasoner(srv: FakeVlmServer, **overrides: object) -> GeminiReasoner:
    r = GeminiReasoner(
        GeminiReasoner.default_config(
            model="gemini-test", base_url=srv.url, timeout_s=5, **overrides
        )
    )
    _OPEN.append(r)
    return r


def test_request_carries_schema_and_inline_images(server: FakeVlmServer) -> None:
    server.push(gemini_reply(json.dumps(GOOD)))
    exp = tiny_experience()
    att = reasoner(server).infer(exp)
    assert att.ok and att.causes[0].description == "industrial floor fan", att.error
    assert att.extra["usage"] == {"input_tokens": 10, "output_tokens": 5}
    req = server.requests[0]
    assert req.path.endswith("/models/gemini-test:generateContent"), req.path
    assert req.headers["x-goog-api-key"] == "g-local"
    body = req.body
    gen = body["generationConfig"]
    assert gen["responseMimeType"] == "application/json"
    assert gen["responseJsonSchema"] == prompts.CAUSES_SCHEMA and gen["temperature"] == 0.0
    assert "maxOutputTokens" not in gen
    assert body["systemInstruction"]["parts"][0]["text"] == prompts.CAUSE_SYSTEM
    (user,) = body["contents"]
    parts = user["parts"]
    assert user["role"] == "user" and exp.narrative in parts[0]["text"]
    inline = [p["inlineData"] for p in parts if "inlineData" in p]
    # the SDK spells it mime_type (proto JSON accepts either spelling)
    assert len(inline) == 3
    assert all(d.get("mimeType", d.get("mime_type")) == "image/png" for d in inline)
    png = Image.open(io.BytesIO(base64.urlsafe_b64decode(inline[2]["data"])))  # SDK: url-safe
    assert png.size == (16, 16)
    assert "peak keyframe" in parts[5]["text"] and "inlineData" in parts[6]


def test_repair_turns_and_plain_mode(server: FakeVlmServer) -> None:
    server.push(gemini_reply("a fan?"), gemini_reply(json.dumps(GOOD)))
    att = reasoner(server, structured_output=False, max_output_tokens=256).infer(tiny_experience())
    assert att.ok and att.extra["repaired"]
    first, second = (r.body for r in server.requests)
    assert "responseJsonSchema" not in first["generationConfig"]
    assert first["generationConfig"]["maxOutputTokens"] == 256
    assert [c["role"] for c in second["contents"]] == ["user", "model", "user"]
    assert second["contents"][1]["parts"][0]["text"] == "a fan?"
    assert "valid JSON only" in second["contents"][2]["parts"][0]["text"]


def test_thought_parts_are_not_the_answer(server: FakeVlmServer) -> None:
    reply = gemini_reply(json.dumps(GOOD))
    parts = reply.body["candidates"][0]["content"]["parts"]
    parts.insert(0, {"text": '{"causes": []}', "thought": True})
    server.push(reply)
    att = reasoner(server).infer(tiny_experience())
    assert att.ok and len(att.causes) == 1


def test_blocked_prompt_fails_without_repair(server: FakeVlmServer) -> None:
    server.push(Reply(body={"promptFeedback": {"blockReason": "SAFETY"}}))
    att = reasoner(server).infer(tiny_experience())
    assert not att.ok and (att.error or "").startswith("BlockedError: ") and "SAFETY" in att.error
    assert len(server.requests) == 1


def test_hazard_schema(server: FakeVlmServer) -> None:
    answer = {"hazards": [{"description": "fan", "clearance_m": 2.0, "confidence": 0.5}]}
    server.push(gemini_reply(json.dumps(answer)))
    listing = reasoner(server).query_hazards([tiny_frame(0.0, 2)], [], "quadrotor")
    assert listing.ok and listing.hazards[0].description == "fan"
    gen = server.requests[0].body["generationConfig"]
    assert gen["responseJsonSchema"] == prompts.HAZARDS_SCHEMA
