"""NaRadioEncoder without network or weights: clear errors, and the real code path on a
fake RADIO returned by a monkeypatched ``torch.hub.load``."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

torch = pytest.importorskip("torch")
nn = torch.nn

from dfm2.perception import EncoderUnavailableError, make_encoder  # noqa: E402
from dfm2.perception.naradio import NaRadioEncoder, neighbourhood_attention  # noqa: E402

C, D, PREFIX, PATCH = 16, 12, 2, 16


class FakeAttention(nn.Module):
    """timm-style attention: qkv, proj, num_heads."""

    def __init__(self) -> None:
        super().__init__()
        self.num_heads = 2
        self.qkv = nn.Linear(C, 3 * C)
        self.proj = nn.Linear(C, C)

    def forward(self, x):
        B, N, _ = x.shape
        q, k, v = self.qkv(x).reshape(B, N, 3, 2, C // 2).permute(2, 0, 3, 1, 4)
        a = (q @ k.transpose(-2, -1) / math.sqrt(C // 2)).softmax(-1)
        return self.proj((a @ v).transpose(1, 2).reshape(B, N, C))


class FakeAdaptor(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.head_mlp = nn.Linear(C, D)
        self.emb = nn.Embedding(128, D)

    def tokenizer(self, texts):
        return torch.tensor([[ord(c) % 128 for c in t[:8].ljust(8)] for t in texts])

    def encode_text(self, tokens):
        return self.emb(tokens).mean(dim=1)


class FakeRadio(nn.Module):
    patch_size = PATCH
    num_summary_tokens = PREFIX

    def __init__(self) -> None:
        super().__init__()
        self.embed = nn.Linear(3, C)
        self.model = SimpleNamespace(blocks=[SimpleNamespace(attn=FakeAttention())])
        self.attn = self.model.blocks[-1].attn  # registered, so .to() moves it
        self.adaptors = nn.ModuleDict({"siglip": FakeAdaptor()})

    def get_nearest_supported_resolution(self, H, W):
        return (math.ceil(H / PATCH) * PATCH, math.ceil(W / PATCH) * PATCH)

    def forward(self, x):
        patches = nn.functional.avg_pool2d(x, PATCH).flatten(2).transpose(1, 2)  # (B, N, 3)
        tokens = torch.cat([torch.zeros(x.shape[0], PREFIX, C), self.embed(patches)], dim=1)
        tokens = tokens + self.model.blocks[-1].attn(tokens)
        return SimpleNamespace(summary=tokens[:, :PREFIX].flatten(1), features=tokens[:, PREFIX:])


@pytest.fixture
def hub_calls(monkeypatch):
    calls: list[tuple[tuple, dict]] = []

    def fake_load(*args, **kwargs):
        calls.append((args, kwargs))
        torch.manual_seed(0)
        return FakeRadio()

    monkeypatch.setattr(torch.hub, "load", fake_load)
    return calls


def test_hub_failure_raises_encoder_unavailable_naming_the_fixes(monkeypatch) -> None:
    def offline(*args, **kwargs):
        raise OSError("network unreachable")

    monkeypatch.setattr(torch.hub, "load", offline)
    with pytest.raises(EncoderUnavailableError) as err:
        NaRadioEncoder()
    msg = str(err.value)
    for needed in ("radio_v2.5-b", "network unreachable", "checkpoint_path", "repo_dir", "timm"):
        assert needed in msg
    assert isinstance(err.value, RuntimeError)
    with pytest.raises(EncoderUnavailableError):
        make_encoder("naradio")


def test_missing_local_files_fail_before_the_hub(tmp_path, hub_calls) -> None:
    with pytest.raises(EncoderUnavailableError, match="checkpoint_path"):
        NaRadioEncoder(checkpoint_path=tmp_path / "missing.pth.tar")
    with pytest.raises(EncoderUnavailableError, match="repo_dir"):
        NaRadioEncoder(repo_dir=tmp_path)
    assert hub_calls == []


def test_hub_arguments(tmp_path, hub_calls) -> None:
    NaRadioEncoder()
    args, kwargs = hub_calls[-1]
    assert args == ("NVlabs/RADIO", "radio_model")
    assert kwargs["version"] == "radio_v2.5-b" and kwargs["adaptor_names"] == ["siglip"]
    assert kwargs["skip_validation"] is True and kwargs["progress"] is False
    (tmp_path / "hubconf.py").write_text("")
    ckpt = tmp_path / "radio.pth.tar"
    ckpt.write_bytes(b"")
    NaRadioEncoder(repo_dir=tmp_path, checkpoint_path=ckpt)
    args, kwargs = hub_calls[-1]
    assert args == (str(tmp_path), "radio_model") and kwargs["source"] == "local"
    assert kwargs["version"] == str(ckpt)


def test_missing_adaptor_is_reported(hub_calls) -> None:
    with pytest.raises(EncoderUnavailableError, match="adaptor"):
        NaRadioEncoder(adaptor="clip")


@pytest.mark.parametrize("neighbourhood", [True, False])
def test_dense_features_on_a_fake_radio(hub_calls, neighbourhood: bool) -> None:
    enc = NaRadioEncoder(neighbourhood=neighbourhood)
    rgb = np.random.default_rng(0).integers(0, 256, (40, 70, 3), dtype=np.uint8)
    feats = enc.encode_image(rgb)
    assert feats.features.shape == (3, 5, D) and feats.features.dtype == np.float32
    assert feats.image_shape == (40, 70) and feats.stride_px == 13
    np.testing.assert_allclose(np.linalg.norm(feats.features, axis=-1), 1.0, atol=1e-5)
    text = enc.encode_text(["desk fan", "box"])
    assert text.shape == (2, D) == (2, enc.embedding_dim)
    np.testing.assert_allclose(np.linalg.norm(text, axis=1), 1.0, atol=1e-5)
    assert enc.encoder_id == "naradio/radio_v2.5-b/siglip" and enc.patch_stride_px == PATCH


@torch.no_grad()
def test_neighbourhood_attention_matches_a_loop() -> None:
    torch.manual_seed(1)
    attn, (h, w), std = FakeAttention(), (2, 3), 1.5
    x = torch.randn(1, PREFIX + h * w, C)
    got = neighbourhood_attention(attn, x, (h, w), std, PREFIX)
    qkv = attn.qkv(x)[0].reshape(-1, 3, 2, C // 2)
    k, v = qkv[:, 1], qkv[:, 2]  # (N, heads, d)
    pos = [None] * PREFIX + [(r, c) for r in range(h) for c in range(w)]
    heads = []
    for head in range(2):
        rows = []
        for i in range(x.shape[1]):
            logits = []
            for j in range(x.shape[1]):
                g = 0.0
                if pos[i] is not None and pos[j] is not None:
                    d2 = (pos[i][0] - pos[j][0]) ** 2 + (pos[i][1] - pos[j][1]) ** 2
                    g = math.exp(-d2 / (2 * std**2))
                logits.append(float(k[i, head] @ k[j, head]) / math.sqrt(C // 2) + g)
            weights = torch.tensor(logits).softmax(0)
            rows.append((weights[:, None] * v[:, head]).sum(0))
        heads.append(torch.stack(rows))
    expected = attn.proj(torch.cat(heads, dim=-1))[None]
    torch.testing.assert_close(got, expected, atol=1e-5, rtol=1e-5)
