"""Shared VLM machinery: prompts, images, parsing, config, registry, and the retry /
repair / never-raise policy run against every backend on a local fake endpoint."""

from __future__ import annotations

import dataclasses
import io
import json
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from PIL import Image
from vlm_fake_server import (
    BASE_PATHS,
    FakeVlmServer,
    Reply,
    answer_reply,
    error_reply,
    local_network_only,
    tiny_experience,
    tiny_frame,
)

from dfm2.monitor.buffer import Frame
from dfm2.reasoning import prompts
from dfm2.reasoning.base import Experience, Keyframe
from dfm2.reasoning.images import to_base64, to_data_url, to_png
from dfm2.reasoning.vlm_common import (
    MissingApiKeyError,
    VlmBackend,
    VlmConfig,
    limit_keyframes,
)
from dfm2.reasoning.vlm_parse import ParseError, extract_json, parse_causes, parse_hazards
from dfm2.reasoning.vlm_registry import (
    HAZARD_LISTERS,
    REASONERS,
    make_hazard_lister,
    make_reasoner,
    register_reasoner,
)

BACKENDS = ("openai", "anthropic", "gemini")
KEY_ENV = "DFM2_TEST_VLM_KEY"
GOOD = {
    "causes": [
        {"description": "metal shelf", "confidence": 0.2, "rationale": "near"},
        {"description": "industrial floor fan", "confidence": 0.9, "rationale": "airflow"},
    ]
}
SDK_CALLS = {
    "openai": ("openai.resources.chat.completions.Completions", "create"),
    "anthropic": ("anthropic.resources.messages.Messages", "create"),
    "gemini": ("google.genai.models.Models", "generate_content"),
}


@pytest.fixture(autouse=True)
def _local_only(monkeypatch: pytest.MonkeyPatch) -> None:
    local_network_only(monkeypatch, KEY_ENV, "test-key")


_OPEN: list[VlmBackend] = []


@pytest.fixture
def server() -> Iterator[FakeVlmServer]:
    with FakeVlmServer() as srv:
        yield srv
        while _OPEN:
            _OPEN.pop().close()


class Sleeps(list[float]):
    def __call__(self, seconds: float) -> None:
        self.append(seconds)


def backend(name: str, srv: FakeVlmServer, sleeps: Sleeps | None = None, **cfg: Any) -> VlmBackend:
    cfg.setdefault("timeout_s", 5.0)
    reasoner = make_reasoner(
        name,
        model="fake-model",
        api_key_env=KEY_ENV,
        base_url=srv.url + BASE_PATHS[name],
        sleep=sleeps if sleeps is not None else Sleeps(),
        **cfg,
    )
    assert isinstance(reasoner, VlmBackend)
    _OPEN.append(reasoner)
    return reasoner


# -- prompts -------------------------------------------------------------------------
def test_prompt_texts_are_versioned() -> None:
    # Changed a prompt or schema? Bump PROMPT_VERSION and record the new fingerprint here.
    assert (prompts.PROMPT_VERSION, prompts.prompt_fingerprint()) == ("2", "a5803ff0f680fa33")


def test_cause_prompt_grounds_the_event() -> None:
    exp = tiny_experience()
    text = prompts.cause_user_text(exp, ["onset", "peak"])
    assert exp.narrative in text and "quadrotor" in text and "tracking_error" in text
    assert '"peak_nu_m": 0.8' in text  # numpy scalars serialise
    assert "industrial floor fan: 2.0 m ahead, 0.5 m right, 0.0 m above; 2.1 m" in text
    assert "metal shelf: 1.0 m behind, 3.0 m left, 0.5 m above" in text
    assert "onset, peak" in text and '"causes"' in text and "industrial floor fan" in text
    bare = Experience(event_id="e", signal_kind="cov_trace", narrative="", facts={})
    text = prompts.cause_user_text(bare, [])
    assert "- none" in text and "(no narrative)" in text and "none attached" in text


def test_hazard_prompt_names_robot_and_clearance() -> None:
    text = prompts.hazard_user_text("wheeled robot", ["fan", "shelf", "fan"], 1)
    assert "hazardous to a wheeled robot" in text and "clearance radius in metres" in text
    assert "fan, shelf" in text and '"clearance_m"' in text


