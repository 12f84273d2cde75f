"""What the ``openai`` and ``anthropic`` SDKs share (both are Stainless-generated).

Each exposes a client class built as ``Client(api_key=, base_url=, timeout=,
max_retries=)``, HTTP errors as ``APIStatusError`` with a ``status_code``, and
network failures as ``APIConnectionError`` (``APITimeoutError`` included). A backend
on such an SDK names the module and its client class and implements only ``_send``.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any, ClassVar

from dfm2.reasoning.vlm_common import VlmBackend


class StainlessSdkBackend(VlmBackend):
    """A :class:`VlmBackend` on a Stainless-generated SDK: set ``sdk`` (the imported
    module) and ``client_class_name`` (e.g. ``"OpenAI"``) in the subclass; its
    ``transport_errors`` follow from the module."""

    sdk: ClassVar[ModuleType]
    client_class_name: ClassVar[str]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "sdk" in cls.__dict__:
            cls.transport_errors = (cls.sdk.APIConnectionError,)  # includes APITimeoutError

    def _make_client(self, api_key: str) -> Any:
        client_class = getattr(self.sdk, self.client_class_name)
        return client_class(
            api_key=api_key,
            base_url=self.config.base_url,
            timeout=self.config.timeout_s,
            max_retries=0,  # retries are VlmBackend's loop
        )

    def _status_code(self, exc: BaseException) -> int | None:
        return exc.status_code if isinstance(exc, self.sdk.APIStatusError) else None
