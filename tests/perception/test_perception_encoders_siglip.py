"""SiglipDenseEncoder on a tiny random SigLIP (no download)."""

from __future__ import annotations

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import pytest

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")

from dfm2.perception import EncoderUnavailableError, make_encoder  # noqa: E402
from dfm2.perception.siglip import SiglipDenseEncoder  # noqa: E402

TEXT_LEN = 16


def _tiny_model():
    cfg = transformers.SiglipConfig(
        text_config=dict(
            hidden_size=32,
            intermediate_size=37,
            num_hidden_layers=2,
            num_attention_heads=4,
            vocab_size=99,
            max_position_embeddings=TEXT_LEN,
            bos_token_id=0,
            eos_token_id=1,
            pad_token_id=1,
        ),
        vision_config=dict(
            hidden_size=32,
            intermediate_size=37,
            num_hidden_layers=2,
            num_attention_heads=4,
            image_size=32,
            patch_size=8,
        ),
    )
    torch.manual_seed(0)
    return transformers.SiglipModel(cfg).eval()


def char_tokenizer(texts: list[str]) -> np.ndarray:
    """Characters hashed into the vocabulary, padded with id 1 to TEXT_LEN."""
    ids = np.ones((len(texts), TEXT_LEN), np.int64)
    for row, text in enumerate(texts):
        codes = [2 + ord(c) % 97 for c in text][:TEXT_LEN]
        ids[row, : len(codes)] = codes
    return ids


@pytest.fixture(scope="module")
def encoder() -> SiglipDenseEncoder:
    return SiglipDenseEncoder(_tiny_model(), char_tokenizer, model_name="tiny-siglip")


def _image(H: int, W: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)


@pytest.mark.parametrize("shape", [(32, 32), (30, 40), (64, 48)])
def test_dense_features_shape_norm_and_dim(encoder: SiglipDenseEncoder, shape) -> None:
    feats = encoder.encode_image(_image(*shape))
    assert feats.features.shape == (4, 4, 32) and feats.features.dtype == np.float32
    assert feats.image_shape == shape and feats.stride_px == round(shape[0] / 4)
    np.testing.assert_allclose(np.linalg.norm(feats.features, axis=-1), 1.0, atol=1e-5)
    text = encoder.encode_text(["desk fan", "box"])
    assert text.shape == (2, encoder.embedding_dim) == (2, feats.features.shape[-1])
    assert text.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(text, axis=1), 1.0, atol=1e-5)


def test_identity_and_determinism(encoder: SiglipDenseEncoder) -> None:
    assert "tiny-siglip" in encoder.encoder_id and encoder.encoder_id.startswith("siglip/")
    assert encoder.patch_stride_px == 8
    a = encoder.encode_image(_image(32, 32)).features
    np.testing.assert_array_equal(a, encoder.encode_image(_image(32, 32)).features)
    assert not np.allclose(a, encoder.encode_image(_image(32, 32, seed=1)).features)
    assert encoder.encode_text([]).shape == (0, 32)


def test_maskclip_tokens_equal_the_pooling_head_on_each_token(encoder) -> None:
    """The head pooling a one-token sequence gives exactly that token's dense feature."""
    x = torch.randn(1, 3, 32, 32, generator=torch.Generator().manual_seed(3))
    vision = encoder.model.vision_model
    with torch.no_grad():
        tokens = vision(pixel_values=x).last_hidden_state[0]  # (16, 32), post-layernorm
        pooled_each = vision.head(tokens[:, None, :])  # (16, 32)
    dense = encoder.dense_tokens(x)[0]
    torch.testing.assert_close(dense, pooled_each, atol=1e-5, rtol=1e-5)


def test_bad_inputs(encoder: SiglipDenseEncoder) -> None:
    with pytest.raises(ValueError, match="rgb"):
        encoder.encode_image(np.zeros((8, 8), np.uint8))
    with pytest.raises(ValueError, match="texts"):
        encoder.encode_text("fan")
    with pytest.raises(ValueError, match="model"):
        SiglipDenseEncoder(object(), char_tokenizer)
    with pytest.raises(ValueError, match="tokenizer"):
        make_encoder("siglip", model=encoder.model)


def test_registry_and_local_checkpoint(encoder: SiglipDenseEncoder, tmp_path) -> None:
    built = make_encoder("siglip", model=encoder.model, tokenizer=char_tokenizer, model_name="t")
    assert built.encoder_id == "siglip/t"
    encoder.model.save_pretrained(tmp_path / "tiny-siglip")
    loaded = SiglipDenseEncoder.from_pretrained(tmp_path / "tiny-siglip", tokenizer=char_tokenizer)
    assert "tiny-siglip" in loaded.encoder_id
    img = _image(32, 32)
    np.testing.assert_allclose(
        loaded.encode_image(img).features, encoder.encode_image(img).features, atol=1e-5
    )


def test_missing_checkpoint_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(EncoderUnavailableError, match="local directory"):
        SiglipDenseEncoder.from_pretrained(tmp_path / "no-such-model")
