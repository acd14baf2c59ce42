"""A frozen micro-task reward model on its own: frames in, per-micro-task scores and progress out.

:class:`RewardModel` is the scoring half of rmtl's reward with nothing of its training loop: an
embedder (an open_clip model, a distilled student folder, or the PRIVILEGED state surrogate),
one target prompt per micro-task and a baseline prompt, the projection scorer
(:class:`~rmtl.vlm.scorer.ProjectionScorer`) and the mean over views. It is the very object
``rmtl train`` scores with (:class:`~rmtl.vlm.reward_model.VLMRewardModel`), so a frame scores
the same here as in a run.

Shapes follow LeRobot's reward models: a batch of ``B`` sequences of ``T`` frames, each frame one
or several views, ``(B, T, H, W, 3)`` or ``(B, T, V, H, W, 3)`` uint8, and ``micro_task`` one
index per frame ``(B, T)`` (or one int for all). :meth:`RewardModel.predict_progress` returns
``(B, T)`` in [0, 1]: the calibrated shaping's progress ``clip((r - lo_k) / (hi_k - lo_k), 0, 1)``
with ``lo_k, hi_k = mean_k -/+ z * sd_k`` of micro-task ``k``'s raw scores -- from
:meth:`RewardModel.calibrate` on reference frames when it was called, else from the call's own
frames (stated in :attr:`RewardModel.calibration_source`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from rmtl.errors import WeightsError

__all__ = ["RewardModel", "SURROGATE"]

SURROGATE = "surrogate"


class _ProgressTask:
    """What the surrogate needs of a task: K and the privileged progress ``(n, K)`` of states."""

    def __init__(self, progress: Callable[[np.ndarray], np.ndarray], n_phases: int):
        self._progress = progress
        self.n_phases = int(n_phases)

    def progress(self, batch) -> np.ndarray:
        p = np.asarray(self._progress(np.asarray(batch.states)), dtype=np.float64)
        if p.shape != (len(batch.states), self.n_phases):
            raise ValueError(
                f"the surrogate's progress function returned {p.shape}; expected "
                f"({len(batch.states)}, {self.n_phases}) in [0, 1]"
            )
        return np.clip(p, 0.0, 1.0)


def _as_sequences(frames) -> tuple[np.ndarray, tuple[int, int]]:
    """``(B, T, [V,] H, W, 3)`` uint8 -> ``(B*T, V, H, W, 3)`` and ``(B, T)``."""
    x = np.asarray(frames)
    if x.dtype != np.uint8:
        raise ValueError(f"frames must be uint8 RGB, got {x.dtype}")
    if x.ndim == 5:
        x = x[:, :, None]
    if x.ndim != 6 or x.shape[-1] != 3:
        raise ValueError(
            f"frames must be (B, T, H, W, 3) or (B, T, V, H, W, 3) uint8, got {tuple(x.shape)}"
        )
    B, T = x.shape[:2]
    return x.reshape(B * T, *x.shape[2:]), (B, T)


class RewardModel:
    """The micro-task reward's scoring: frames of one or several views -> raw score per frame.

    Build it with :meth:`from_pretrained`, or from any embedder (``embed_text``,
    ``embed_images``, ``device``).

    Args:
        embedder: The frozen image/text encoder.
        prompts: One target prompt per micro-task, in micro-task order (one prompt: the
            single-prompt reward).
        baseline: The no-progress prompt.
        alpha: Projection mix in [0, 1] (0.9 in the paper).
        batch_size: Images per forward pass.
        calib_z: Progress bounds at mean -/+ ``calib_z`` standard deviations.
    """

    def __init__(
        self,
        embedder,
        prompts: list[str],
        baseline: str,
        alpha: float = 0.9,
        batch_size: int = 64,
        calib_z: float = 3.0,
    ):
        from rmtl.vlm.reward_model import VLMRewardModel

        prompts = list(prompts)
        if not prompts:
            raise ValueError("a reward model needs at least one target prompt")
        self.embedder = embedder
        self.prompts = prompts
        self.baseline = baseline
        self.alpha = float(alpha)
        self.calib_z = float(calib_z)
        self._vlm = VLMRewardModel(embedder, prompts, baseline, alpha, batch_size=batch_size)
        self.privileged = bool(getattr(embedder, "privileged", False))
        self._calib: tuple[np.ndarray, np.ndarray] | None = None

    # -- loading ----------------------------------------------------------------------------
    @classmethod
    def from_pretrained(
        cls,
        name_or_dir: str | Path,
        *,
        prompts: list[str] | None = None,
        baseline: str | None = None,
        task: str | None = None,
        pretrained: str | None = "default",
        alpha: float = 0.9,
        device: str = "auto",
        precision: str = "auto",
        batch_size: int = 64,
        image_size: int | None = None,
        progress: Callable[[np.ndarray], np.ndarray] | None = None,
        surrogate: dict | None = None,
        seed: int = 0,
    ) -> RewardModel:
        """Load a reward model.

        Args:
            name_or_dir: One of

                * a distilled student folder (``rmtl distill``; its prompts are the default);
                * an open_clip architecture (``PE-Core-bigG-14-448``, ``ViT-B-32``, ...) or an
                  ``hf-hub:org/repo`` name; ``pretrained`` picks the weights;
                * ``"surrogate"``: the PRIVILEGED stand-in that embeds *state*, not pixels
                  (``progress`` maps states ``(n, S)`` to per-micro-task progress ``(n, K)``);
                  for tests and for measuring the machinery only.
            prompts: Target prompts, one per micro-task (default: the student's, or ``task``'s).
            baseline: The baseline prompt (default: the student's, or ``task``'s).
            task: An rmtl task name whose prompts are the defaults (``fetch_lift``, ...).
            pretrained: open_clip weights: ``"default"`` (the architecture's first pretrained
                tag, e.g. ``meta`` for PE-Core), a tag, a local file or folder, or None for
                random weights (tests only: the reward is then meaningless).
            alpha: Projection mix.
            device: ``auto``, ``cpu``, ``cuda``, ...
            precision: ``auto``, ``fp32``, ``bf16``, ``fp16``.
            batch_size: Images per forward pass.
            image_size: Override the model's input size (open_clip only).
            progress: The surrogate's privileged progress function.
            surrogate: Knobs of the surrogate (:class:`~rmtl.config.schema.SurrogateConfig`).
            seed: The surrogate's seed (and the random weights' seed).

        Raises:
            WeightsError: ``name_or_dir`` is not a model, or its weights cannot be had here (a
                one-line message saying how to provide them).
        """
        name = str(name_or_dir)
        if task is not None:
            from rmtl.tasks import get_task

            spec = get_task(task)
            prompts = prompts if prompts is not None else list(spec.prompts)
            baseline = baseline if baseline is not None else spec.baseline_prompt
        from rmtl.vlm.student_folder import is_student_dir, read_student_config

        if name == SURROGATE:
            embedder, prompts, baseline = _surrogate(prompts, baseline, progress, surrogate, seed)
        elif is_student_dir(name):
            meta = read_student_config(name)
            roles = dict(zip(meta.get("prompt_roles", []), meta["prompts"]))
            if prompts is None:
                targets = [r for r in roles if r.startswith("target")]
                prompts = [roles[r] for r in sorted(targets, key=lambda r: int(r[6:]))]
            baseline = baseline if baseline is not None else roles.get("baseline")
            from rmtl.vlm.student import StudentEmbedder

            embedder = StudentEmbedder(name, device=device, precision=precision)
        else:
            if Path(name).expanduser().is_dir():
                raise WeightsError(
                    f"{name} is a folder but not a distilled student (no config.json of format "
                    "rmtl-student/1); for open_clip weights give the architecture as the name "
                    "and the folder as pretrained="
                )
            embedder = _open_clip(name, pretrained, device, precision, image_size, seed)
        if not prompts or baseline is None:
            raise ValueError(
                "RewardModel.from_pretrained: give prompts= and baseline= (or task=, e.g. "
                "task='fetch_lift')"
            )
        return cls(embedder, prompts, baseline, alpha=alpha, batch_size=batch_size)

    # -- facts ------------------------------------------------------------------------------
    @property
    def n_micro_tasks(self) -> int:
        return len(self.prompts)

    @property
    def from_states(self) -> bool:
        """Whether it embeds simulator state (the PRIVILEGED surrogate) instead of frames."""
        return self._vlm.from_states

    @property
    def input_size(self) -> int:
        """The embedder's input size (render at it to skip resizing)."""
        return int(self.embedder.input_size)

    @property
    def label(self) -> str:
        e = self.embedder
        if self.from_states:
            return "surrogate VLM (PRIVILEGED: embeddings from simulator state)"
        if getattr(e, "distilled", False):
            return f"student {e.pretrained} ({e.label})"
        if getattr(e, "random_weights", False):
            return f"{e.model_name} with RANDOM WEIGHTS (no signal)"
        return f"{e.model_name} ({e.pretrained})"

    @property
    def calibration_source(self) -> str:
        return "reference frames (calibrate)" if self._calib is not None else "each call's frames"

    # -- scoring ----------------------------------------------------------------------------
    def _index(self, micro_task, n: int) -> np.ndarray:
        idx = np.broadcast_to(np.asarray(micro_task, dtype=np.int64).reshape(-1), (n,)).copy()
        if n and (idx.min() < 0 or idx.max() >= self.n_micro_tasks):
            raise IndexError(f"micro_task out of range [0, {self.n_micro_tasks})")
        return idx

    def score_views(self, frames=None, micro_task=0, states=None) -> np.ndarray:
        """Per-view raw scores ``(N, V)`` of ``N`` steps.

        Args:
            frames: ``(N, V, H, W, 3)`` or ``(N, H, W, 3)`` uint8 (None for the surrogate).
            micro_task: ``(N,)`` micro-task index per step, or one int.
            states: ``(N, S)`` states (the surrogate only: what it embeds).
        """
        from rmtl.rewards.terms import StepBatch

        if self.from_states:
            if states is None:
                raise ValueError("the surrogate embeds states: pass states=")
            st = np.asarray(states, dtype=np.float64)
            st = st.reshape(len(st), -1)
            idx = self._index(micro_task, len(st))
            views = ["view0"] if frames is None else [f"view{v}" for v in range(_n_views(frames))]
            self._vlm.views = views
            batch = StepBatch(st, idx, None)  # its progress reads states only (no step facts)
            return self._vlm.score_embeddings(self._vlm.embed_batch(batch), idx)
        if frames is None:
            raise ValueError("score_views needs frames")
        x = np.asarray(frames)
        if x.ndim == 4:
            x = x[:, None]
        if x.ndim != 5 or x.shape[-1] != 3 or x.dtype != np.uint8:
            raise ValueError(
                f"frames must be (N, V, H, W, 3) or (N, H, W, 3) uint8, got {tuple(x.shape)} "
                f"{x.dtype}"
            )
        return self._vlm.score(x, self._index(micro_task, len(x)))

    def score(self, frames=None, micro_task=0, states=None) -> np.ndarray:
        """Raw score ``(N,)`` per step: the mean over views of :meth:`score_views`."""
        return self.score_views(frames, micro_task, states).mean(axis=1)

    # -- progress ---------------------------------------------------------------------------
    def calibrate(self, frames=None, micro_task=0, states=None) -> RewardModel:
        """Fix the progress bounds from reference steps (e.g. a few recorded episodes): per
        micro-task mean and standard deviation of the raw scores. Returns ``self``."""
        n = len(states) if frames is None else len(frames)
        idx = self._index(micro_task, n)
        self._calib = self._stats(self.score(frames, idx, states), idx)
        return self

    def _stats(self, raw: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        K = self.n_micro_tasks
        mean, sd = np.full(K, np.nan), np.full(K, np.nan)
        for k in range(K):
            r = raw[idx == k]
            if len(r):
                mean[k], sd[k] = r.mean(), r.std()
        return mean, sd

    def progress_of(self, raw: np.ndarray, micro_task) -> np.ndarray:
        """Raw scores -> progress in [0, 1] under the calibration (see the module docstring);
        a micro-task with no spread, or never seen, has progress 0.5."""
        raw = np.asarray(raw, dtype=np.float64)
        idx = self._index(micro_task, raw.size).reshape(raw.shape)
        mean, sd = self._calib if self._calib is not None else self._stats(raw.ravel(), idx.ravel())
        half = self.calib_z * sd[idx]
        with np.errstate(invalid="ignore", divide="ignore"):
            p = (raw - (mean[idx] - half)) / (2.0 * half)
        return np.where(np.isfinite(p) & (half > 0), np.clip(p, 0.0, 1.0), 0.5)

    def predict_progress(self, frames=None, micro_task=0, states=None) -> np.ndarray:
        """Progress ``(B, T)`` in [0, 1] of ``B`` sequences of ``T`` frames.

        Args:
            frames: ``(B, T, H, W, 3)`` or ``(B, T, V, H, W, 3)`` uint8.
            micro_task: ``(B, T)`` micro-task per frame, or one int.
            states: ``(B, T, S)`` (the surrogate only).
        """
        if self.from_states and frames is None:
            st = np.asarray(states)
            B, T = st.shape[:2]
            flat_frames, flat_states = None, st.reshape(B * T, -1)
        else:
            flat_frames, (B, T) = _as_sequences(frames)
            flat_states = None if states is None else np.asarray(states).reshape(B * T, -1)
        idx = self._index(micro_task, B * T)
        raw = self.score(flat_frames, idx, flat_states)
        return self.progress_of(raw, idx).reshape(B, T).astype(np.float32)

    def compute_reward(self, frames=None, micro_task=0, states=None, success=None) -> np.ndarray:
        """Reward ``(B, T)`` for offline RL or relabelling: the banded level
        ``(k + progress) / K - 1`` in [-1, 0] (the ``banded`` shaping's level without its trend
        terms), plus 1 where ``success`` ``(B, T)`` is set."""
        p = self.predict_progress(frames, micro_task, states).astype(np.float64)
        B, T = p.shape
        idx = self._index(micro_task, B * T).reshape(B, T)
        r = (idx + p) / self.n_micro_tasks - 1.0
        if success is not None:
            r = r + np.asarray(success, dtype=np.float64).reshape(B, T)
        return r.astype(np.float32)


def _n_views(frames) -> int:
    x = np.asarray(frames)
    return 1 if x.ndim == 4 else int(x.shape[1])


def _open_clip(name, pretrained, device, precision, image_size, seed):
    import torch

    from rmtl.vlm.embedder import OpenClipEmbedder

    if pretrained == "default":
        pretrained = _default_tag(name)
    try:
        with torch.random.fork_rng(devices=[]):  # random weights: drawn from seed, RNG untouched
            torch.manual_seed(seed)
            return OpenClipEmbedder(
                name, pretrained, device=device, precision=precision, image_size=image_size
            )
    except WeightsError as exc:  # the loader speaks of config keys; this API has arguments
        msg = str(exc).replace("set vlm.pretrained=", "pass pretrained=")
        raise WeightsError(msg.replace("vlm.pretrained", "pretrained")) from None


def _default_tag(name: str) -> str | None:
    from rmtl.vlm.embedder import HF_HUB_PREFIX

    if name.startswith(HF_HUB_PREFIX):
        return None  # the hub repo holds its weights
    import open_clip
    from open_clip.pretrained import list_pretrained_tags_by_model

    if name not in open_clip.list_models():
        raise WeightsError(
            f"{name!r} is not a model: not a distilled student folder, not an open_clip "
            "architecture (open_clip.list_models()), not hf-hub:org/repo, not 'surrogate'"
        )
    tags = list_pretrained_tags_by_model(name)
    if not tags:
        raise WeightsError(f"open_clip has no pretrained weights for {name}; give pretrained=")
    return tags[0]


def _surrogate(prompts, baseline, progress, knobs, seed):
    from rmtl.config.schema import ScorerConfig, SurrogateConfig
    from rmtl.vlm.surrogate import SurrogateVLM

    if progress is None:
        raise ValueError(
            "the surrogate (PRIVILEGED) needs progress=: a function from states (n, S) to "
            "per-micro-task progress (n, K) in [0, 1]"
        )
    if not prompts:
        raise ValueError("the surrogate needs prompts= (one per micro-task)")
    baseline = baseline if baseline is not None else "a scene"
    task = _ProgressTask(progress, len(prompts))
    scorer = ScorerConfig(
        prompts=list(prompts), baseline_prompt=baseline, single_prompt=prompts[-1]
    )
    emb = SurrogateVLM(SurrogateConfig(**(knobs or {})), scorer, seed, task=task)
    return emb, list(prompts), baseline
