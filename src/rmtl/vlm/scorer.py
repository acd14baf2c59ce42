"""The VLM-RM projection scorer, one target prompt per micro-task (docs/method.md, "VLM scorer").

For micro-task i with target embedding ``e_i`` and baseline ``e_b`` (all l2-normalised):

    d_i = e_i - e_b
    P_a(d_i) = a * d_i d_i^T / ||d_i||^2 + (1 - a) * I
    r = 1 - 1/2 * || (x - e_i) P_a(d_i) ||^2

``P`` is symmetric, and with ``u = x - e_i`` and the unit axis ``h = d_i / ||d_i||``:
``u P = a (u.h) h + (1 - a) u``, so ``||u P||^2 = (1 - (1 - a)^2) (u.h)^2 + (1 - a)^2 ||u||^2``.
That closed form is O(D) per image instead of O(D^2); :func:`projection_reward_reference` is the
literal matrix transcription used by the tests. ``a = 0`` gives ``1 - ||x - e_i||^2 / 2 = x.e_i``
(cosine, for unit vectors); ``a = 1`` scores only the motion along the target-baseline axis.
"""

from __future__ import annotations

import numpy as np
import torch


def projection_reward_reference(
    x: np.ndarray, target: np.ndarray, baseline: np.ndarray, alpha: float
) -> np.ndarray:
    """The formula exactly as written, with an explicit D x D projection (tests only).

    Args:
        x: ``(N, D)`` normalised image embeddings.
        target: ``(D,)`` normalised target prompt embedding.
        baseline: ``(D,)`` normalised baseline prompt embedding.
        alpha: Projection mix.
    """
    d = target - baseline
    P = alpha * np.outer(d, d) / (d @ d) + (1 - alpha) * np.eye(len(d))
    y = (x - target) @ P
    return 1.0 - 0.5 * np.sum(y * y, axis=-1)


class ProjectionScorer(torch.nn.Module):
    """Scores image embeddings against the active micro-task's prompt.

    Only the prompt of each item's own micro-task is scored -- never a sum or mean over them.

    Args:
        targets: ``(K, D)`` normalised target embeddings (K = 1 for the single-prompt baseline).
        baseline: ``(D,)`` normalised baseline embedding.
        alpha: Projection mix in [0, 1].
        negative: Optional ``(D,)`` normalised distractor embedding.
        negative_weight: Its cosine similarity is subtracted with this weight.
    """

    def __init__(
        self,
        targets: torch.Tensor,
        baseline: torch.Tensor,
        alpha: float,
        negative: torch.Tensor | None = None,
        negative_weight: float = 0.0,
    ):
        super().__init__()
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {alpha}")
        targets = torch.as_tensor(targets, dtype=torch.float32)
        baseline = torch.as_tensor(baseline, dtype=torch.float32)
        if targets.ndim != 2 or baseline.shape != targets.shape[1:]:
            raise ValueError("targets must be (K, D) and baseline (D,)")
        d = targets - baseline
        norms = d.norm(dim=-1, keepdim=True)
        if (norms < 1e-8).any():
            raise ValueError("a target prompt embeds identically to the baseline prompt")
        self.alpha = float(alpha)
        self.register_buffer("targets", targets)
        self.register_buffer("baseline", baseline)
        self.register_buffer("axes", d / norms)
        self.negative_weight = float(negative_weight)
        if negative is not None:
            self.register_buffer("negative", torch.as_tensor(negative, dtype=torch.float32))
        else:
            self.negative = None

    @property
    def n_targets(self) -> int:
        return self.targets.shape[0]

    @torch.no_grad()
    def forward(self, x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        """Per-item reward.

        Args:
            x: ``(N, D)`` normalised image embeddings.
            index: ``(N,)`` micro-task index of each item (0 for the single-prompt baseline).

        Returns:
            ``(N,)`` float32 rewards.
        """
        x = x.float()
        index = index.to(device=x.device, dtype=torch.long)
        if index.numel() and (int(index.min()) < 0 or int(index.max()) >= self.n_targets):
            raise IndexError(f"micro-task index out of range [0, {self.n_targets})")
        u = x - self.targets[index]
        along = (u * self.axes[index]).sum(-1)
        keep = (1.0 - self.alpha) ** 2
        sq = (1.0 - keep) * along**2 + keep * (u * u).sum(-1)
        r = 1.0 - 0.5 * sq
        if self.negative is not None and self.negative_weight:
            r = r - self.negative_weight * (x @ self.negative)
        return r
