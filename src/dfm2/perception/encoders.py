"""Built-in encoder backends, registered by name (``make_encoder(name, **options)``).

"sim-labels": :class:`~dfm2.perception.sim_labels.SimLabelEncoder` (MiniLM features
of the simulator's instance labels; options: ``label_names``, ``config``, ``embedder``
or any :class:`SimLabelEncoderConfig` field such as ``stride_px=4``).
"siglip": :class:`~dfm2.perception.siglip.SiglipDenseEncoder` (options: ``model`` +
``tokenizer`` for an already-built SiglipModel, else ``path_or_id`` and ``device``).
"naradio": :class:`~dfm2.perception.naradio.NaRadioEncoder` (its constructor's options).

The torch-backed factories import their module on first use, so registering them
costs nothing.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields, replace
from typing import Any

from dfm2.perception.base import ENCODERS, DenseLanguageEncoder, register_encoder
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


BUILTIN_ENCODERS = {
    "sim-labels": make_sim_label_encoder,
    "siglip": make_siglip_encoder,
    "naradio": make_naradio_encoder,
}


def register_builtin_encoders() -> None:
    """Register the built-in backends (idempotent; a user's override is kept)."""
    for name, factory in BUILTIN_ENCODERS.items():
        if name not in ENCODERS:
            register_encoder(name, factory)


register_builtin_encoders()
