"""SigLIP dense features, MaskCLIP-style (paper §IV-A's SigLIP language space).

SigLIP's vision tower pools its patch tokens with an attention head: a learned probe
attends to all tokens, and the attention output goes through ``out_proj`` and a
residual MLP. Following MaskCLIP, every patch token is sent through that head *as if
the probe attended to it alone* — value projection → ``out_proj`` → ``+ MLP(LN(·))``
— which lands each token in the space of the pooled image embedding, i.e. the space
that ``get_text_features`` is trained against. The result is an (h, w, D) grid with
h = w = image_size / patch_size, D = the vision hidden size (= the text projection
size in SigLIP), L2-normalised.

Preprocessing (no processor needed): the RGB image is resized to image_size ×
image_size (bilinear, antialiased; aspect ratio not kept) and normalised with mean =
std = 0.5. ``DenseFeatures.stride_px`` is round(H / h) original pixels — approximate
when H is not a multiple of h; :func:`~dfm2.perception.hotspots.hotspot_search`
then spreads the cells evenly over the image.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch.nn import functional as tnf

from dfm2._checks import check_rgb
from dfm2.perception.base import DenseFeatures, DenseLanguageEncoder, text_list
from dfm2.perception.errors import EncoderUnavailableError

Tokenizer = Callable[[list[str]], Any]
"""texts → (T, L) token ids (tensor / array / mapping with "input_ids")."""


def hf_offline() -> bool:
    """True when HF_HUB_OFFLINE (or TRANSFORMERS_OFFLINE) asks for no network."""
    flags = (os.environ.get(k, "") for k in ("HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE"))
    return any(f.strip().lower() in ("1", "true", "yes", "on") for f in flags)


def _token_ids(tokens: Any) -> torch.Tensor:
    if isinstance(tokens, dict) or hasattr(tokens, "keys"):
        tokens = tokens["input_ids"]
    ids = torch.as_tensor(np.asarray(tokens) if not torch.is_tensor(tokens) else tokens)
    if ids.ndim != 2:
        raise ValueError(f"tokenizer: must return (T, L) token ids, got shape {tuple(ids.shape)}")
    return ids.long()


class SiglipDenseEncoder(DenseLanguageEncoder):
    """Dense SigLIP image features and SigLIP text features in one space.

    Parameters
    ----------
    model: a ``transformers.SiglipModel`` (SigLIP v1 layout with the attention
        pooling head).
    tokenizer: texts → (T, L) token ids, padded the way the model was trained
        (SigLIP: ``padding="max_length"``, 64 tokens).
    model_name: name in :attr:`encoder_id` (default: the model's ``name_or_path``).
    device: torch device string (default CPU; no autocast, float32).
    """

    def __init__(
        self,
        model: Any,
        tokenizer: Tokenizer,
        *,
        model_name: str | None = None,
        device: str = "cpu",
    ) -> None:
        vision = getattr(model, "vision_model", None)
        if vision is None or not hasattr(model, "get_text_features"):
            raise ValueError(f"model: expected a transformers SiglipModel, got {type(model)}")
        if not getattr(vision, "use_head", False) or not hasattr(vision, "head"):
            raise ValueError("model: the vision tower has no attention-pooling head")
        if not callable(tokenizer):
            raise ValueError(f"tokenizer: must be callable, got {type(tokenizer).__name__}")
        cfg = model.config
        self._dim = int(cfg.vision_config.hidden_size)
        text_dim = int(getattr(cfg.text_config, "projection_size", None) or 0) or int(
            cfg.text_config.hidden_size
        )
        if text_dim != self._dim:
            raise ValueError(
                f"model: text projection size {text_dim} != vision hidden size {self._dim}"
            )
        self.image_size = int(cfg.vision_config.image_size)
        self.patch_size = int(cfg.vision_config.patch_size)
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.tokenizer = tokenizer
        name = model_name or str(getattr(cfg, "name_or_path", "") or "") or "custom"
        self.model_name = name.rstrip("/").split("/")[-1] if Path(name).exists() else name

    @classmethod
    def from_pretrained(
        cls, path_or_id: str | os.PathLike, device: str = "cpu", tokenizer: Tokenizer | None = None
    ) -> SiglipDenseEncoder:
        """Load a SigLIP checkpoint (hub id or local directory); offline when HF_HUB_OFFLINE
        is set or ``path_or_id`` is a directory. The tokenizer defaults to the
        checkpoint's ``AutoTokenizer`` (padding to max_length)."""
        from transformers import AutoTokenizer, SiglipModel

        source = str(path_or_id)
        local = hf_offline() or Path(source).is_dir()
        try:
            model = SiglipModel.from_pretrained(source, local_files_only=local)
            if tokenizer is None:
                tok = AutoTokenizer.from_pretrained(source, local_files_only=local)
                length = int(model.config.text_config.max_position_embeddings)

                def tokenizer(texts: list[str]) -> Any:
                    return tok(
                        texts,
                        padding="max_length",
                        truncation=True,
                        max_length=length,
                        return_tensors="pt",
                    )["input_ids"]

        except (OSError, ImportError, ValueError) as exc:
            raise EncoderUnavailableError(
                f"siglip: cannot load {source!r} ({type(exc).__name__}: {exc}). Give a local "
                "directory holding the checkpoint (config.json, model.safetensors, tokenizer "
                "files; the SigLIP tokenizer needs 'sentencepiece'), or download it first "
                "without HF_HUB_OFFLINE set"
            ) from exc
        return cls(model, tokenizer, model_name=source, device=device)

    @property
    def encoder_id(self) -> str:
        return f"siglip/{self.model_name}"

    @property
    def embedding_dim(self) -> int:
        return self._dim

    @property
    def patch_stride_px(self) -> int:
        """Patch size in model-input pixels (the input is image_size × image_size)."""
        return self.patch_size

    @torch.no_grad()
    def dense_tokens(self, pixel_values: torch.Tensor) -> torch.Tensor:
        """(B, N, D) un-normalised joint-space features of (B, 3, S, S) normalised pixels."""
        vision = self.model.vision_model
        out = vision(pixel_values=pixel_values, output_hidden_states=True)
        x = vision.post_layernorm(out.hidden_states[-1])  # (B, N, E)
        head = vision.head
        attn = head.attention
        E = attn.embed_dim
        w_v = attn.in_proj_weight[2 * E :] if attn._qkv_same_embed_dim else attn.v_proj_weight
        b_v = None if attn.in_proj_bias is None else attn.in_proj_bias[2 * E :]
        y = attn.out_proj(tnf.linear(x, w_v, b_v))  # the probe "attending" to one token
        return y + head.mlp(head.layernorm(y))

    def encode_image(self, rgb: NDArray[np.uint8]) -> DenseFeatures:
        """(g, g, D) features of an (H, W, 3) uint8 image; g = image_size / patch_size."""
        img = check_rgb(rgb, "rgb")
        H, W = img.shape[:2]
        x = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None].float() / 255.0
        S = self.image_size
        x = tnf.interpolate(x, size=(S, S), mode="bilinear", align_corners=False, antialias=True)
        x = ((x - 0.5) / 0.5).to(self.device)
        tokens = self.dense_tokens(x)[0]
        g = S // self.patch_size
        if tokens.shape[0] != g * g:
            raise ValueError(f"model: produced {tokens.shape[0]} patch tokens, expected {g * g}")
        feats = tnf.normalize(tokens.float(), dim=-1).reshape(g, g, self._dim)
        stride = max(1, round(H / g))
        return DenseFeatures(feats.cpu().numpy().astype(np.float32), stride, (H, W))

    @torch.no_grad()
    def encode_text(self, texts: Sequence[str]) -> NDArray[np.float32]:
        """(T, D) float32 unit SigLIP text features."""
        texts = text_list(texts)
        if not texts:
            return np.zeros((0, self._dim), dtype=np.float32)
        ids = _token_ids(self.tokenizer(texts)).to(self.device)
        out = self.model.get_text_features(input_ids=ids)
        emb = out if torch.is_tensor(out) else out.pooler_output
        return tnf.normalize(emb.float(), dim=-1).cpu().numpy().astype(np.float32)
