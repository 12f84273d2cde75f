"""Built-in encoder backends, registered by name (``make_encoder(name, **options)``),
and :class:`EncoderConfig`, the typed choice of one with its options.

"sim-perception" (the default): the simulator's perception model, registered by
:mod:`dfm2.sim.perception` through the ``dfm2.encoders`` entry point (options: a
``PerceptionModelConfig``).
"siglip": :class:`~dfm2.perception.siglip.SiglipDenseEncoder` (options: ``model`` +
``tokenizer`` for an already-built SiglipModel, else ``path_or_id`` and ``device``).
"naradio": :class:`~dfm2.perception.naradio.NaRadioEncoder` (its constructor's options).

Each backend's options are a frozen dataclass whose fields are its factory's
keywords (``PerceptionModelConfig``, :class:`SiglipOptions`,
:class:`NaRadioOptions`); an already built model goes in as a component instead.
The torch-backed factories import their module on first use, so registering them
costs nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, ClassVar

from dfm2._checks import check_number_fields
from dfm2.perception.base import (
    ENCODER_OPTIONS,
    ENCODERS,
    DenseLanguageEncoder,
    known_encoders,
    load_encoder_plugins,
    make_encoder,
    register_encoder,
)

DEFAULT_SIGLIP = "google/siglip-base-patch16-224"


def make_siglip_encoder(
    path_or_id: str = DEFAULT_SIGLIP,
    device: str = "cpu",
    model: Any = None,
    tokenizer: Any = None,
    model_name: str | None = None,
) -> DenseLanguageEncoder:
    """SiglipDenseEncoder from a built ``model`` (+ ``tokenizer``) or a checkpoint."""
    from dfm2.perception.siglip import SiglipDenseEncoder

    if model is not None:
        if tokenizer is None:
            raise ValueError("tokenizer: required when a built SiglipModel is given")
        return SiglipDenseEncoder(model, tokenizer, model_name=model_name, device=device)
    return SiglipDenseEncoder.from_pretrained(path_or_id, device=device, tokenizer=tokenizer)


def make_naradio_encoder(**options: Any) -> DenseLanguageEncoder:
    """NaRadioEncoder(**options)."""
    from dfm2.perception.naradio import NaRadioEncoder

    return NaRadioEncoder(**options)


@dataclass(frozen=True)
class SiglipOptions:
    """``"siglip"``: checkpoint (a hub id or a local path) and torch device."""

    path_or_id: str = DEFAULT_SIGLIP
    device: str = "cpu"


@dataclass(frozen=True)
class NaRadioOptions:
    """``"naradio"``: the options of :class:`~dfm2.perception.naradio.NaRadioEncoder`."""

    version: str = "radio_v2.5-b"
    checkpoint_path: str | None = None
    device: str = "cpu"
    adaptor: str = "siglip"
    repo_dir: str | None = None
    input_resolution: tuple[int, int] | None = None
    neighbourhood: bool = True
    gauss_std: float = 7.0

    def __post_init__(self) -> None:
        check_number_fields(self, ("gauss_std",), strict=True)


BUILTIN_ENCODERS: dict[str, tuple[Any, type]] = {
    "siglip": (make_siglip_encoder, SiglipOptions),
    "naradio": (make_naradio_encoder, NaRadioOptions),
}


def register_builtin_encoders() -> None:
    """Register the built-in backends (idempotent; a user's override is kept)."""
    for name, (factory, options) in BUILTIN_ENCODERS.items():
        if name not in ENCODERS:
            register_encoder(name, factory, options=options)


register_builtin_encoders()


@dataclass(frozen=True)
class EncoderConfig:
    """Which dense language encoder, with which options.

    name: a registered encoder (:data:`~dfm2.perception.ENCODERS`).
    options: that encoder's options dataclass (``ENCODER_OPTIONS[name]``); None gives
        its defaults (or no options, for an encoder registered without a type).
    """

    _section: ClassVar[str] = "encoder"
    name: str = "sim-perception"
    options: Any = None

    def __post_init__(self) -> None:
        if self.name not in ENCODERS and self.name not in known_encoders():
            raise ValueError(f"encoder.name: unknown {self.name!r}; known: {known_encoders()}")
        kind = self.options_type_for(self.name)
        if self.options is None and kind is not None:
            object.__setattr__(self, "options", kind())
        elif self.options is not None and (kind is None or not isinstance(self.options, kind)):
            want = "no options" if kind is None else f"a {kind.__name__}"
            got = type(self.options).__name__
            raise ValueError(f"encoder.options: {self.name!r} takes {want}, got {got}")

    @classmethod
    def options_type_for(cls, name: str) -> type | None:
        """The options dataclass registered for encoder ``name`` (None: none)."""
        load_encoder_plugins()
        return ENCODER_OPTIONS.get(name)

    def build(self) -> DenseLanguageEncoder:
        """The encoder: ``make_encoder(name, **the options' fields)``."""
        opts = self.options
        kwargs = {} if opts is None else {f.name: getattr(opts, f.name) for f in fields(opts)}
        return make_encoder(self.name, **kwargs)
