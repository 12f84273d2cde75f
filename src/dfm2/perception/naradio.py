"""NaRadio: RADIO features projected into the SigLIP language space (paper §IV-A).

RADIO (NVlabs) distils SigLIP, DINOv2 and SAM into one ViT; its "siglip" adaptor has
a summary head (``head_mlp``) that maps the model's summary token into SigLIP's image
embedding space and a text encoder (``tokenizer`` / ``encode_text``). As in RayFronts'
NaRadio, that summary head is applied to every spatial token, which yields dense
features comparable with SigLIP text embeddings, and the last block's attention is
replaced by NACLIP's neighbourhood attention (key–key similarity plus a Gaussian
window over the patch grid), which sharpens the spatial structure of those features.

Loading goes through ``torch.hub.load("NVlabs/RADIO", "radio_model", ...)``. Without
network access it needs (1) the hub code — a local clone (``repo_dir=``) or a copy
cached under ``torch.hub.get_dir()`` — with its dependencies ``timm`` and ``einops``,
and (2) the weights — ``checkpoint_path=`` (a RADIO ``.pth.tar``) or a copy cached in
``torch.hub.get_dir()/checkpoints``. Anything missing raises
:class:`~dfm2.perception.errors.EncoderUnavailableError` saying what and how.
torch is imported lazily, so importing this module is cheap.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dfm2._checks import check_rgb
from dfm2.perception.base import DenseFeatures, DenseLanguageEncoder, text_list
from dfm2.perception.errors import EncoderUnavailableError

RADIO_HUB_REPO = "NVlabs/RADIO"


def neighbourhood_attention(
    attn: Any, x: Any, grid_hw: tuple[int, int], gauss_std: float, num_prefix: int
) -> Any:
    """NACLIP attention with the weights of a timm ``Attention`` (``qkv``, ``proj``,
    ``num_heads``; optional ``q_norm``/``k_norm``) on (B, N, C) tokens, N = num_prefix
    + h·w: softmax(k kᵀ / sqrt(d) + G) v, G[i, j] = exp(-|p_i - p_j|² / (2 σ²)) between
    patch grid positions p (0 for prefix tokens)."""
    import torch

    B, N, C = x.shape
    heads = int(attn.num_heads)
    qkv = attn.qkv(x).reshape(B, N, 3, heads, C // heads).permute(2, 0, 3, 1, 4)
    v = qkv[2]
    k = attn.k_norm(qkv[1]) if hasattr(attn, "k_norm") else qkv[1]
    h, w = grid_hw
    if num_prefix + h * w != N:
        raise ValueError(f"x: {N} tokens, expected {num_prefix} prefix + {h}x{w} patches")
    rr, cc = torch.meshgrid(
        torch.arange(h, device=x.device), torch.arange(w, device=x.device), indexing="ij"
    )
    pos = torch.stack([rr.reshape(-1), cc.reshape(-1)], dim=1).to(x.dtype)  # (h*w, 2)
    gauss = torch.exp(-(torch.cdist(pos, pos) ** 2) / (2.0 * gauss_std**2))
    bias = torch.zeros(N, N, dtype=x.dtype, device=x.device)
    bias[num_prefix:, num_prefix:] = gauss
    logits = k @ k.transpose(-2, -1) * (C // heads) ** -0.5 + bias
    out = (logits.softmax(dim=-1) @ v).transpose(1, 2).reshape(B, N, C)
    return attn.proj(out)


class NaRadioEncoder(DenseLanguageEncoder):
    """Dense SigLIP-space features from RADIO (see module docstring).

    Parameters
    ----------
    version: RADIO release name ("radio_v2.5-b", "radio_v2.5-l", ...).
    checkpoint_path: local RADIO checkpoint file; passed to the hub entry point as the
        version (RADIO's hubconf loads a file path directly).
    device: torch device string (default CPU, float32, no autocast).
    adaptor: RADIO adaptor giving the language space ("siglip"; "clip" for older ones).
    repo_dir: local clone of NVlabs/RADIO (loads with ``source="local"``).
    input_resolution: (h, w) model input size; None → RADIO's nearest supported
        resolution to each image's size.
    neighbourhood: replace the last block's attention by NACLIP's (see above).
    gauss_std: σ of the NACLIP Gaussian window [patches].
    """

    def __init__(
        self,
        version: str = "radio_v2.5-b",
        checkpoint_path: str | Path | None = None,
        device: str = "cpu",
        adaptor: str = "siglip",
        repo_dir: str | Path | None = None,
        input_resolution: tuple[int, int] | None = None,
        neighbourhood: bool = True,
        gauss_std: float = 7.0,
    ) -> None:
        if not isinstance(version, str) or not version:
            raise ValueError(f"version: expected a RADIO version name, got {version!r}")
        if not (np.isfinite(gauss_std) and gauss_std > 0):
            raise ValueError(f"gauss_std: must be finite and > 0, got {gauss_std!r}")
        self.version, self.adaptor_name, self.device = version, adaptor, device
        self.input_resolution = input_resolution
        self.gauss_std = float(gauss_std)
        self._grid: tuple[int, int] = (0, 0)
        self._dim: int | None = None
        model = self._load(version, checkpoint_path, adaptor, repo_dir)
        self.model = model.to(device).eval()
        adaptors = getattr(self.model, "adaptors", None) or {}
        if adaptor not in adaptors:
            raise EncoderUnavailableError(
                f"adaptor: RADIO {version!r} loaded without the {adaptor!r} adaptor "
                f"(has {sorted(adaptors)}); pick one of its language adaptors"
            )
        self.lang = adaptors[adaptor]
        self.model.adaptors = None  # forward returns backbone features only
        self.patch_size = int(self.model.patch_size)
        self.num_prefix = int(getattr(self.model, "num_summary_tokens", 0))
        if neighbourhood:
            attn = self.model.model.blocks[-1].attn

            def forward(x: Any, *args: Any, **kwargs: Any) -> Any:
                return neighbourhood_attention(attn, x, self._grid, self.gauss_std, self.num_prefix)

            attn.forward = forward

    @staticmethod
    def _load(
        version: str, checkpoint_path: str | Path | None, adaptor: str, repo_dir: str | Path | None
    ) -> Any:
        try:
            import torch
        except ImportError as exc:
            raise EncoderUnavailableError(
                "naradio: needs torch (`pip install torch`, then the models extra)"
            ) from exc
        if checkpoint_path is not None and not Path(checkpoint_path).is_file():
            raise EncoderUnavailableError(
                f"checkpoint_path: {str(checkpoint_path)!r} is not a file; give the path of a "
                "downloaded RADIO checkpoint (e.g. radio_v2.5-b_half.pth.tar)"
            )
        if repo_dir is not None and not (Path(repo_dir) / "hubconf.py").is_file():
            raise EncoderUnavailableError(
                f"repo_dir: {str(repo_dir)!r} has no hubconf.py; give a local clone of "
                f"https://github.com/{RADIO_HUB_REPO}"
            )
        repo, source = (
            (str(repo_dir), "local") if repo_dir is not None else (RADIO_HUB_REPO, "github")
        )
        try:
            return torch.hub.load(
                repo,
                "radio_model",
                version=str(checkpoint_path) if checkpoint_path is not None else version,
                adaptor_names=[adaptor],
                progress=False,
                skip_validation=True,
                source=source,
            )
        except Exception as exc:
            hub = torch.hub.get_dir()
            raise EncoderUnavailableError(
                f"naradio: cannot load RADIO {version!r} with adaptor {adaptor!r} through "
                f"torch.hub ({type(exc).__name__}: {exc}). Offline it needs the hub code — "
                f"repo_dir=<local clone of {RADIO_HUB_REPO}> or a cached copy in {hub} — with "
                "'timm' and 'einops' installed, and the weights — checkpoint_path=<RADIO "
                f".pth.tar> or a cached copy in {hub}/checkpoints."
            ) from exc

    @property
    def encoder_id(self) -> str:
        return f"naradio/{self.version}/{self.adaptor_name}"

    @property
    def embedding_dim(self) -> int:
        if self._dim is None:
            self._dim = int(self.encode_text(["object"]).shape[1])
        return self._dim

    @property
    def patch_stride_px(self) -> int:
        """Patch size in model-input pixels."""
        return self.patch_size

    def encode_image(self, rgb: NDArray[np.uint8]) -> DenseFeatures:
        """(h', w', D) SigLIP-space features; h' = input height / patch size."""
        import torch
        from torch.nn import functional as tnf

        img = check_rgb(rgb, "rgb")
        H, W = img.shape[:2]
        size = self.input_resolution or tuple(self.model.get_nearest_supported_resolution(H, W))
        gh, gw = int(size[0]) // self.patch_size, int(size[1]) // self.patch_size
        x = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None].float() / 255.0
        x = tnf.interpolate(x, size=(gh * self.patch_size, gw * self.patch_size), mode="bilinear")
        self._grid = (gh, gw)
        with torch.no_grad():
            out = self.model(x.to(self.device))  # RADIO conditions [0, 1] inputs itself
            if isinstance(out, dict):
                out = out["backbone"]
            tokens = out.features if hasattr(out, "features") else out[1]  # (1, gh*gw, C)
            feats = tnf.normalize(self.lang.head_mlp(tokens).float(), dim=-1)[0]
        D = int(feats.shape[-1])
        self._dim = D
        stride = max(1, round(H / gh))
        return DenseFeatures(feats.reshape(gh, gw, D).cpu().numpy(), stride, (H, W))

    def encode_text(self, texts: Sequence[str]) -> NDArray[np.float32]:
        """(T, D) float32 unit embeddings from the adaptor's text encoder."""
        import torch
        from torch.nn import functional as tnf

        texts = text_list(texts)
        if not texts:
            return np.zeros((0, self.embedding_dim), dtype=np.float32)
        with torch.no_grad():
            tokens = self.lang.tokenizer(texts).to(self.device)
            emb = tnf.normalize(self.lang.encode_text(tokens).float(), dim=-1)
        return emb.cpu().numpy().astype(np.float32)