# -- images --------------------------------------------------------------------------
def test_png_round_trips_and_downscales() -> None:
    rgb = tiny_frame(0.0, 5).rgb
    decoded = np.asarray(Image.open(io.BytesIO(to_png(rgb))))
    np.testing.assert_array_equal(decoded, rgb)
    big = np.zeros((600, 1000, 3), np.uint8)
    assert Image.open(io.BytesIO(to_png(big))).size == (512, 307)
    assert Image.open(io.BytesIO(to_png(big, None))).size == (1000, 600)
    assert to_data_url(b"\x89PNG") == "data:image/png;base64," + to_base64(b"\x89PNG")


@pytest.mark.parametrize(
    ("rgb", "match"),
    [(np.zeros((4, 4), np.uint8), "shape"), (np.zeros((4, 4, 3), np.float32), "uint8")],
)
def test_png_rejects_bad_images(rgb: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=f"rgb: .*{match}"):
        to_png(rgb)


def test_limit_keyframes_keeps_onset_and_peak_first_in_time_order() -> None:
    f = tiny_frame(0.0, 0)
    kfs = tuple(Keyframe(r, f) for r in ("pre_onset", "onset", "extra", "peak", "offset"))
    assert [k.role for k in limit_keyframes(kfs, 2)] == ["onset", "peak"]
    assert [k.role for k in limit_keyframes(kfs, 4)] == ["pre_onset", "onset", "peak", "offset"]
    assert limit_keyframes(kfs, 0) == ()


# -- parsing -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "text",
    [
        json.dumps(GOOD),
        "```json\n" + json.dumps(GOOD) + "\n```",
        "Sure! Here is my analysis {not json} then " + json.dumps(GOOD) + " done.",
        '<think>maybe {"causes": 1}</think>' + json.dumps(GOOD),
        json.dumps(GOOD["causes"]),
    ],
)
def test_parse_causes_is_tolerant(text: str) -> None:
    causes = parse_causes(text)
    assert [c.description for c in causes] == ["industrial floor fan", "metal shelf"]
    assert causes[0].confidence == 0.9 and causes[0].rationale == "airflow"


def test_parse_causes_validates_items() -> None:
    items = [
        {"description": "  fan  ", "confidence": 1.7},
        {"description": "", "confidence": 0.5},
        {"description": "shelf", "confidence": "40%"},
        {"description": "crate", "confidence": "high"},
        {"description": "FAN", "confidence": 0.3},
        {"confidence": 0.9},
        "junk",
    ] + [{"description": f"x{i}", "confidence": 0.1} for i in range(6)]
    causes = parse_causes(json.dumps({"causes": items}))
    assert [c.description for c in causes][:2] == ["fan", "shelf"]
    assert causes[0].confidence == 1.0 and causes[1].confidence == pytest.approx(0.4)
    assert len(causes) == prompts.MAX_CAUSES and causes[0].rationale == ""
    assert parse_causes('{"causes": []}') == ()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty"),
        ("I think it was the fan.", "no JSON"),
        ('{"causes": "fan"}', "expected a list"),
        ('{"causes": [{"description": ""}]}', "none of the 1"),
    ],
)
def test_parse_causes_rejects_garbage(text: str, match: str) -> None:
    with pytest.raises(ParseError, match=match):
        parse_causes(text)


def test_parse_hazards() -> None:
    text = json.dumps(
        {
            "hazards": [
                {"description": "fan", "clearance_m": 2.5, "confidence": 0.8},
                {"description": "ladder", "clearance_m": -1},
                {"description": "box", "clearance_m": "far"},
            ]
        }
    )
    hazards = parse_hazards(text)
    assert [(h.description, h.clearance_m, h.confidence) for h in hazards] == [
        ("fan", 2.5, 0.8),
        ("ladder", 0.0, 1.0),
    ]
    with pytest.raises(ParseError):
        extract_json("[1, 2]", "hazards")


