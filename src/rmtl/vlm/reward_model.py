"""Embedder + scorer: frames of all envs x views -> per-view micro-task scores, batched."""

from __future__ import annotations

import numpy as np
import torch

from rmtl.vlm.protocols import ImageEmbedder, StateEmbedder
from rmtl.vlm.scorer import ProjectionScorer


class VLMRewardModel:
    """Scores ``(n, V, H, W, 3)`` frames against each env's active prompt.

    Prompts are embedded once, at construction. All ``n * V`` images of a step go through the
    model in chunks of ``batch_size`` (paper: 64).

    Args:
        embedder: An :class:`~rmtl.vlm.protocols.ImageEmbedder` (an open_clip model, a
            distilled student, ...) or a :class:`~rmtl.vlm.protocols.StateEmbedder` (the
            PRIVILEGED surrogate).
        targets: One prompt per micro-task (or one global prompt).
        baseline: The baseline prompt.
        alpha: Projection mix.
        batch_size: Images per forward pass.
        negative_prompt: Optional distractor prompt.
        negative_weight: Its weight.
        views: Camera names, in frame order (the surrogate's per-view biases are keyed by them).
    """

    def __init__(
        self,
        embedder: ImageEmbedder | StateEmbedder,
        targets: list[str],
        baseline: str,
        alpha: float,
        batch_size: int = 64,
        negative_prompt: str | None = None,
        negative_weight: float = 0.0,
        views: list[str] | None = None,
    ):
        self.embedder = embedder
        self.batch_size = int(batch_size)
        self.views = list(views) if views is not None else None
        # The privileged surrogate embeds simulator state, not frames.
        # The privileged surrogate embeds simulator state, not frames (a StateEmbedder; duck-typed,
        # so a user's embedder need not subclass the protocols)
        self.from_states = hasattr(embedder, "embed_states")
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

    def embed_views(self, frames: np.ndarray) -> torch.Tensor:
        """``(n, V, H, W, 3)`` uint8 frames -> ``(n, V, D)`` embeddings, all in one batched pass."""
        n, V = frames.shape[:2]
        x = self.embed(frames.reshape(n * V, *frames.shape[2:]))
        return x.reshape(n, V, -1)

    def embed_batch(self, batch) -> torch.Tensor:
        """``(n, V, D)`` embeddings of a :class:`~rmtl.rewards.terms.StepBatch` (frames, or the
        simulator state for the surrogate)."""
        if self.from_states:
            return self.embedder.embed_states(batch, self.views)
        if batch.frames is None:
            raise RuntimeError("the VLM reward needs frames: the env renders none (render.views)")
        return self.embed_views(batch.frames)

    def score_embeddings(self, x: torch.Tensor, phases: np.ndarray) -> np.ndarray:
        """Per-view rewards ``(n, V)`` for embeddings ``(n, V, D)`` and prompt indices ``(n,)``."""
        n, V = x.shape[:2]
        x = x.to(self.scorer.targets.device)
        idx = torch.as_tensor(np.repeat(np.asarray(phases), V), device=x.device)
        return self.scorer(x.reshape(n * V, -1), idx).reshape(n, V).cpu().numpy().astype(np.float64)

    def score(self, frames: np.ndarray, phases: np.ndarray) -> np.ndarray:
        """Per-view rewards ``(n, V)`` for frames ``(n, V, H, W, 3)`` and phases ``(n,)``."""
        return self.score_embeddings(self.embed_views(frames), phases)
