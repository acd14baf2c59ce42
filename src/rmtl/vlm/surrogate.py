"""PRIVILEGED surrogate VLM: CLIP-shaped embeddings computed from simulator state.

No pretrained weights can be had offline, so reward quality and learnability with a real VLM
cannot be measured on such machines. The surrogate stands in for the *embedder* only: its unit
text and image embeddings go through the real :class:`~rmtl.vlm.scorer.ProjectionScorer`, the
multi-view mean and the shaping, exactly as a real model's would.

Text: the baseline, each micro-task's target prompt and the single global prompt get unit
embeddings with fixed pairwise cosines (``prompt_baseline_cos`` to the baseline,
``prompt_prompt_cos`` between targets; the global prompt is the grasp target's near twin). Any
other prompt (a negative prompt) is a seeded unit vector at cosine 0.5 to the baseline.

Images: for a state, view ``v`` and prompt ``j`` the image-text cosine is

    c_j = image_text_cos + signal * (p_j + crosstalk * mean_{i != j} p_i) + bias_{v,j} + noise

where ``p_i`` is micro-task ``i``'s privileged progress in [0, 1] (the task's, from simulator
state, as the oracle reads it), ``bias_{v,j} ~ N(0, bias^2)`` is fixed per view name and prompt, and ``noise ~ N(0,
noise^2)`` is drawn per frame. The baseline's cosine is ``image_text_cos + bias + noise``. The
image embedding is the unit vector with exactly those cosines to every text embedding (its
component in their span), completed by a random direction orthogonal to them.

Noise is a deterministic function of (seed, view, state): the same frame always embeds the same
way, as with a real frozen model, so runs, resumes and reports are reproducible without any RNG
state. Everything it measures is labelled privileged.
"""

from __future__ import annotations

import hashlib
import zlib

import numpy as np
import torch

from rmtl.config.schema import ScorerConfig, SurrogateConfig
from rmtl.vlm.protocols import StateEmbedder

PRIVILEGED_LABEL = "surrogate VLM (PRIVILEGED: embeddings from simulator state)"
_OTHER_TO_BASELINE_COS = 0.5


def _seed_words(*parts) -> list[int]:
    out = []
    for p in parts:
        if isinstance(p, str):
            out.append(zlib.crc32(p.encode()))
        else:
            out.append(int(p) & 0xFFFFFFFF)
    return out