# -- config and registry ---------------------------------------------------------------
@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("model", ""),
        ("timeout_s", 0.0),
        ("deadline_s", 0.0),
        ("deadline_s", float("inf")),
        ("max_retries", -1),
        ("max_images", 1.5),
        ("backoff_s", float("nan")),
        ("temperature", 3.0),
        ("image_max_side", 4),
    ],
)
def test_config_rejects_bad_values_by_name(field: str, value: Any) -> None:
    kwargs: dict[str, Any] = {"model": "m", "api_key_env": "K", field: value}
    with pytest.raises(ValueError, match=f"^{field}: "):
        VlmConfig(**kwargs)


def test_config_round_trips_through_dict() -> None:
    cfg = VlmConfig(model="m", api_key_env="K", fallback_key_envs=["A"])  # type: ignore[arg-type]
    assert VlmConfig(**cfg.to_dict()) == cfg and cfg.key_envs() == ("K", "A")


def test_registry_names_and_errors() -> None:
    assert set(BACKENDS) <= set(REASONERS) and set(BACKENDS) <= set(HAZARD_LISTERS)
    defaults = {n: make_reasoner(n).config for n in BACKENDS}  # type: ignore[attr-defined]
    assert defaults["openai"].api_key_env == "OPENAI_API_KEY"
    assert defaults["anthropic"].api_key_env == "ANTHROPIC_API_KEY"
    assert defaults["gemini"].key_envs() == ("GEMINI_API_KEY", "GOOGLE_API_KEY")
    assert make_hazard_lister("gemini", max_images=1).config.max_images == 1  # type: ignore[attr-defined]
    with pytest.raises(KeyError, match="known: .*anthropic.*gemini.*openai"):
        make_reasoner("gpt-17")
    with pytest.raises(ValueError, match="already registered"):
        register_reasoner("openai", REASONERS["openai"])


# -- policy, against every backend ------------------------------------------------------
@pytest.mark.parametrize("name", BACKENDS)
def test_good_answer_becomes_ranked_causes(name: str, server: FakeVlmServer) -> None:
    server.push(answer_reply(name, GOOD))
    att = backend(name, server).infer(tiny_experience())
    assert att.ok and att.error is None, att.error
    assert [c.description for c in att.causes] == ["industrial floor fan", "metal shelf"]
    assert att.backend == f"{name}:fake-model" and att.latency_s > 0
    assert att.extra["prompt_version"] == prompts.PROMPT_VERSION and att.extra["requests"] == 1
    assert "industrial floor fan" in att.raw_response and len(server.requests) == 1


@pytest.mark.parametrize("name", BACKENDS)
def test_429_then_500_are_retried_with_backoff(name: str, server: FakeVlmServer) -> None:
    server.push(error_reply(429), error_reply(500), answer_reply(name, GOOD))
    sleeps = Sleeps()
    att = backend(name, server, sleeps, backoff_s=0.5).infer(tiny_experience())
    assert att.ok, att.error
    assert len(server.requests) == 3 and sleeps == [0.5, 1.0]


@pytest.mark.parametrize("name", BACKENDS)
def test_retry_after_header_and_cap(name: str, server: FakeVlmServer) -> None:
    server.push(error_reply(429, headers={"retry-after": "7"}), answer_reply(name, GOOD))
    sleeps = Sleeps()
    att = backend(name, server, sleeps, max_backoff_s=5.0).infer(tiny_experience())
    assert att.ok and sleeps == [5.0]


@pytest.mark.parametrize("name", BACKENDS)
def test_persistent_503_fails_after_max_retries(name: str, server: FakeVlmServer) -> None:
    server.push(*[error_reply(503, "overloaded")] * 3)
    sleeps = Sleeps()
    att = backend(name, server, sleeps, max_retries=2).infer(tiny_experience())
    assert not att.ok and att.causes == () and "503" in (att.error or "")
    assert len(server.requests) == 3 and sleeps == [1.0, 2.0]


@pytest.mark.parametrize("name", BACKENDS)
def test_client_errors_are_not_retried(name: str, server: FakeVlmServer) -> None:
    server.push(error_reply(400, "bad schema"), answer_reply(name, GOOD))
    att = backend(name, server).infer(tiny_experience())
    assert not att.ok and "400" in (att.error or "") and len(server.requests) == 1


