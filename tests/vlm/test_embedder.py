import time

import numpy as np
import open_clip
import pytest
import torch
from PIL import Image

from rmtl.errors import WeightsError
from rmtl.vlm import embedder as emb_mod
from rmtl.vlm.embedder import OpenClipEmbedder, Preprocess, preprocess_frames

PE = Preprocess(64, (0.5, 0.5, 0.5), (0.5, 0.5, 0.5), "bilinear", "squash")
CLIP = Preprocess(
    64,
    (0.48145466, 0.4578275, 0.40821073),
    (0.26862954, 0.26130258, 0.27577711),
    "bicubic",
    "shortest",
)
LONGEST = Preprocess(64, (0.5, 0.5, 0.5), (0.5, 0.5, 0.5), "bicubic", "longest")


def pil_transform(pp):
    return open_clip.image_transform(
        pp.size,
        is_train=False,
        mean=pp.mean,
        std=pp.std,
        resize_mode=pp.resize_mode,
        interpolation=pp.interpolation,
    )


def smooth_image(h, w, seed):
    # rendered scenes are mostly smooth with some edges: mix gradients, blocks and noise
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    img = np.stack([x / w * 255, y / h * 255, (x + y) % 64 * 4], axis=-1)
    img[h // 3 : h // 2, w // 4 : w // 2] = rng.integers(0, 255, 3)
    img = img + rng.normal(0, 8, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("pp", [PE, CLIP, LONGEST], ids=["pe-core", "clip", "longest"])
@pytest.mark.parametrize("shape", [(64, 64), (96, 96), (120, 90), (200, 300)])
def test_torch_preprocess_matches_open_clip_pil(pp, shape):
    frames = np.stack([smooth_image(*shape, s) for s in range(2)])
    ours = preprocess_frames(torch.from_numpy(frames), pp).numpy()
    ref = np.stack([pil_transform(pp)(Image.fromarray(f)).numpy() for f in frames])
    assert ours.shape == ref.shape
    # 1e-2 per pixel in [0, 1] pixel units (one uint8 level is 0.0039): compare de-normalised
    std = np.array(pp.std).reshape(1, 3, 1, 1)
    assert (np.abs(ours - ref) * std).max() < 1e-2
    assert (np.abs(ours - ref) * std).mean() < 1e-3


def test_preprocess_rejects_wrong_input():
    with pytest.raises(ValueError):
        preprocess_frames(torch.zeros(2, 8, 8, 3), PE)  # float, not uint8


@pytest.fixture(scope="module")
def tiny():
    return OpenClipEmbedder("PE-Core-T-16-384", None, "cpu", "fp32", image_size=64)


def test_random_weight_pe_core_uses_pe_core_preprocessing(tiny):
    pp = tiny.preprocess
    assert (pp.size, pp.mean, pp.std, pp.interpolation, pp.resize_mode) == (
        64,
        (0.5, 0.5, 0.5),
        (0.5, 0.5, 0.5),
        "bilinear",
        "squash",
    )
    assert not any(p.requires_grad for p in tiny.model.parameters())
    assert not tiny.model.training


def test_embeddings_are_normalised_and_deterministic(tiny):
    frames = np.stack([smooth_image(64, 64, s) for s in range(3)])
    a, b = tiny.embed_images(frames), tiny.embed_images(frames)
    torch.testing.assert_close(a, b)
    torch.testing.assert_close(a.norm(dim=-1), torch.ones(3))
    t = tiny.embed_text(["a red cube", "a robot"])
    torch.testing.assert_close(t.norm(dim=-1), torch.ones(2))


def test_local_weight_file_and_folder_load(tmp_path):
    full = OpenClipEmbedder("PE-Core-T-16-384", None, "cpu", "fp32")  # a full-size checkpoint
    path = tmp_path / "weights.bin"
    torch.save(full.model.state_dict(), path)
    folder = tmp_path / "model"
    folder.mkdir()
    torch.save(full.model.state_dict(), folder / "open_clip_pytorch_model.bin")
    frames = np.stack([smooth_image(384, 384, 9)])
    want = full.embed_images(frames)
    for source in (str(path), str(folder)):
        other = OpenClipEmbedder("PE-Core-T-16-384", source, "cpu", "fp32")
        torch.testing.assert_close(other.embed_images(frames), want)
        assert other.preprocess == full.preprocess
    # the same weights at a smaller input size (positional embeddings resized on load)
    small = OpenClipEmbedder("PE-Core-T-16-384", str(path), "cpu", "fp32", image_size=64)
    assert small.input_size == 64
    torch.testing.assert_close(small.embed_text(["a cube"]), full.embed_text(["a cube"]))


def test_missing_weights_offline_is_one_line_and_fast(monkeypatch, tmp_path):
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path))
    monkeypatch.setattr(emb_mod, "_cached_hub_file", lambda repo: None)
    monkeypatch.setattr(emb_mod, "_hub_reachable", lambda timeout=3.0: False)
    t0 = time.perf_counter()
    with pytest.raises(WeightsError) as e:
        OpenClipEmbedder("PE-Core-T-16-384", "meta", "cpu")
    assert time.perf_counter() - t0 < 10
    msg = str(e.value)
    assert "\n" not in msg and "vlm.pretrained" in msg and "PE-Core-T-16-384" in msg
    with pytest.raises(WeightsError, match="unreachable"):
        OpenClipEmbedder("hf-hub:timm/PE-Core-T-16-384", None, "cpu")


def test_hub_probe_answers_quickly():
    t0 = time.perf_counter()
    emb_mod._hub_reachable(timeout=2.0)
    assert time.perf_counter() - t0 < 8


def test_bad_names_and_paths():
    with pytest.raises(WeightsError, match="unknown open_clip model"):
        OpenClipEmbedder("No-Such-Model", None, "cpu")
    with pytest.raises(WeightsError, match="neither a file"):
        OpenClipEmbedder("PE-Core-T-16-384", "/no/such/file.bin", "cpu", image_size=64)


def test_device_and_precision_resolution():
    assert emb_mod.resolve_device("cpu").type == "cpu"
    assert emb_mod.resolve_dtype("auto", torch.device("cpu")) is None
    assert emb_mod.resolve_dtype("bf16", torch.device("cpu")) == torch.bfloat16
    if not torch.cuda.is_available():
        with pytest.raises(WeightsError):
            emb_mod.resolve_device("cuda")
