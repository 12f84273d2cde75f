"""Simulator stand-in for a dense language encoder: instance labels → MiniLM features.

The simulator renders a per-pixel instance-id map (``Frame.labels``) and names every
instance (``DroneWorld.label_names``). :class:`SimLabelEncoder` turns that into what
a language-aligned dense encoder such as NaRadio produces (paper §IV-A): every pixel
gets the all-MiniLM-L6-v2 embedding of its object's label (id 0 and ids without a
name get the embedding of ``nothing_text``), the per-pixel embeddings are averaged
over each ``stride_px`` × ``stride_px`` cell — so cells on an object boundary mix the
two objects' features, as patch features of a real ViT do — a little seeded Gaussian
noise is added and every cell is L2-normalised.

Image sizes that are not a multiple of the stride: the grid has ``ceil(H / s)`` ×
``ceil(W / s)`` cells tiling the image from the top-left; the last row / column of
cells is partial and averages only the pixels it covers (no padding values enter).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dfm2.monitor.buffer import Frame
from dfm2.perception.base import DenseFeatures, DenseLanguageEncoder
from dfm2.perception.text import (
    MINILM_DIM,
    MINILM_MODEL_NAME,
    MiniLMTextEmbedder,
    minilm_text_embedder,
)


@dataclass(frozen=True)
class SimLabelEncoderConfig:
    """Parameters of :class:`SimLabelEncoder`.

    Attributes
    ----------
    stride_px: image pixels per feature cell along each axis (≥ 1).
    edge_mixing: average the per-pixel embeddings of a cell (True) or give the cell
        the embedding of its most frequent label (False; ties → lowest instance id).
    noise_std: RMS norm of the Gaussian noise added to each cell's feature before
        normalisation (≥ 0); each of the D components has std ``noise_std / sqrt(D)``,
        so 0.05 moves a cosine similarity by about ±0.003 (noise that large *per
        component* would have norm ≈ 1 and swamp the label signal).
    seed: base seed (≥ 0); the noise of a frame is drawn from
        ``(seed, crc32(labels), t_s)``, so encoding the same frame twice gives the
        same features.
    nothing_text: phrase whose embedding stands for id 0 and unnamed ids.
    """

    stride_px: int = 8
    edge_mixing: bool = True
    noise_std: float = 0.05
    seed: int = 1
    nothing_text: str = "empty space"

    def __post_init__(self) -> None:
        if isinstance(self.stride_px, bool) or int(self.stride_px) != self.stride_px:
            raise ValueError(f"stride_px: must be an integer >= 1, got {self.stride_px!r}")
        if self.stride_px < 1:
            raise ValueError(f"stride_px: must be an integer >= 1, got {self.stride_px!r}")
        if not (np.isfinite(self.noise_std) and self.noise_std >= 0):
            raise ValueError(f"noise_std: must be finite and >= 0, got {self.noise_std!r}")
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")
        if not isinstance(self.nothing_text, str) or not self.nothing_text:
            raise ValueError(f"nothing_text: must be a non-empty str, got {self.nothing_text!r}")


def _checked_names(mapping: Mapping[int, str] | None) -> dict[int, str] | None:
    if mapping is None:
        return None
    if not isinstance(mapping, Mapping):
        raise ValueError(f"label_names: expected a dict id -> label, got {type(mapping).__name__}")
    out: dict[int, str] = {}
    for key, name in mapping.items():
        if isinstance(key, bool) or not isinstance(key, int | np.integer):
            raise ValueError(f"label_names: keys must be integer instance ids, got {key!r}")
        if not isinstance(name, str):
            raise ValueError(f"label_names: label of id {key} must be a str, got {name!r}")
        out[int(key)] = name
    return out


class SimLabelEncoder(DenseLanguageEncoder):
    """Dense MiniLM features from the simulator's instance labels (see module docstring).

    Parameters
    ----------
    label_names: instance id → natural-language label (``DroneWorld.label_names``);
        may be given later with :meth:`set_label_names`.
    config: pooling / noise parameters.
    embedder: MiniLM embedder to use (default: the process-wide CPU embedder
        :func:`~dfm2.perception.text.minilm_text_embedder`, whose string cache every
        default-built encoder shares).
    """

    def __init__(
        self,
        label_names: Mapping[int, str] | None = None,
        config: SimLabelEncoderConfig | None = None,
        embedder: MiniLMTextEmbedder | None = None,
    ) -> None:
        self.config = SimLabelEncoderConfig() if config is None else config
        if not isinstance(self.config, SimLabelEncoderConfig):
            raise ValueError(f"config: expected SimLabelEncoderConfig, got {self.config!r}")
        self.embedder = minilm_text_embedder() if embedder is None else embedder
        self._label_names = _checked_names(label_names)

    @property
    def encoder_id(self) -> str:
        return f"sim-labels/{MINILM_MODEL_NAME}"

    @property
    def embedding_dim(self) -> int:
        return MINILM_DIM

    @property
    def patch_stride_px(self) -> int:
        return int(self.config.stride_px)

    @property
    def label_names(self) -> dict[int, str] | None:
        """Current id → label mapping (a copy), None before one is set."""
        return None if self._label_names is None else dict(self._label_names)

    def set_label_names(self, mapping: Mapping[int, str]) -> None:
        """Use a new world's id → label mapping (the world changes per episode)."""
        if mapping is None:
            raise ValueError("label_names: expected a dict id -> label, got None")
        self._label_names = _checked_names(mapping)

    def encode_text(self, texts: Sequence[str]) -> NDArray[np.float32]:
        """(T, 384) float32 unit MiniLM embeddings of ``texts``."""
        return self.embedder.encode(texts)

    def encode_image(self, rgb: NDArray[np.uint8]) -> DenseFeatures:
        """Not possible: raises ``ValueError`` (use :meth:`encode_frame`)."""
        raise ValueError(
            "rgb: SimLabelEncoder cannot encode a bare RGB image; it needs the simulator's "
            "per-pixel instance labels — call encode_frame(frame) with frame.labels set"
        )

    def label_table(self, ids: NDArray[np.integer]) -> NDArray[np.float32]:
        """(U, 384) embeddings of the labels of instance ``ids`` (0 / unnamed → nothing)."""
        names = self._label_names or {}
        nothing = self.config.nothing_text
        texts = [nothing if int(i) == 0 else names.get(int(i), nothing) for i in ids]
        return self.encode_text(texts)

    def encode_frame(self, frame: Frame) -> DenseFeatures:
        """(ceil(H/s), ceil(W/s), 384) features of ``frame.labels`` (H, W); s = stride_px."""
        if self._label_names is None:
            raise ValueError(
                "label_names: not set; pass SimLabelEncoder(label_names=world.label_names) "
                "or call set_label_names() first"
            )
        if frame.labels is None:
            raise ValueError("frame.labels: is None; SimLabelEncoder needs the instance-id map")
        labels = np.asarray(frame.labels)
        if labels.ndim != 2 or labels.size == 0 or not np.issubdtype(labels.dtype, np.integer):
            raise ValueError(
                f"frame.labels: expected non-empty (H, W) integer ids, got {labels.shape} "
                f"{labels.dtype}"
            )
        cfg = self.config
        s = int(cfg.stride_px)
        H, W = labels.shape
        h, w = math.ceil(H / s), math.ceil(W / s)
        ids, inv = np.unique(labels, return_inverse=True)
        U = ids.size
        table = self.label_table(ids)  # (U, D)
        cell = (np.arange(H) // s)[:, None] * w + (np.arange(W) // s)[None, :]  # (H, W)
        counts = np.bincount((cell * U + inv.reshape(H, W)).ravel(), minlength=h * w * U).reshape(
            h * w, U
        )
        if cfg.edge_mixing:
            weights = (counts / counts.sum(axis=1, keepdims=True)).astype(np.float32)
        else:
            weights = np.zeros((h * w, U), dtype=np.float32)
            weights[np.arange(h * w), np.argmax(counts, axis=1)] = 1.0
        feats = weights @ table  # (h*w, D) float32
        if cfg.noise_std > 0:
            feats += self._noise(frame, labels, feats.shape)
        feats /= np.maximum(np.linalg.norm(feats, axis=1, keepdims=True), 1e-12)
        return DenseFeatures(feats.reshape(h, w, MINILM_DIM), s, (H, W))

    def _noise(
        self, frame: Frame, labels: NDArray[np.integer], shape: tuple[int, int]
    ) -> NDArray[np.float32]:
        """Seeded (h*w, D) noise, a function of (seed, labels, t_s) only."""
        crc = zlib.crc32(np.ascontiguousarray(labels, dtype=np.int64).tobytes())
        t_bits = int(np.float64(frame.t_s).view(np.uint64))
        rng = np.random.default_rng([int(self.config.seed), crc, t_bits])
        scale = self.config.noise_std / math.sqrt(shape[1])
        return rng.standard_normal(shape, dtype=np.float32) * np.float32(scale)
