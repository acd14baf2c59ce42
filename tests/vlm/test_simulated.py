"""``vlm.model: simulated``: a GPU's latency without a model (for timing the pipeline)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import torch

from rmtl.config.load import load_config
from rmtl.run.build import make_embedder, render_resolution
from rmtl.vlm.simulated import SimulatedEmbedder


def test_latency_scales_with_the_batch_and_leaves_the_gil_free():
    emb = SimulatedEmbedder(latency_s=0.2, images=8, image_size=16, dim=8)
    frames = np.random.default_rng(0).integers(0, 255, (4, 16, 16, 3), dtype=np.uint8)
    counter = {"n": 0}
    stop = threading.Event()

    def spin():  # pure-Python work: it only runs while the embedder does not hold the GIL
        while not stop.is_set():
            counter["n"] += 1

    t = threading.Thread(target=spin)
    t.start()
    t0 = time.perf_counter()
    emb.embed_images(frames)
    wall = time.perf_counter() - t0
    stop.set()
    t.join()
    assert 0.09 <= wall < 0.5  # 0.2 s per 8 images -> 0.1 s for 4
    assert emb.seconds_slept == pytest.approx(0.1) and emb.images_seen == 4
    assert counter["n"] > 1000  # the other thread ran meanwhile


def test_embeddings_are_deterministic_unit_vectors_that_depend_on_the_frames():
    a, b = (SimulatedEmbedder(0.0, dim=16, seed=3) for _ in range(2))
    f = np.random.default_rng(1).integers(0, 255, (3, 40, 40, 3), dtype=np.uint8)
    ea, eb = a.embed_images(f), b.embed_images(torch.as_tensor(f))
    torch.testing.assert_close(ea, eb, rtol=0, atol=0)
    torch.testing.assert_close(ea.norm(dim=-1), torch.ones(3))
    assert not torch.allclose(ea[0], ea[1])
    torch.testing.assert_close(a.embed_text(["x", "y"]), b.embed_text(["x", "y"]), rtol=0, atol=0)
    assert not torch.equal(a.embed_text(["x"]), SimulatedEmbedder(seed=4).embed_text(["x"]))


def test_config_builds_it_and_renders_at_its_size():
    cfg = load_config(
        "smoke", ["vlm.model=simulated", "vlm.simulated.image_size=64", "vlm.simulated.dim=12"]
    )
    emb = make_embedder(cfg)
    assert isinstance(emb, SimulatedEmbedder) and emb.dim == 12
    assert render_resolution(cfg, emb) == 64
    from rmtl.errors import RmtlError

    with pytest.raises((RmtlError, ValueError), match="ray"):
        load_config("smoke", ["vlm.model=simulated", "vlm.backend=ray"])