@pytest.mark.parametrize("name", BACKENDS)
def test_timeouts_are_retried_then_fail_in_bounded_time(name: str, server: FakeVlmServer) -> None:
    server.push(*[Reply(delay_s=3.0)] * 2)
    start = time.perf_counter()
    att = backend(name, server, timeout_s=0.3, max_retries=1).infer(tiny_experience())
    elapsed = time.perf_counter() - start
    assert not att.ok and "time" in (att.error or "").lower(), att.error
    assert len(server.requests) == 2 and elapsed < 2.5 and att.latency_s <= elapsed


@pytest.mark.parametrize("name", BACKENDS)
def test_garbage_gets_one_repair_request(name: str, server: FakeVlmServer) -> None:
    server.push(answer_reply(name, "It was probably the fan."), answer_reply(name, GOOD))
    att = backend(name, server).infer(tiny_experience())
    assert att.ok and att.extra["repaired"] and att.extra["requests"] == 2
    repair = json.dumps(server.requests[1].body)
    assert "It was probably the fan." in repair and "valid JSON only" in repair


@pytest.mark.parametrize("name", BACKENDS)
def test_garbage_twice_fails(name: str, server: FakeVlmServer) -> None:
    server.push(answer_reply(name, "no idea"), answer_reply(name, "still no idea"))
    att = backend(name, server).infer(tiny_experience())
    assert not att.ok and att.causes == () and len(server.requests) == 2
    assert att.error is not None and att.error.startswith("ParseError: ")
    assert "after one repair request" in att.error and att.raw_response == "still no idea"


@pytest.mark.parametrize("name", BACKENDS)
def test_missing_key_names_the_variable(
    name: str, server: FakeVlmServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(KEY_ENV)
    reasoner = backend(name, server)
    att = reasoner.infer(tiny_experience())
    assert not att.ok and KEY_ENV in (att.error or "") and server.requests == []
    with pytest.raises(MissingApiKeyError, match=KEY_ENV):
        reasoner.check()


@pytest.mark.parametrize("name", BACKENDS)
def test_sdk_exceptions_never_escape(
    name: str, server: FakeVlmServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    server.push(Reply(raw=b"<html>not json</html>"))
    att = backend(name, server).infer(tiny_experience())
    assert not att.ok and att.error

    def boom(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("kaboom inside the SDK")

    owner, method = SDK_CALLS[name]
    monkeypatch.setattr(f"{owner}.{method}", boom)
    att = backend(name, server).infer(tiny_experience())
    assert not att.ok and att.error == "RuntimeError: kaboom inside the SDK"


@pytest.mark.parametrize("name", BACKENDS)
def test_bad_keyframe_is_a_failed_attribution(name: str, server: FakeVlmServer) -> None:
    flat = np.zeros((4, 4), np.uint8)
    bad = Frame(
        t_s=0.0, rgb=flat, depth_m=np.ones((4, 4), np.float32), K=np.eye(3), T_world_cam=np.eye(4)
    )
    exp = dataclasses.replace(tiny_experience(), keyframes=(Keyframe("onset", bad),))
    att = backend(name, server).infer(exp)
    assert not att.ok and "onset frame rgb" in (att.error or "") and server.requests == []


@pytest.mark.parametrize("name", BACKENDS)
def test_hazard_listing(name: str, server: FakeVlmServer) -> None:
    hazards = {
        "hazards": [{"description": "industrial floor fan", "clearance_m": 2.0, "confidence": 0.7}]
    }
    server.push(answer_reply(name, hazards, tool_name=prompts.HAZARD_TOOL_NAME))
    lister = backend(name, server, max_images=1)
    frames = [tiny_frame(0.0, 0), tiny_frame(1.0, 9)]
    listed = lister.list_hazards(frames, ["fan"], robot="wheeled robot")
    assert [(h.description, h.clearance_m) for h in listed] == [("industrial floor fan", 2.0)]
    body = json.dumps(server.requests[0].body)
    assert "hazardous to a wheeled robot" in body and "clearance_m" in body
    assert lister.last_error is None
    server.push(error_reply(401, "bad key"))
    assert lister.list_hazards(frames, [], robot="quadrotor") == ()
    assert lister.last_error is not None and "401" in lister.last_error
