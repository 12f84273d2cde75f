"""OpenAI backend: what goes over the wire to a local fake /v1/chat/completions."""

from __future__ import annotations

import base64
import io
import json
from collections.abc import Iterator

import pytest
from PIL import Image
from vlm_fake_server import (
    FakeVlmServer,
    local_network_only,
    openai_reply,
    tiny_experience,
    tiny_frame,
)

from dfm2.reasoning import prompts
from dfm2.reasoning.vlm_common import VlmConfig
from dfm2.reasoning.vlm_openai import OpenAIReasoner

KEY_ENV = "DFM2_TEST_OPENAI_KEY"
GOOD = {"causes": [{"description": "industrial floor fan", "confidence": 0.8, "rationale": "r"}]}


@pytest.fixture(autouse=True)
def _local_only(monkeypatch: pytest.MonkeyPatch) -> None:
    local_network_only(monkeypatch, KEY_ENV, "sk-local")


_OPEN: list[OpenAIReasoner] = []


@pytest.fixture
def server() -> Iterator[FakeVlmServer]:
    with FakeVlmServer() as srv:
        yield srv
        while _OPEN:
            _OPEN.pop().close()


def reasoner(srv: FakeVlmServer, **overrides: object) -> OpenAIReasoner:
    cfg = VlmConfig(model="gpt-test", api_key_env=KEY_ENV, base_url=srv.url + "/v1", timeout_s=5)
    r = OpenAIReasoner(OpenAIReasoner.default_config(**{**cfg.to_dict(), **overrides}))
    _OPEN.append(r)
    return r


def test_request_carries_model_schema_narrative_and_images(server: FakeVlmServer) -> None:
    server.push(openai_reply(json.dumps(GOOD)))
    exp = tiny_experience()
    att = reasoner(server).infer(exp)
    assert att.ok and att.causes[0].description == "industrial floor fan"
    req = server.requests[0]
    assert req.path == "/v1/chat/completions" and req.headers["authorization"] == "Bearer sk-local"
    body = req.body
    assert body["model"] == "gpt-test" and body["temperature"] == 0.0
    assert "max_completion_tokens" not in body  # None leaves the API default
    fmt = body["response_format"]
    assert fmt["type"] == "json_schema" and fmt["json_schema"]["strict"] is True
    assert fmt["json_schema"]["schema"] == prompts.CAUSES_SCHEMA
    assert fmt["json_schema"]["name"] == prompts.CAUSE_TOOL_NAME
    system, user = body["messages"]
    assert system == {"role": "system", "content": prompts.CAUSE_SYSTEM}
    parts = user["content"]
    assert parts[0]["type"] == "text" and exp.narrative in parts[0]["text"]
    images = [p for p in parts if p["type"] == "image_url"]
    labels = [p["text"] for p in parts[1:] if p["type"] == "text"]
    assert len(images) == 3 and [lbl.split(": ")[1].split()[0] for lbl in labels] == [
        "pre_onset",
        "onset",
        "peak",
    ]
    url = images[1]["image_url"]["url"]
    assert url.startswith("data:image/png;base64,")
    png = Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1])))
    assert png.size == (16, 16) and png.format == "PNG"


def test_max_images_and_options(server: FakeVlmServer) -> None:
    server.push(openai_reply(json.dumps(GOOD)))
    exp = tiny_experience(roles=("pre_onset", "onset", "peak", "offset", "extra"))
    r = reasoner(
        server, max_images=2, temperature=None, max_output_tokens=300, structured_output=False
    )
    assert r.infer(exp).ok
    body = server.requests[0].body
    parts = body["messages"][1]["content"]
    assert sum(p["type"] == "image_url" for p in parts) == 2
    assert "onset keyframe" in json.dumps(parts) and "peak keyframe" in json.dumps(parts)
    assert "temperature" not in body and "response_format" not in body
    assert body["max_completion_tokens"] == 300


def test_repair_turn_follows_the_conversation(server: FakeVlmServer) -> None:
    server.push(openai_reply("the fan, I reckon"), openai_reply(json.dumps(GOOD)))
    assert reasoner(server).infer(tiny_experience()).ok
    messages = server.requests[1].body["messages"]
    assert [m["role"] for m in messages] == ["system", "user", "assistant", "user"]
    assert messages[2]["content"] == "the fan, I reckon"
    assert "valid JSON only" in messages[3]["content"]


def test_refusal_fails_without_repair(server: FakeVlmServer) -> None:
    server.push(openai_reply(None, refusal="I can't help with that."))
    att = reasoner(server).infer(tiny_experience())
    assert not att.ok and att.error == "RefusalError: I can't help with that."
    assert len(server.requests) == 1


def test_hazard_request_uses_hazard_schema(server: FakeVlmServer) -> None:
    answer = {"hazards": [{"description": "fan", "clearance_m": 1.5, "confidence": 0.9}]}
    server.push(openai_reply(json.dumps(answer)))
    frames = [tiny_frame(0.0, 1)]
    listing = reasoner(server).query_hazards(frames, ["fan"], robot="quadrotor")
    assert listing.ok and listing.hazards[0].clearance_m == 1.5
    fmt = server.requests[0].body["response_format"]["json_schema"]
    assert fmt["name"] == prompts.HAZARD_TOOL_NAME and fmt["schema"] == prompts.HAZARDS_SCHEMA