class SurrogateVLM(StateEmbedder):
    """Embedder-compatible stand-in (``embed_text``, ``embed_states``, ``device``, ``input_size``).

    Args:
        cfg: Knobs.
        scorer: The scorer config, to know which prompt plays which role.
        seed: Seed (``cfg.seed`` wins if set).
        task: The task spec (K and the privileged progress come from it).
    """

    privileged = True
    random_weights = False
    needs_frames = False
    device = torch.device("cpu")
    model_name = "surrogate"

    def __init__(self, cfg: SurrogateConfig, scorer: ScorerConfig, seed: int, task):
        if task is None:
            raise TypeError("SurrogateVLM needs its task spec (K and the privileged progress)")
        self.cfg = cfg
        self.task = task
        self.seed = int(cfg.seed if cfg.seed is not None else seed)
        self.n_phases = self.task.n_phases
        self.pretrained = None
        self.roles = {scorer.baseline_prompt: "baseline"}
        for k, p in enumerate(scorer.prompts):
            self.roles.setdefault(p, f"target{k}")
        self.roles.setdefault(scorer.single_prompt, "single")
        # Role order of the text basis: baseline, targets, single.
        self.role_names = ["baseline", *(f"target{k}" for k in range(self.n_phases)), "single"]
        self._build_text()
        self._bias_cache: dict[str, np.ndarray] = {}

    # -- text -------------------------------------------------------------------------------
    def _gram(self) -> np.ndarray:
        return self.cfg.text_gram(self.n_phases)

    def _build_text(self) -> None:
        D = self.cfg.dim
        G = self._gram()
        R = len(G)
        problem = self.cfg.geometry_problem(self.n_phases)
        if problem:  # the config rejects these at load; a hand-built SurrogateConfig may not
            raise ValueError(problem)
        L = np.linalg.cholesky(G)
        rng = np.random.default_rng(_seed_words(self.seed, "surrogate-text"))
        Q, _ = np.linalg.qr(rng.standard_normal((D, D)))
        self._text = L @ Q[:, :R].T  # (R, D) unit rows with Gram matrix G
        self._gram_inv = np.linalg.inv(G)
        self._span = Q[:, :R]  # orthonormal basis of the text span
        self._free = Q[:, R:]  # its orthogonal complement

    def _other_text(self, prompt: str) -> np.ndarray:
        rng = np.random.default_rng(_seed_words(self.seed, "surrogate-other", prompt))
        w = rng.standard_normal(self._free.shape[1])
        w = self._free @ (w / np.linalg.norm(w))
        b = self._text[0]
        c = _OTHER_TO_BASELINE_COS
        return c * b + np.sqrt(1 - c * c) * w

    def role_embedding(self, role: str) -> np.ndarray:
        return self._text[self.role_names.index(role)]

    @torch.no_grad()
    def embed_text(self, prompts: list[str]) -> torch.Tensor:
        """``(P, D)`` unit text embeddings by role (unknown prompts: seeded, cosine 0.5 to b)."""
        rows = []
        for p in prompts:
            role = self.roles.get(p)
            rows.append(self.role_embedding(role) if role else self._other_text(p))
        return torch.tensor(np.array(rows), dtype=torch.float32)

    # -- images -----------------------------------------------------------------------------
    def view_bias(self, view: str) -> np.ndarray:
        """``(R,)`` fixed cosine offsets of one view, per text role."""
        if view not in self._bias_cache:
            rng = np.random.default_rng(_seed_words(self.seed, "surrogate-bias", view))
            self._bias_cache[view] = rng.normal(0.0, self.cfg.bias, len(self.role_names))
        return self._bias_cache[view]

    def target_cosines(self, progress: np.ndarray) -> np.ndarray:
        """``(n, R)`` noise-free, bias-free image-text cosines for per-micro-task progress ``(n, K)``."""
        c = self.cfg
        p = np.asarray(progress, dtype=np.float64)
        n, K = p.shape
        others = (p.sum(1, keepdims=True) - p) / max(K - 1, 1)
        resp = p + c.crosstalk * others  # (n, K)
        single = resp[:, K - 1 : K]  # the global prompt responds like the grasp target
        base = np.zeros((n, 1))
        return c.image_text_cos + c.signal * np.concatenate([base, resp, single], axis=1)

    def _noise_rng(self, state: np.ndarray) -> np.random.Generator:
        digest = hashlib.blake2b(np.ascontiguousarray(state).tobytes(), digest_size=16).digest()
        words = np.frombuffer(digest, dtype=np.uint32).tolist()
        return np.random.default_rng([self.seed, 0x5EED, *words])

    def embed_progress(
        self, progress: np.ndarray, states: np.ndarray, views: list[str]
    ) -> np.ndarray:
        """``(n, V, D)`` unit image embeddings from per-micro-task progress ``(n, K)``.

        ``states`` ``(n, S)`` only key the per-frame noise (deterministic per state and view).
        """
        cos = self.target_cosines(progress)  # (n, R)
        n, R = cos.shape
        V, D = len(views), self.cfg.dim
        bias = np.stack([self.view_bias(v) for v in views])  # (V, R)
        out = np.empty((n, V, D))
        F = self._free.shape[1]
        for i in range(n):
            rng = self._noise_rng(states[i])
            c = cos[i][None, :] + bias + rng.normal(0.0, self.cfg.noise, (V, R))  # (V, R)
            coef = c @ self._gram_inv  # x_par = coef @ text, so text @ x_par = c
            par = coef @ self._text  # (V, D)
            sq = np.einsum("vr,vr->v", coef, c)  # ||x_par||^2 = c G^-1 c
            free = rng.standard_normal((V, F))
            free /= np.linalg.norm(free, axis=1, keepdims=True)
            rest = np.sqrt(np.clip(1.0 - sq, 0.0, None))[:, None]
            x = par + rest * (free @ self._free.T)
            out[i] = x / np.linalg.norm(x, axis=1, keepdims=True)
        return out

    @torch.no_grad()
    def embed_states(self, batch, views: list[str]) -> torch.Tensor:
        """``(n, V, D)`` float32 embeddings of a :class:`~rmtl.rewards.terms.StepBatch`."""
        from rmtl.rewards.terms import oracle_progress

        _, progress = oracle_progress(batch, self.task)
        x = self.embed_progress(progress, np.asarray(batch.states), views)
        return torch.tensor(x, dtype=torch.float32)

    @property
    def input_size(self) -> int:
        return 224  # render size when the surrogate is asked to render (timing only)
