"""What the reward model asks of an embedder (:class:`~rmtl.vlm.reward_model.VLMRewardModel`).

Every embedder declares one of these: frames in (:class:`ImageEmbedder`: open_clip models, a
distilled student, the timing stand-in, the shared Ray scorer) or simulator states in
(:class:`StateEmbedder`: the PRIVILEGED surrogate). Both embed the prompts into the same space,
so the projection scorer is one piece of code for all of them.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import torch


@runtime_checkable
class Embedder(Protocol):
    """Prompts -> unit-norm text embeddings ``(len(prompts), D)`` on ``device``."""

    device: torch.device | str

    @property
    def input_size(self) -> int:
        """The square image size the model takes (what frames are rendered at)."""
        ...

    def embed_text(self, prompts: list[str]) -> torch.Tensor: ...


@runtime_checkable
class ImageEmbedder(Embedder, Protocol):
    """Rendered frames ``(N, H, W, 3)`` uint8 -> unit-norm image embeddings ``(N, D)``."""

    def embed_images(self, frames: np.ndarray | torch.Tensor) -> torch.Tensor: ...


@runtime_checkable
class StateEmbedder(Embedder, Protocol):
    """A step's simulator states -> image embeddings ``(n_envs * len(views), D)``, per view."""

    def embed_states(self, batch, views: list[str]) -> torch.Tensor: ...
