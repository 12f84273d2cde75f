"""Remove secrets from text before it is shown, stored or logged.

The VLM backends pass every error message and every raw server answer through
:func:`redact`, so an API key never reaches an ``Attribution``, a results file or a
terminal — not even when the server echoes it back (a 401 body quoting the key, a
proxy's error page with the ``Authorization`` header). Two things are replaced by
:data:`REDACTED`:

* the exact values of the given secrets (the configured API keys), where they are
  at least :data:`MIN_SECRET_CHARS` long — shorter values are the dummy keys local
  servers take ("none"), whose every occurrence in ordinary words is no secret;
* anything shaped like a credential: ``Bearer <token>``, ``sk-…`` keys (OpenAI,
  Anthropic), ``AIza…`` keys (Google), and the value after a key-like name
  (``api_key``, ``x-api-key``, ``x-goog-api-key``, ``authorization``,
  ``access_token``, ``key`` as a URL query parameter) followed by ``:`` or ``=``.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

REDACTED = "[REDACTED]"
MIN_SECRET_CHARS = 8

_TOKEN = r"[A-Za-z0-9._~+/=\-]"
_PATTERNS: tuple[tuple[re.Pattern[str], str], ...] = (
    (re.compile(rf"(?i)\b(bearer|basic)(\s+){_TOKEN}+"), rf"\1\2{REDACTED}"),
    (
        re.compile(
            r"(?i)\b(x-goog-api-key|x-api-key|api[_-]?key|access[_-]?token|authorization)"
            r"(\W{0,3}[:=]\s*[\"']?)(?!\[REDACTED\]|(?:bearer|basic)\s)[^\s\"'&,;}]+"
        ),
        rf"\1\2{REDACTED}",
    ),
    (re.compile(r"([?&]key=)[^\s\"'&#]+"), rf"\1{REDACTED}"),
    (re.compile(r"\bsk-[A-Za-z0-9_\-*]{8,}"), REDACTED),
    (re.compile(r"\bAIza[0-9A-Za-z_\-]{20,}"), REDACTED),
)


def redact(text: str, secrets: Iterable[str | None] = ()) -> str:
    """``text`` with each secret value (≥ :data:`MIN_SECRET_CHARS` characters; longest
    first, so one containing another goes whole) and each credential-shaped token
    replaced by :data:`REDACTED`."""
    values = sorted({s for s in secrets if s and len(s) >= MIN_SECRET_CHARS}, key=len, reverse=True)
    for value in values:
        text = text.replace(value, REDACTED)
    for pattern, replacement in _PATTERNS:
        text = pattern.sub(replacement, text)
    return text
