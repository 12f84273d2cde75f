"""Tolerant parsing of VLM answers into ranked causes and listed hazards.

Models wrap JSON in code fences, prepend prose or ``<think>`` blocks, or return a
bare list. :func:`extract_json` strips those and finds the first JSON value that
holds the expected list; the item parsers then validate each field: a missing or
blank description drops the item, a non-numeric confidence drops it, a numeric one
is clamped to [0, 1]. Anything that cannot be read raises :class:`ParseError`,
which the backends answer with one repair request.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

from dfm2.reasoning.base import ListedHazard, RankedCause
from dfm2.reasoning.prompts import MAX_CAUSES


class ParseError(ValueError):
    """The answer holds no usable JSON for the schema; the message says why."""


_THINK = re.compile(r"<think>.*?</think>", re.DOTALL | re.IGNORECASE)
_FENCE = re.compile(r"```[a-zA-Z0-9_-]*")


def extract_json(text: str, key: str) -> list[Any]:
    """The list under ``key`` in the first JSON object of ``text`` that has it.

    Also accepts a bare JSON list of items, or a single item object (one with a
    ``description``), wherever they start. Raises :class:`ParseError`.
    """
    if not isinstance(text, str) or not text.strip():
        raise ParseError("empty answer")
    cleaned = _FENCE.sub("", _THINK.sub("", text))
    decoder = json.JSONDecoder()
    fallback: list[Any] | None = None
    for match in re.finditer(r"[{\[]", cleaned):
        try:
            value, _ = decoder.raw_decode(cleaned, match.start())
        except ValueError:
            continue
        if isinstance(value, dict) and key in value:
            if not isinstance(value[key], list):
                raise ParseError(f'"{key}" is {type(value[key]).__name__}, expected a list')
            return value[key]
        if fallback is None and isinstance(value, list) and all(isinstance(v, dict) for v in value):
            fallback = value
        elif fallback is None and isinstance(value, dict) and "description" in value:
            fallback = [value]
    if fallback is not None:
        return fallback
    raise ParseError(f'no JSON object with a "{key}" list in the answer')


def _number(value: Any) -> float | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, str):  # "0.8" or "80%"
        s = value.strip()
        try:
            value = float(s.rstrip("%")) / (100.0 if s.endswith("%") else 1.0)
        except ValueError:
            return None
    if isinstance(value, int | float) and math.isfinite(value):
        return float(value)
    return None


def _description(item: dict[str, Any]) -> str | None:
    text = item.get("description")
    if not isinstance(text, str):
        return None
    text = " ".join(text.split())
    return text or None


def _check_items(items: list[Any], kept: int, what: str) -> None:
    if items and not kept:
        raise ParseError(
            f"none of the {len(items)} {what} has a description and a numeric confidence"
        )


def parse_causes(text: str, max_causes: int = MAX_CAUSES) -> tuple[RankedCause, ...]:
    """Ranked causes from an answer: valid items, duplicates (case-insensitive
    description) removed, sorted by confidence (stable, so ties keep the model's
    order), at most ``max_causes``. An empty ``causes`` list is a valid answer."""
    items = extract_json(text, "causes")
    causes: list[RankedCause] = []
    seen: set[str] = set()
    for item in items:
        if not isinstance(item, dict):
            continue
        description, confidence = _description(item), _number(item.get("confidence"))
        if description is None or confidence is None or description.lower() in seen:
            continue
        seen.add(description.lower())
        rationale = item.get("rationale")
        causes.append(
            RankedCause(
                description=description,
                confidence=min(1.0, max(0.0, confidence)),
                rationale=rationale.strip() if isinstance(rationale, str) else "",
            )
        )
    _check_items(items, len(causes), "causes")
    causes.sort(key=lambda c: -c.confidence)
    return tuple(causes[:max_causes])


def parse_hazards(text: str) -> tuple[ListedHazard, ...]:
    """Listed hazards from an answer, in the model's order. An item needs a
    description and a numeric ``clearance_m`` (negative → 0); a missing confidence
    reads as 1, a present one is clamped to [0, 1]."""
    items = extract_json(text, "hazards")
    hazards: list[ListedHazard] = []
    for item in items:
        if not isinstance(item, dict):
            continue
        description, clearance = _description(item), _number(item.get("clearance_m"))
        confidence = _number(item.get("confidence", 1.0))
        if description is None or clearance is None or confidence is None:
            continue
        hazards.append(
            ListedHazard(
                description=description,
                clearance_m=max(0.0, clearance),
                confidence=min(1.0, max(0.0, confidence)),
            )
        )
    _check_items(items, len(hazards), "hazards")
    return tuple(hazards)
