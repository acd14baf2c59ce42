"""Embedder + scorer: frames of all envs x views -> per-view micro-task scores, batched."""

from __future__ import annotations

import numpy as np
import torch

from rmtl.vlm.scorer import ProjectionScorer


class VLMRewardModel:
    """Scores ``(n, V, H, W, 3)`` frames against each env's active prompt.

    Prompts are embedded once, at construction. All ``n * V`` images of a step go through the
    model in chunks of ``batch_size`` (paper: 64).

    Args:
        embedder: An :class:`rmtl.vlm.embedder.OpenClipEmbedder` (or anything with
            ``embed_text``/``embed_images``/``device``).
        targets: One prompt per micro-task (or one global prompt).
        baseline: The baseline prompt.
        alpha: Projection mix.
        batch_size: Images per forward pass.
        negative_prompt: Optional distractor prompt.
        negative_weight: Its weight.
    """

    def __init__(
        self,
        embedder,
        targets: list[str],
        baseline: str,
        alpha: float,
        batch_size: int = 64,
        negative_prompt: str | None = None,
        negative_weight: float = 0.0,
    ):
        self.embedder = embedder
        self.batch_size = int(batch_size)
        texts = [*targets, baseline] + ([negative_prompt] if negative_prompt else [])
        emb = embedder.embed_text(texts)
        k = len(targets)
        self.prompts = list(targets)
        self.scorer = ProjectionScorer(
            emb[:k],
            emb[k],
            alpha,
            negative=emb[k + 1] if negative_prompt else None,
            negative_weight=negative_weight,
        ).to(embedder.device)

    def embed(self, frames: np.ndarray) -> torch.Tensor:
        """``(N, H, W, 3)`` uint8 -> ``(N, D)`` normalised embeddings, in chunks."""
        out = [
            self.embedder.embed_images(frames[i : i + self.batch_size])
            for i in range(0, len(frames), self.batch_size)
        ]
        return torch.cat(out) if out else torch.empty(0)

    def score(self, frames: np.ndarray, phases: np.ndarray) -> np.ndarray:
        """Per-view rewards ``(n, V)`` for frames ``(n, V, H, W, 3)`` and phases ``(n,)``."""
        n, V = frames.shape[:2]
        flat = frames.reshape(n * V, *frames.shape[2:])
        x = self.embed(flat)
        idx = torch.as_tensor(np.repeat(np.asarray(phases), V), device=x.device)
        return self.scorer(x, idx).reshape(n, V).cpu().numpy().astype(np.float64)
