"""A simulated accelerator (``vlm.model: simulated``): VLM latency without a VLM, for timing.

Overlapped scoring is a claim about wall time on a GPU: the envs render while the VLM scores.
On a CPU-only machine a real VLM's forward pass takes the same cores the renderers need, so the
overlap cannot be seen there. This embedder has the *shape* of a GPU VLM instead: each batch of
``n`` images takes ``latency_s * n / images`` seconds, spent in :func:`time.sleep` (no GIL, no
core -- as the learner's thread waits on a GPU kernel), and returns deterministic l2-normalised
embeddings computed cheaply from a subsample of the frames' pixels (so different frames score
differently and runs are reproducible). The rewards it gives mean nothing; it is a tool for
``bench/pipeline.py`` and the overlap tests, never a result.
"""

from __future__ import annotations

import hashlib
import time

import numpy as np
import torch
import torch.nn.functional as F

from rmtl.vlm.protocols import ImageEmbedder


class SimulatedEmbedder(ImageEmbedder):
    """The embedder interface of :class:`~rmtl.vlm.embedder.OpenClipEmbedder`, simulated.

    Args:
        latency_s: Seconds per ``images`` images.
        images: The batch size ``latency_s`` is for (other sizes scale linearly).
        image_size: Input size (``render.resolution: model`` renders at it).
        dim: Embedding size.
        seed: Draws the fixed projections (the same seed: the same embeddings).
    """

    device = torch.device("cpu")
    random_weights = True  # its scores mean nothing
    simulated = True

    def __init__(
        self,
        latency_s: float = 0.5,
        images: int = 96,
        image_size: int = 448,
        dim: int = 64,
        seed: int = 0,
    ):
        self.latency_s = float(latency_s)
        self.images = int(images)
        self.image_size = int(image_size)
        self.dim = int(dim)
        self.seed = int(seed)
        self.grid = 8  # pixels sampled on an 8 x 8 grid per channel
        rng = np.random.default_rng([self.seed, 0x51A])
        self._proj = rng.standard_normal((self.grid * self.grid * 3, self.dim)).astype(np.float32)
        self.seconds_slept = 0.0
        self.images_seen = 0

    @property
    def input_size(self) -> int:
        return self.image_size

    def latency(self, n: int) -> float:
        """Simulated seconds for a batch of ``n`` images."""
        return self.latency_s * n / self.images

    def embed_text(self, prompts: list[str]) -> torch.Tensor:
        out = []
        for p in prompts:
            h = hashlib.sha256(f"{self.seed}:{p}".encode()).digest()
            rng = np.random.default_rng(np.frombuffer(h[:16], dtype=np.uint32))
            out.append(rng.standard_normal(self.dim))
        return F.normalize(torch.as_tensor(np.stack(out), dtype=torch.float32), dim=-1)

    def embed_images(self, frames) -> torch.Tensor:
        """uint8 ``(N, H, W, 3)`` -> ``(N, D)``: sleeps the batch's latency, then projects an
        8 x 8 pixel subsample of each frame."""
        x = frames.cpu().numpy() if isinstance(frames, torch.Tensor) else np.asarray(frames)
        n, h, w = x.shape[:3]
        t = self.latency(n)
        if t > 0:
            time.sleep(t)
        self.seconds_slept += t
        self.images_seen += n
        rows = np.linspace(0, h - 1, self.grid).astype(int)
        cols = np.linspace(0, w - 1, self.grid).astype(int)
        sub = x[:, rows][:, :, cols].reshape(n, -1).astype(np.float32) / 255.0
        return F.normalize(torch.from_numpy(sub @ self._proj), dim=-1)
