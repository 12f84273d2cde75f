"""Built-in encoder backends, registered by name (``make_encoder(name, **options)``),
and :class:`EncoderConfig`, the typed choice of one with its options.

"sim-labels": :class:`~dfm2.perception.sim_labels.SimLabelEncoder` (MiniLM features
of the simulator's instance labels; options: ``label_names``, ``config``, ``embedder``
or any :class:`SimLabelEncoderConfig` field such as ``stride_px=4``).
"siglip": :class:`~dfm2.perception.siglip.SiglipDenseEncoder` (options: ``model`` +
``tokenizer`` for an already-built SiglipModel, else ``path_or_id`` and ``device``).
"naradio": :class:`~dfm2.perception.naradio.NaRadioEncoder` (its constructor's options).

Each backend's options are a frozen dataclass whose fields are its factory's
keywords (:class:`SimLabelEncoderConfig`, :class:`SiglipOptions`,
:class:`NaRadioOptions`); an already built model goes in as a component instead.
The torch-backed factories import their module on first use, so registering them
costs nothing.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar

from dfm2.perception.base import (
    ENCODER_OPTIONS,
    ENCODERS,
    DenseLanguageEncoder,
    make_encoder,
    register_encoder,
)
from dfm2.perception.sim_labels import SimLabelEncoder, SimLabelEncoderConfig

DEFAULT_SIGLIP = "google/siglip-base-patch16-224"


def make_sim_label_encoder(
    label_names: Mapping[int, str] | None = None,
    config: SimLabelEncoderConfig | None = None,
    embedder: Any = None,
    **config_fields: Any,
) -> SimLabelEncoder:
    """SimLabelEncoder; keyword ``config_fields`` override fields of ``config``."""
    known = {f.name for f in fields(SimLabelEncoderConfig)}
    unknown = sorted(set(config_fields) - known)
    if unknown:
        raise ValueError(f"sim-labels: unknown option(s) {unknown}; known: {sorted(known)}")
    cfg = replace(config or SimLabelEncoderConfig(), **config_fields)
    return SimLabelEncoder(label_names, cfg, embedder)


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


BUILTIN_ENCODERS: dict[str, tuple[Any, type]] = {
    "sim-labels": (make_sim_label_encoder, SimLabelEncoderConfig),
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
    name: str = "sim-labels"
    options: Any = None

    def __post_init__(self) -> None:
        if self.name not in ENCODERS:
            raise ValueError(f"encoder.name: unknown {self.name!r}; known: {sorted(ENCODERS)}")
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
        return ENCODER_OPTIONS.get(name)

    def build(self) -> DenseLanguageEncoder:
        """The encoder: ``make_encoder(name, **the options' fields)``."""
        opts = self.options
        kwargs = {} if opts is None else {f.name: getattr(opts, f.name) for f in fields(opts)}
        return make_encoder(self.name, **kwargs)
