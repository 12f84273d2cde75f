"""Anthropic backend: what goes over the wire to a local fake /v1/messages."""

from __future__ import annotations

import base64
import io
import json
from collections.abc import Iterator

import pytest
from PIL import Image
from vlm_fake_server import (
    FakeVlmServer,
    anthropic_reply,
    local_network_only,
    tiny_experience,
    tiny_frame,
)

from dfm2.reasoning import prompts
from dfm2.reasoning.vlm_anthropic import AnthropicReasoner

KEY_ENV = "DFM2_TEST_ANTHROPIC_KEY"
GOOD = {"causes": [{"description": "industrial floor fan", "confidence": 0.8, "rationale": "r"}]}


@pytest.fixture(autouse=True)
def _local_only(monkeypatch: pytest.MonkeyPatch) -> None:
    local_network_only(monkeypatch, KEY_ENV, "sk-ant-local")


_OPEN: list[AnthropicReasoner] = []


@pytest.fixture
def server() -> Iterator[FakeVlmServer]:
    with FakeVlmServer() as srv:
        yield srv
        while _OPEN:
            _OPEN.pop().close()


def reasoner(srv: FakeVlmServer, **overrides: object) -> AnthropicReasoner:
    r = AnthropicReasoner(
        AnthropicReasoner.default_config(
            model="claude-test", api_key_env=KEY_ENV, base_url=srv.url, timeout_s=5, **overrides
        )
    )
    _OPEN.append(r)
    return r


def test_request_forces_the_tool_and_carries_images(server: FakeVlmServer) -> None:
    server.push(anthropic_reply(GOOD, text="Let me look."))
    exp = tiny_experience()
    att = reasoner(server).infer(exp)
    assert att.ok and att.causes[0].description == "industrial floor fan", att.error
    assert json.loads(att.raw_response) == GOOD  # the tool input, not the text block
    req = server.requests[0]
    assert req.path == "/v1/messages" and "sk-ant-local" in json.dumps(req.headers)
    body = req.body
    assert body["model"] == "claude-test" and body["max_tokens"] == 2048
    assert body["system"] == prompts.CAUSE_SYSTEM
    assert body["tool_choice"] == {"type": "tool", "name": prompts.CAUSE_TOOL_NAME}
    (tool,) = body["tools"]
    assert tool["name"] == prompts.CAUSE_TOOL_NAME
    assert tool["input_schema"] == prompts.CAUSES_SCHEMA
    (user,) = body["messages"]
    blocks = user["content"]
    assert blocks[0]["type"] == "text" and exp.narrative in blocks[0]["text"]
    images = [b for b in blocks if b["type"] == "image"]
    assert len(images) == 3
    assert all(b["source"]["type"] == "base64" for b in images)
    assert images[0]["source"]["media_type"] == "image/png"
    png = Image.open(io.BytesIO(base64.b64decode(images[0]["source"]["data"])))
    assert png.size == (16, 16)
    kinds = [b["type"] for b in blocks[1:]]
    assert kinds == ["text", "image"] * 3  # each image right after its role label
    assert "onset keyframe" in blocks[3]["text"]


def test_plain_text_mode_and_repair_turns(server: FakeVlmServer) -> None:
    server.push(
        anthropic_reply(text="Probably a fan."),
        anthropic_reply(text="```json\n" + json.dumps(GOOD) + "\n```"),
    )
    att = reasoner(server, structured_output=False, max_output_tokens=512).infer(tiny_experience())
    assert att.ok and att.extra["repaired"], att.error
    first, second = (r.body for r in server.requests)
    assert "tools" not in first and "tool_choice" not in first and first["max_tokens"] == 512
    roles = [m["role"] for m in second["messages"]]
    assert roles == ["user", "assistant", "user"]
    assert second["messages"][1]["content"][0]["text"] == "Probably a fan."
    assert "valid JSON only" in second["messages"][2]["content"][0]["text"]


def test_tool_for_another_name_is_not_the_answer(server: FakeVlmServer) -> None:
    wrong = anthropic_reply(GOOD, tool_name="something_else")
    server.push(wrong, wrong)
    att = reasoner(server).infer(tiny_experience())
    assert not att.ok and "after one repair request" in (att.error or "")


def test_hazard_tool(server: FakeVlmServer) -> None:
    answer = {"hazards": [{"description": "ladder", "clearance_m": 1.0, "confidence": 0.6}]}
    server.push(anthropic_reply(answer, tool_name=prompts.HAZARD_TOOL_NAME))
    hazards = reasoner(server).list_hazards([tiny_frame(0.0, 3)], ["ladder"], "wheeled robot")
    assert [h.description for h in hazards] == ["ladder"]
    body = server.requests[0].body
    assert body["tool_choice"]["name"] == prompts.HAZARD_TOOL_NAME
    assert body["tools"][0]["input_schema"] == prompts.HAZARDS_SCHEMA
