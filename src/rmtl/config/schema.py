"""The one typed config of an rmtl run.

Every field has a docstring (``rmtl config PRESET --docs`` prints each key with its value and
docstring). Unknown keys and bad values are rejected at load with a one-line message that names
the key (:func:`rmtl.config.load.load_config`).
"""

from __future__ import annotations

import re
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from rmtl.tasks import DEFAULT_TASK, UnknownTaskError, get_task

SURROGATE = "surrogate"
SIMULATED = "simulated"
SINGLE_TO_LAST_COS = 0.9  # the surrogate's global prompt ~ the last micro-task's target


MIN_RESOLUTION, MAX_RESOLUTION = 16, 2048
# A run name is one path component: no separators, no "..", nothing a shell or a filesystem chokes on.
_RUN_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+=-]{0,127}$")


class _Section(BaseModel):
    # Every float must be finite: an inf learning rate or a NaN bonus poisons the policy after
    # one update and the run dies with a traceback and no checkpoint.
    model_config = ConfigDict(
        extra="forbid",
        validate_assignment=True,
        frozen=False,
        allow_inf_nan=False,
        use_attribute_docstrings=True,
    )


class CameraConfig(_Section):
    """A free camera added to (or overriding one of) the built-in bank."""

    azimuth: float
    """Degrees around the vertical axis."""
    elevation: float
    """Degrees; negative looks down."""
    distance: float = Field(gt=0)
    """Metres from ``lookat``."""
    lookat: tuple[float, float, float] | None = None
    """World point the camera looks at (null: the task's look-at point)."""


class EnvConfig(_Section):
    """The environment of the task (``task``)."""

    n_envs: int = Field(16, ge=1, le=256)
    """Parallel environments per learner (paper: 16)."""
    vec_env: Literal["auto", "subproc", "dummy"] = "auto"
    """``auto``: SubprocVecEnv for more than one env, DummyVecEnv for one."""
    max_episode_steps: int | None = Field(None, ge=1)
    """Episode length (truncation); null: the task's horizon."""
    visual_domain: bool = True
    """Red cube, wooden table, grey background, contrast lighting (same for every method)."""
    phases: bool = True
    """Add the active micro-task one-hot to the observation (False: plain PPO baseline)."""


class RenderConfig(_Section):
    """Which views are rendered every step, and how large."""

    views: list[str] | None = None
    """Camera names, from the task's bank or ``render.extra_cameras``; the reward averages them
    (null: the task's default views)."""
    resolution: int | Literal["model"] = "model"
    """Square render size in px; ``model`` renders at the VLM's input size (fast default; the
    paper rendered 720 and resized)."""
    extra_cameras: dict[str, CameraConfig] = Field(default_factory=dict)
    """Additional free cameras by name (or overrides of built-in ones)."""
    transport: Literal["shared", "pickle"] = "shared"
    """How frames reach the learner from env worker processes: ``shared``: a shared-memory ring
    (only slot indices go through the pipes); ``pickle``: inside ``info`` (SB3's default, a copy
    through each pipe). In-process envs (``env.vec_env: dummy``) pass arrays either way."""

    @field_validator("views")
    @classmethod
    def _views_unique(cls, v: list[str] | None) -> list[str] | None:
        if v is not None and len(set(v)) != len(v):
            raise ValueError("views must not repeat")
        if v is not None and not v:
            # every preset renders or scores views (training, eval videos, `rmtl score`)
            raise ValueError("needs at least one view (null: the task's default views)")
        return v

    @field_validator("resolution", mode="before")
    @classmethod
    def _resolution_word(cls, v):
        # "Model", " model ": the word is meant; anything else that is not a number gets a
        # message offering it (pydantic's union error names an inner 'int' key instead)
        if isinstance(v, str):
            w = v.strip()
            if w.lower() == "model":
                return "model"
            try:
                return int(w)
            except ValueError:
                raise ValueError(
                    f"'model' (the VLM's input size) or a size in pixels, not {v!r}"
                ) from None
        return v

    @field_validator("resolution")
    @classmethod
    def _resolution_bounded(cls, v):
        if v != "model" and not MIN_RESOLUTION <= v <= MAX_RESOLUTION:
            raise ValueError(
                f"render size must be 'model' or {MIN_RESOLUTION}..{MAX_RESOLUTION} px"
            )
        return v


class SurrogateConfig(_Section):
    """Knobs of the PRIVILEGED surrogate VLM (``vlm.model: surrogate``).

    The defaults are no more generous than a real CLIP-style model (see ``docs/method.md``,
    "Surrogate VLM"); presets ``surrogate/easy``, ``surrogate/hard`` and ``surrogate/zero_signal`` name other settings.
    """

    signal: float = Field(0.02, ge=0.0, le=0.5)
    """Rise of a prompt's image-text cosine over its whole micro-task (progress 0 -> 1)."""
    noise: float = Field(0.01, ge=0.0, le=0.5)
    """Std of the per-view, per-frame noise on every image-text cosine."""
    bias: float = Field(0.01, ge=0.0, le=0.5)
    """Std of the fixed per-view, per-prompt offset of the image-text cosine."""
    crosstalk: float = Field(0.5, ge=0.0, le=1.0)
    """How strongly a prompt also responds to the other micro-tasks' progress (their mean)."""
    prompt_baseline_cos: float = Field(0.8, gt=0.0, lt=1.0)
    """Cosine between each target prompt's text embedding and the baseline prompt's."""
    prompt_prompt_cos: float = Field(0.8, gt=0.0, lt=1.0)
    """Cosine between two different target prompts' text embeddings."""
    image_text_cos: float = Field(0.25, gt=0.0, lt=0.9)
    """Image-text cosine at zero progress (CLIP-like: 0.1-0.35)."""
    dim: int = Field(256, ge=16, le=4096)
    """Embedding dimension."""
    seed: int | None = None
    """Seed of prompt embeddings, view biases and noise (null: ``run.seed``)."""
    render: bool = False
    """Also render the configured views every step (timing only: the embeddings still come from
    the simulator state)."""

    def text_gram(self, n_phases: int):
        """Gram matrix of the text embeddings, roles baseline, target 0..K-1, single prompt.

        The single global prompt is the last target's near twin (cosine ``SINGLE_TO_LAST_COS``).
        """
        import numpy as np

        K = n_phases
        G = np.eye(K + 2)
        for i in range(1, K + 1):
            G[0, i] = G[i, 0] = self.prompt_baseline_cos
            for j in range(1, K + 1):
                if i != j:
                    G[i, j] = self.prompt_prompt_cos
        s = K + 1
        G[0, s] = G[s, 0] = self.prompt_baseline_cos
        for i in range(1, K + 1):
            G[i, s] = G[s, i] = SINGLE_TO_LAST_COS if i == K else self.prompt_prompt_cos
        return G

    def geometry_problem(self, n_phases: int) -> str | None:
        """Why these cosines cannot be realised by unit text embeddings (None if they can)."""
        import numpy as np

        G = self.text_gram(n_phases)
        if self.dim < len(G) + 2:
            return f"vlm.surrogate.dim: must be at least {len(G) + 2} for {n_phases} micro-tasks"
        try:
            np.linalg.cholesky(G)
        except np.linalg.LinAlgError:
            return (
                "vlm.surrogate: these prompt cosines are not realisable by unit vectors "
                f"(prompt_prompt_cos {self.prompt_prompt_cos} too far below prompt_baseline_cos "
                f"{self.prompt_baseline_cos})"
            )
        return None


class SimulatedConfig(_Section):
    """Knobs of ``vlm.model: simulated``: a stand-in accelerator for timing the pipeline.

    Each batch of images takes ``latency_s * n / images`` seconds of wall time spent sleeping
    (it holds neither the GIL nor a core, as a GPU kernel would not) and returns deterministic
    embeddings computed cheaply from the frames. Its rewards mean nothing: it exists so that
    overlapped scoring can be measured on a CPU (``bench/pipeline.py``).
    """

    latency_s: float = Field(0.5, ge=0.0, le=60.0)
    """Seconds per ``images`` images (default: PE-Core-bigG-14-448 on one H100 at the FLOP bound,
    96 images ~ 0.5 s)."""
    images: int = Field(96, ge=1)
    """The batch size ``latency_s`` is for; other sizes scale linearly."""
    image_size: int = Field(448, ge=16, le=1024)
    """Its input size (``render.resolution: model`` renders at it)."""
    dim: int = Field(64, ge=4, le=4096)
    """Embedding size."""


class SharedScorerConfig(_Section):
    """The shared VLM scorer (``vlm.backend: ray``): one Ray actor per node (CPU) or per GPU holds
    the model once and embeds the frames of every run on it, batching requests across runs."""

    address: str | None = None
    """Ray cluster to join: ``null`` joins the one in ``RAY_ADDRESS`` (set inside ``rmtl sweep``
    trials) or starts a local one; ``auto`` or ``HOST:PORT`` for an existing cluster."""
    batch_wait_ms: float = Field(2.0, ge=0.0, le=1000.0)
    """How long the actor waits for requests from other runs before a forward pass (0: no
    wait; requests that arrive during a pass are still batched into the next)."""
    max_batch: int = Field(256, ge=1)
    """Most images in one forward pass of the shared model (requests are never split)."""
    threads: int | None = Field(None, ge=1)
    """Torch CPU threads of the actor (null: torch's default)."""


class VLMConfig(_Section):
    """The frozen open_clip backbone (or the privileged surrogate)."""

    backend: Literal["local", "ray"] = "local"
    """``local``: this process loads the model; ``ray``: frames go to one shared scorer actor per
    node or GPU (``vlm.ray``; needs the ``rmtl[ray]`` extra), which loads it once for all runs."""
    ray: SharedScorerConfig = Field(default_factory=SharedScorerConfig)
    """Knobs of ``backend: ray`` (ignored otherwise)."""

    model: str = "PE-Core-bigG-14-448"
    """open_clip architecture name, ``hf-hub:org/repo``, or ``surrogate`` (PRIVILEGED stand-in:
    embeddings computed from simulator state, no weights, no rendering)."""
    pretrained: str | None = "meta"
    """Weights: a pretrained tag (``meta`` for PE-Core), a local file or directory path, or null for
    random weights (smoke tests only: the reward is then meaningless)."""
    device: str = "auto"
    """``auto`` (CUDA if available, else CPU), ``cpu``, ``cuda``, ``cuda:1``, ..."""
    precision: Literal["auto", "fp32", "bf16", "fp16"] = "auto"
    """``auto``: bf16 autocast on CUDA (fp16 where bf16 is unsupported), fp32 on CPU."""
    batch_size: int = Field(64, ge=1)
    """Images per VLM forward pass (paper: 64)."""
    image_size: int | None = Field(None, ge=16)
    """Override the model's input size (smoke runs shrink it; positional embeddings are resized)."""
    surrogate: SurrogateConfig = Field(default_factory=SurrogateConfig)
    """Knobs of ``model: surrogate`` (ignored otherwise)."""
    simulated: SimulatedConfig = Field(default_factory=SimulatedConfig)
    """Knobs of ``model: simulated`` (a timing stand-in; ignored otherwise)."""
    overlap: bool = True
    """Score frames on a background thread while the envs keep stepping (rewards are made final
    before PPO computes returns; bit-identical to ``false``, the synchronous path, which makes the
    envs and the VLM wait for each other)."""
    overlap_depth: int = Field(2, ge=1, le=16)
    """Env steps in flight at most while overlapped (the frame ring holds this + 2 steps)."""

    @property
    def is_surrogate(self) -> bool:
        return self.model == SURROGATE

    @property
    def is_student(self) -> bool:
        """``pretrained`` is a distilled student folder (``rmtl distill``)."""
        from rmtl.vlm.student_folder import is_student_dir

        return self.model != SURROGATE and is_student_dir(self.pretrained)

    @property
    def is_simulated(self) -> bool:
        return self.model == SIMULATED


class ScorerConfig(_Section):
    """VLM-RM projection scorer, per micro-task."""

    mode: Literal["micro_task", "single_prompt"] = "micro_task"
    """``micro_task``: score the active micro-task's prompt; ``single_prompt``: the global prompt."""
    alpha: float = Field(0.9, ge=0.0, le=1.0)
    """Projection mix: 0 = cosine form, 1 = pure projection on the target-baseline axis."""
    baseline_prompt: str | None = None
    """The no-progress prompt b (null: the task's)."""
    prompts: list[str] | None = None
    """One target prompt per micro-task, in the task's micro-task order (null: the task's)."""
    single_prompt: str | None = None
    """The global prompt p_G of the single-prompt baseline (null: the task's)."""
    negative_prompt: str | None = None
    """Optional distractor prompt; its cosine similarity is subtracted with ``negative_weight``."""
    negative_weight: float = Field(0.0, ge=0.0)
    """Weight of the negative-prompt term (off by default, as in the paper)."""

    @model_validator(mode="after")
    def _prompts_usable(self):
        if self.prompts is None or self.baseline_prompt is None or self.single_prompt is None:
            return self  # filled in from the task by Config
        named = [("baseline_prompt", self.baseline_prompt), ("single_prompt", self.single_prompt)]
        named += [(f"prompts[{i}]", p) for i, p in enumerate(self.prompts)]
        for key, p in named:
            if not p or not p.strip():
                raise ValueError(f"scorer.{key}: a prompt must not be empty")
        for key, p in named[1:]:
            # d = e_target - e_baseline would be 0: the projection axis is undefined
            if p.strip() == self.baseline_prompt.strip():
                raise ValueError(f"scorer.{key}: must differ from scorer.baseline_prompt")
        if len({p.strip() for p in self.prompts}) != len(self.prompts):
            raise ValueError("scorer.prompts: the micro-task prompts must differ")
        return self


SHAPING_MODES = ("calibrated", "banded", "literal", "none")


CALIBRATED_MODES = ("calibrated", "banded")  # the shaping modes with a run-level calibration


class ShapingConfig(_Section):
    """Reward shaping of the raw aggregated VLM score (``docs/method.md``, "Reward shaping")."""

    mode: Literal["calibrated", "banded", "literal", "none"] = "calibrated"
    """``calibrated`` (default): per-micro-task bounds calibrated from the scores seen, carried
    across episodes, with the level continuous at micro-task switches (the VLM's own progress,
    no staircase from the rule); ``banded``: the same calibrated progress in fixed bands in
    micro-task order (leans on the rule's distance staircase: privileged structure);
    ``literal``: rmtl's reading of the paper's knob values, which come without a formula
    (per-episode bounds from 0.45/0.70 that only widen; outputs 0 at real score scales);
    ``none``: per-episode running min-max to [-1, 0]."""
    init_lo: float = 0.45
    """Initial lower bound (``literal``: of each episode; ``calibrated``/``banded``: of each
    micro-task until its first score)."""
    init_hi: float = 0.70
    """Initial upper bound (as ``init_lo``)."""
    rate: float = Field(0.01, gt=0.0, le=1.0)
    """Adaptation rate of the bounds (``calibrated``/``banded``: the running mean/variance use
    rate max(1/n, rate), so the first 1/rate scores of a micro-task calibrate it as a plain
    average)."""
    window: int = Field(3, ge=1)
    """Window (steps) of the trend (and, for ``literal``, of the raw scores moving the bounds)."""
    trend_weight: float = 0.3
    """Weight of the trend term."""
    momentum_weight: float = 0.3
    """Weight of the momentum term."""
    momentum_decay: float = Field(0.7, ge=0.0, lt=1.0)
    """momentum <- decay * momentum + (1 - decay) * trend (rmtl's value: the paper gives none)."""
    drop_penalty: float = Field(2.0, ge=1.0)
    """Multiplier on a negative trend."""
    min_range: float = Field(1e-3, gt=0.0)
    """Smallest allowed hi - lo (``literal``). ``calibrated``/``banded`` have no absolute floor (it
    would break their scale invariance): while a micro-task's scores have zero spread, its
    progress is 0.5."""
    calib_z: float = Field(3.0, gt=0.0, le=10.0)
    """``calibrated``/``banded``: bounds at running mean -/+ calib_z running std of the micro-task's
    scores (3: few steps clipped, measured 2-5% on the surrogate's expert/failed/reversed picks)."""
    smooth: float = Field(0.0, ge=0.0, lt=1.0)
    """``calibrated``/``banded``: temporal denoising of the raw score within a micro-task's stretch
    of an episode, ``r'_t = smooth * r'_{t-1} + (1 - smooth) * r_t`` (restarted at the episode
    start and at every switch, where the prompt changes); the calibration and progress read
    ``r'``. 0 (default): off. Opt-in; at the surrogate's hard setting 0.5 raised the report's
    shaped VOC but trained worse (one seed, docs/results.md "Temporal denoising")."""
    potential_gamma: float | None = Field(None, gt=0.0, le=1.0)
    """``calibrated``/``banded``: potential-based shaping (Ng, Harada and Russell 1999) on the
    normalised level ``n``: the step's reward is ``potential_gamma * n_t - n_{t-1}`` (0 on an
    episode's first step), with no trend or momentum terms, instead of the level itself -- a worker
    is paid for raising the level, never for where it sits. Must equal ``ppo.gamma``. None
    (default): off. Opt-in; at the surrogate's hard setting (banded, one seed) it did not park but
    learned nothing from the full distance (docs/results.md "Potential-based shaping")."""

    @field_validator("mode", mode="before")
    @classmethod
    def _old_names(cls, v):
        # run directories written before the shaping redesign say "adaptive" for the first formula
        return "literal" if v == "adaptive" else v

    @model_validator(mode="after")
    def _bounds(self):
        if self.init_hi - self.init_lo < self.min_range:
            raise ValueError("shaping.init_hi must exceed shaping.init_lo by at least min_range")
        if self.smooth > 0.0 and self.mode not in CALIBRATED_MODES:
            raise ValueError(
                f"shaping.smooth applies to the calibrated and banded modes, not {self.mode!r}"
            )
        if self.potential_gamma is not None and self.mode not in CALIBRATED_MODES:
            raise ValueError(
                "shaping.potential_gamma applies to the calibrated and banded modes, "
                f"not {self.mode!r}"
            )
        return self


class RewardConfig(_Section):
    """What the learning reward is."""

    mode: Literal["vlm", "dense", "sparse", "oracle"] = "vlm"
    """``vlm``: the VLM reward (micro-task or single-prompt, see ``scorer.mode``); ``dense``:
    -||gripper - object||; ``sparse``: the success bonus only; ``oracle``: a *privileged* banded
    per-micro-task geometric reward (upper bound, not a VLM method)."""
    success_bonus: float = 1.0
    """Added to the reward of the success step (after shaping)."""


class CurriculumStageConfig(_Section):
    """One reverse-curriculum level."""

    difficulty: float = Field(ge=0.0, le=1.0)
    """Nominal d of the stage."""
    d_range: tuple[float, float]
    """[d_min, d_max] drawn uniformly at each reset."""
    threshold: float | None = Field(None, ge=0.0, le=1.0)
    """Rolling success rate to advance; null for the last, ungated stage."""
    min_episodes: int = Field(0, ge=0)
    """Episodes at this stage before it may advance."""


def _stage_dicts(task) -> list[dict]:
    return [
        {
            "difficulty": st.difficulty,
            "d_range": (st.d_min, st.d_max),
            "threshold": st.threshold,
            "min_episodes": st.min_episodes,
        }
        for st in task.curriculum
    ]


class CurriculumConfig(_Section):
    """Scalar reverse curriculum on the gripper's start."""

    enabled: bool = True
    """False: start and stay at the last stage. With the default stages that is d in [0.75, 1];
    the paper's no-curriculum ablation (every start at d = 1) also sets one stage with
    ``d_range: [1.0, 1.0]`` (the ``ablations/no_curriculum`` preset)."""
    window: int = Field(100, ge=1)
    """Rolling window (episodes) of the success rate."""
    stages: list[CurriculumStageConfig] | None = None
    """Levels, easiest first (null: the task's default stages)."""


class RuleSelectorConfig(_Section):
    """Stage 1's selector: the task's rule (``rmtl tasks`` says each task's)."""

    kind: Literal["rule"] = "rule"
    """``rule``: the task's rule (Stage 1)."""
    bins: tuple[float, ...] | None = None
    """The rule's thresholds, in the task's order (fetch_lift: the gripper-object distance edges
    (0, a] -> grasp, (a, b] -> align, (b, inf) -> approach); null: the task's."""


class ManagerSelectorConfig(_Section):
    """Stage 2's learned manager: an MLP over the normalised state, softmax over micro-tasks,
    one decision every ``hold`` steps (docs/method.md, "Stage 2")."""

    kind: Literal["manager"] = "manager"
    """``manager``: the learned micro-task manager (Stage 2)."""
    bins: tuple[float, ...] | None = None
    """The rule's thresholds: its labels are the BC targets and the KL anchor (null: the task's)."""
    hidden: tuple[int, ...] = (128, 128)
    """Hidden layer widths of the manager MLP."""
    hold: int = Field(3, ge=1)
    """H: env steps a decision is held (a new decision also at every episode start)."""
    epsilon: float = Field(0.2, ge=0.0, le=1.0)
    """epsilon-greedy while training: a uniform micro-task with this probability, else a sample."""
    learning_rate: float = Field(3e-4, gt=0)
    """Adam step size of the REINFORCE updates."""
    entropy_coef: float = Field(0.01, ge=0)
    """Weight of the entropy bonus."""
    kl_coef: float = Field(0.30, ge=0)
    """Weight of KL(rule || manager) = -log pi(rule label) at decision states."""
    segment_return: Literal["reward", "rule_reward"] = "reward"
    """What a segment returns: ``reward`` (the paper: the worker's rewards under the manager's
    choice) or ``rule_reward`` (the same reward scored under the rule's micro-task for each
    state, so the return cannot depend on the manager's own choice)."""
    baseline: Literal["none", "value"] = "none"
    """Advantage of a segment: ``none`` (the paper: z-score of the segment returns in the
    rollout) or ``value`` (z-score of R_seg - V(s), V a learned state value, so segments are
    not credited for the state they started in)."""
    baseline_updates: int = Field(10, ge=1)
    """Full-batch Adam steps (at ``learning_rate``) of V on each rollout's segments."""
    bc_episodes: int = Field(250, ge=0)
    """BC warm start: rule-guided episodes of the Stage-1 worker (0: no warm start)."""
    bc_updates: int = Field(3500, ge=0)
    """Cross-entropy updates of the warm start."""
    bc_batch_size: int = Field(64, ge=1)
    """Minibatch of the warm start."""
    bc_learning_rate: float = Field(1e-3, gt=0)
    """Adam step size of the warm start (the paper gives none)."""
    bc_min_segments: int = Field(512, ge=1)
    """Decision states collected before the first BC update (the paper's 512 segments)."""


SelectorConfig = Annotated[RuleSelectorConfig | ManagerSelectorConfig, Field(discriminator="kind")]


class Stage2Config(_Section):
    """Stage 2's worker: loaded from a Stage-1 checkpoint, actor frozen at first."""

    worker: str | None = None
    """Stage-1 run directory or checkpoint folder (``rmtl train stage2 --worker``)."""
    freeze_steps: int = Field(50_000, ge=0)
    """Env steps (from Stage 2's start) the worker's actor stays frozen; the critic trains. An
    off-policy worker stays frozen for the whole run (it is set to the budget)."""
    finetune_lr: float = Field(1e-4, gt=0)
    """Worker learning rate (actor and critic) once the actor is unfrozen."""
    update_every: int = Field(40, ge=1)
    """Over an off-policy worker: steps of every env between two manager updates (over PPO the
    manager updates once per rollout, ``ppo.n_steps``, also 40 by default)."""
    finetune_schedule: Literal["constant", "linear"] = "constant"
    """``constant`` (the paper): ``finetune_lr`` until the end. ``linear``: from ``finetune_lr``
    at ``freeze_steps`` down to 0 at ``run.total_steps``, as Stage 1's ``ppo.lr_schedule:
    linear`` ends its run (a worker trained that way finished at a learning rate near 0)."""


class PPOConfig(_Section):
    """stable-baselines3 PPO (docs/method.md, "Stage 1")."""

    learning_rate: float = Field(3e-4, gt=0)
    """Adam step size."""
    lr_schedule: Literal["constant", "linear"] = "constant"
    """``linear`` anneals the learning rate to 0 over the run."""
    n_steps: int = Field(40, ge=1)
    """Rollout length per env."""
    batch_size: int = Field(64, ge=1)
    """Minibatch size."""
    n_epochs: int = Field(10, ge=1)
    """Epochs per update."""
    gamma: float = Field(0.95, gt=0, le=1)
    """Discount."""
    gae_lambda: float = Field(0.95, ge=0, le=1)
    """GAE lambda."""
    clip_range: float = Field(0.2, gt=0)
    """PPO clip."""
    ent_coef: float = Field(0.01, ge=0)
    """Entropy bonus."""
    vf_coef: float = Field(0.5, ge=0)
    """Value loss weight."""
    max_grad_norm: float = Field(0.5, gt=0)
    """Gradient clipping."""
    target_kl: float | None = Field(None, gt=0)
    """Stop an update's epochs early past this approx-KL (off in the paper)."""
    net_arch: list[int] = Field(default_factory=lambda: [256, 256])
    """Hidden sizes of both the policy and the value MLP."""
    normalize_obs: bool = True
    """Running mean/std normalisation of the state (not the reward); saved in every checkpoint."""
    device: str = "cpu"
    """Torch device of the policy (the MLP is small: CPU is usually fastest)."""


class WorkerConfig(_Section):
    """The Stage-1 worker's learning algorithm (docs/method.md, "Workers")."""

    algo: Literal["ppo", "sac", "tqc"] = "ppo"
    """``ppo`` (the paper's worker, keys under ``ppo``); ``sac`` (Stable-Baselines3's SAC) or
    ``tqc`` (sb3-contrib's TQC), off-policy learners whose replay buffer reuses every scored
    transition many times (keys under ``offpolicy``). The env stack -- micro-task one-hot, reward,
    shaping, curriculum, selector -- is the same for all three."""


# PPOConfig keys every worker reads (the others are PPO's alone).
SHARED_PPO_KEYS = ("normalize_obs", "device")


class OffPolicyConfig(_Section):
    """Stable-Baselines3 SAC / sb3-contrib TQC (``worker.algo: sac | tqc``). Defaults after the
    RL Zoo's Fetch recipe (lr 1e-3, gamma 0.95, tau 0.05, three hidden layers), without hindsight
    relabelling: a VLM's reward cannot be recomputed for a goal the frames never showed."""

    learning_rate: float = Field(1e-3, gt=0)
    """Adam step size of actor, critics and the entropy coefficient."""
    lr_schedule: Literal["constant", "linear"] = "constant"
    """``linear`` anneals the learning rate to 0 over the run."""
    buffer_size: int = Field(1_000_000, ge=1)
    """Replay capacity in transitions (over all envs); saved in every checkpoint."""
    learning_starts: int = Field(1_000, ge=0)
    """Env steps (all envs) collected before the first gradient step."""
    batch_size: int = Field(256, ge=1)
    """Transitions per gradient step."""
    tau: float = Field(0.05, gt=0, le=1)
    """Polyak rate of the target critics."""
    gamma: float = Field(0.95, gt=0, le=1)
    """Discount."""
    train_freq: int = Field(1, ge=1)
    """Steps of every env between updates (one update: ``gradient_steps`` gradient steps)."""
    gradient_steps: int = Field(-1, ge=-1)
    """Gradient steps per update; -1: as many as transitions collected since the last one (one
    per transition, the RL Zoo's ratio)."""
    ent_coef: float | Literal["auto"] = "auto"
    """Entropy coefficient, or ``auto`` (learned towards the target entropy -dim(action))."""
    net_arch: list[int] = Field(default_factory=lambda: [256, 256, 256])
    """Hidden sizes of the actor and of every critic."""
    n_critics: int = Field(2, ge=1)
    """Critic networks (SAC: clipped double Q; TQC: quantile critics)."""
    n_quantiles: int = Field(25, ge=1)
    """TQC: quantiles per critic."""
    top_quantiles_to_drop_per_net: int = Field(2, ge=0)
    """TQC: the highest quantiles of each critic left out of the target (overestimation)."""
    replay_reward: Literal["stored", "relevel"] = "stored"
    """A replay row's reward: ``stored``, as shaped at step time (that moment's calibration and
    the episode's history); ``relevel``, re-levelled under the calibration of now before each
    update (its score's progress from today's bounds, ``calibrated``'s offsets of today; the
    carry and trend terms stay the step's). Measured on one cell, neither won
    (docs/results.md, "Replay rewards")."""
    log_every: int = Field(640, ge=1)
    """Env steps between metrics rows (PPO writes one per rollout: 40 x 16 = 640)."""


class DistillConfig(_Section):
    """``rmtl distill``: a small student image encoder trained on a teacher VLM's embeddings of
    rendered frames (docs/distill.md). The teacher is this config's VLM."""

    student: str = "PE-Core-T-16-384"
    """open_clip architecture of the student's image tower (random init; its text tower is not
    built: the text side stays the teacher's)."""
    resolution: int = Field(64, ge=16, le=1024)
    """Student input size in pixels; frames are rendered at it (never above the teacher's)."""
    episodes: int = Field(150, ge=1)
    """Rollouts collected, spread evenly over ``kinds`` x ``difficulties``."""
    kinds: list[Literal["expert", "failed", "noisy", "random", "wander"]] = Field(
        default_factory=lambda: ["expert", "failed", "noisy", "random"]
    )
    """Rollout sources: the task's scripted expert, its scripted failures (in turn), the expert
    with Gaussian action noise (``noise``), uniform random actions, and ``wander`` (a uniform
    random action held for ``wander_hold`` steps, then another: the arm crosses the workspace,
    far from the object, where an RL policy's early exploration goes and no script does)."""
    difficulties: list[float] = Field(default_factory=lambda: [0.0, 0.25, 0.5, 0.75, 1.0])
    """Start difficulties d of the rollouts (the curriculum's levels; 1 = the full start draw)."""
    past_success: bool = False
    """Play rollouts to the horizon instead of stopping at success: the scripted expert keeps
    lifting, so many frames show the cube held off the table (stopped at success, a lift expert
    episode holds two or three such frames: at d = 0 it ends after 10 steps, the cube 5.6 cm up;
    played on, 40 steps and 58 cm)."""
    noise: float = Field(0.5, ge=0.0, le=2.0)
    """Action noise std of ``noisy`` rollouts (actions are in [-1, 1])."""
    label_every: int = Field(1, ge=1)
    """Keep, and have the teacher label, env steps 0, n, 2n, ... of each rollout (the refresh's
    policy rollouts too). Consecutive frames differ little, and teacher labels are most of a
    distilled run's VLM compute (``bench/distill_cost.py``): 2 halves them. 1: every step."""
    wander_hold: int = Field(10, ge=1)
    """Steps each random action of a ``wander`` rollout is held for (1: the same as ``random``)."""
    seed: int = 1_000_000
    """Seed of rollout 0 (rollout i: seed + i); far from the seeds evaluation and the reward
    report use (0, 1, ...), so distillation frames are never the held-out episodes'."""
    epochs: int = Field(10, ge=1)
    """Passes over the training frames (the measured lift student: 10)."""
    batch_size: int = Field(128, ge=1)
    """Frames per gradient step."""
    lr: float = Field(3e-4, gt=0.0)
    """Peak AdamW learning rate (linear warm-up over the first epoch, cosine decay to 0)."""
    weight_decay: float = Field(0.05, ge=0.0)
    """AdamW weight decay."""
    standardise: Literal["prompt", "micro_task"] = "prompt"
    """How the prompt cosines are standardised in the loss: ``prompt``, by each prompt's spread over
    all training frames; ``micro_task``, by its spread within each active micro-task (the rule's,
    on the frame's state), so within-micro-task errors -- the ordering VOC and the reward read --
    weigh as much as the large between-micro-task swings."""
    embed_weight: float = Field(0.0, ge=0.0)
    """Weight of the second target, the cosine to the teacher's whole image embedding (what
    prompts not distilled with would need; it stores the teacher embeddings too). 0: the
    standardised prompt cosines alone (the surrogate's embedding is mostly per-frame noise
    outside its prompts' span, which no student can predict)."""
    val_every: int = Field(10, ge=2)
    """Every n-th rollout is held out for validation (never trained on)."""
    shard_episodes: int = Field(10, ge=1)
    """Rollouts per data shard (the unit a killed collection resumes from)."""
    policy_episodes: int = Field(40, ge=1)
    """``--policy RUN``: rollouts of the trained policy collected for the on-policy refresh."""
    refresh_epochs: int = Field(3, ge=1)
    """``--policy RUN``: fine-tuning passes over the base and policy frames together."""
    refresh_lr: float = Field(1e-4, gt=0.0)
    """``--policy RUN``: peak learning rate of the fine-tuning."""

    @field_validator("difficulties")
    @classmethod
    def _difficulties_in_range(cls, v):
        if not v or any(not 0.0 <= d <= 1.0 for d in v):
            raise ValueError("one or more start difficulties, each in [0, 1]")
        return v

    @field_validator("kinds")
    @classmethod
    def _some_kind(cls, v):
        if not v:
            raise ValueError("at least one rollout kind (expert, failed, noisy, random, wander)")
        return v


class EvalConfig(_Section):
    """Periodic evaluation during training."""

    every_steps: int = Field(20_000, ge=0)
    """Env steps between evaluations (0: never)."""
    episodes: int = Field(100, ge=1)
    """Episodes per evaluation, on fixed seeds."""
    difficulty: float = Field(1.0, ge=0.0, le=1.0)
    """Start difficulty of evaluation episodes (1: full random init)."""
    seed: int = 10_000
    """First seed of the fixed evaluation seed set."""
    n_envs: int = Field(8, ge=1)
    """Parallel envs for evaluation (no rendering, no VLM: success is geometric)."""


class RunConfig(_Section):
    """Budget, seeds, outputs."""

    total_steps: int = Field(600_000, ge=1)
    """Env steps to train for (summed over envs)."""
    seed: int = 0
    """Seed of envs, policy init and sampling."""
    out_dir: str = "runs"
    """Parent folder of run directories."""
    name: str | None = None
    """Run directory name (default: preset name + timestamp)."""
    checkpoint_every: int = Field(50_000, ge=0)
    """Env steps between checkpoints (0: only at the end and on interrupt)."""
    keep_checkpoints: int = Field(3, ge=1)
    """Periodic checkpoints kept on disk (the newest)."""
    progress: bool = True
    """Show a live progress bar."""
    tensorboard: bool = True
    """Write TensorBoard event files."""
    threads: int | None = Field(None, ge=1)
    """torch intra-op threads in the learner (default: torch's choice)."""

    @model_validator(mode="before")
    @classmethod
    def _drop_retired_keys(cls, data):
        # run.log_every (read by nothing; metrics are one row per PPO rollout) is gone; run
        # directories written with it still load
        if isinstance(data, dict) and "log_every" in data:
            data = {k: v for k, v in data.items() if k != "log_every"}
        return data

    @field_validator("name")
    @classmethod
    def _name_is_one_component(cls, v):
        if v is not None and (not _RUN_NAME.match(v) or ".." in v):
            raise ValueError(
                "a run name is one folder name: letters, digits and ._+=- (no '/', no '..')"
            )
        return v

    @field_validator("out_dir")
    @classmethod
    def _out_dir_is_a_folder(cls, v):
        from pathlib import Path

        if not v.strip():
            raise ValueError("must not be empty")
        try:
            if Path(v).expanduser().exists() and not Path(v).expanduser().is_dir():
                raise ValueError(f"{v} exists and is not a folder")
        except OSError as exc:  # ENAMETOOLONG: a name past the filesystem's limit
            raise ValueError(f"unusable path ({exc.strerror}); choose a shorter one") from None
        return v


def _student_defaults(data: dict) -> None:
    """With ``vlm.pretrained`` a distilled student folder, the model is the folder's architecture
    and a student of a PRIVILEGED teacher makes the config privileged (labelled everywhere)."""
    from rmtl.vlm.student_folder import is_student_dir, student_facts

    vlm = data.get("vlm")
    if isinstance(vlm, BaseModel):
        vlm = vlm.model_dump()
    if not isinstance(vlm, dict) or vlm.get("model") == SURROGATE and "pretrained" not in vlm:
        return
    pre = vlm.get("pretrained")
    if not isinstance(pre, str) or not is_student_dir(pre):
        from pathlib import Path

        if (
            vlm.get("model") == SURROGATE
            and isinstance(pre, str)
            and Path(pre).expanduser().is_dir()
        ):
            # the surrogate has no weights: a folder here was meant as a student, and scoring
            # with the surrogate instead would pass its numbers off as the student's
            raise ValueError(
                f"vlm.pretrained: {pre} is not a distilled student folder (no config.json of "
                "format rmtl-student/1); give the folder rmtl distill --out wrote"
            )
        return
    try:
        facts = student_facts(pre)
    except Exception as exc:  # noqa: BLE001 - a damaged folder: its own one-line message
        raise ValueError(str(exc)) from None
    data["vlm"] = {**vlm, "model": facts.architecture}
    if facts.teacher_privileged:
        data["privileged"] = True


class Config(_Section):
    """A whole rmtl run."""

    task: str = DEFAULT_TASK
    """The task (``rmtl tasks`` lists them): every task fact -- micro-tasks and prompts, the
    rule, success, horizon, start states, cameras -- comes from its spec; keys left null here
    take the task's values."""
    preset: str = "custom"
    """Name of the preset the config came from (for run names and plots)."""
    privileged: bool = False
    """True for rewards that read simulator state (oracle, dense): labelled everywhere."""
    env: EnvConfig = Field(default_factory=EnvConfig)
    render: RenderConfig = Field(default_factory=RenderConfig)
    vlm: VLMConfig = Field(default_factory=VLMConfig)
    scorer: ScorerConfig = Field(default_factory=ScorerConfig)
    shaping: ShapingConfig = Field(default_factory=ShapingConfig)
    reward: RewardConfig = Field(default_factory=RewardConfig)
    curriculum: CurriculumConfig = Field(default_factory=CurriculumConfig)
    selector: SelectorConfig = Field(default_factory=RuleSelectorConfig)
    stage2: Stage2Config = Field(default_factory=Stage2Config)
    worker: WorkerConfig = Field(default_factory=WorkerConfig)
    ppo: PPOConfig = Field(default_factory=PPOConfig)
    offpolicy: OffPolicyConfig = Field(default_factory=OffPolicyConfig)
    eval: EvalConfig = Field(default_factory=EvalConfig)
    run: RunConfig = Field(default_factory=RunConfig)
    distill: DistillConfig = Field(default_factory=DistillConfig)

    @model_validator(mode="before")
    @classmethod
    def _task_defaults(cls, data):
        """Fill every task-dependent key left unset (or null) from the task's spec."""
        if not isinstance(data, dict):
            return data
        name = data.get("task", DEFAULT_TASK)
        if not isinstance(name, str):
            raise ValueError(f"task: a task name is a string, got {name!r}")
        try:
            task = get_task(name)
        except UnknownTaskError as exc:
            raise ValueError(f"task: {exc}") from None
        data = dict(data)

        def section(key: str) -> dict:
            v = data.get(key)
            if isinstance(v, BaseModel):
                v = v.model_dump()
            return dict(v) if isinstance(v, dict) else ({} if v is None else v)

        def fill(key: str, defaults: dict) -> None:
            sec = section(key)
            if not isinstance(sec, dict):
                return  # not a mapping: the field's own validation names the key
            for k, v in defaults.items():
                if sec.get(k) is None:
                    sec[k] = v
            data[key] = sec

        fill("env", {"max_episode_steps": task.horizon})
        fill("render", {"views": list(task.default_views)})
        fill(
            "scorer",
            {
                "prompts": task.prompts,
                "baseline_prompt": task.baseline_prompt,
                "single_prompt": task.single_prompt,
            },
        )
        fill("selector", {"kind": "rule", "bins": tuple(task.rule_bins)})
        fill("curriculum", {"stages": _stage_dicts(task)})
        _student_defaults(data)
        return data

    @property
    def task_spec(self):
        """The :class:`~rmtl.tasks.base.TaskSpec` of ``task``."""
        return get_task(self.task)

    @model_validator(mode="after")
    def _cross_checks(self):
        task = self.task_spec
        known = set(task.cameras) | set(self.render.extra_cameras)
        unknown = [v for v in self.render.views if v not in known]
        if unknown:
            raise ValueError(
                f"render.views: unknown camera(s) {unknown}; there are {len(known)} cameras: "
                f"{sorted(known)} (add more under render.extra_cameras)"
            )
        self._check_worker_keys()
        pg = self.shaping.potential_gamma
        if pg is not None and pg != self.gamma:
            raise ValueError(
                f"shaping.potential_gamma: {pg} differs from {self.worker_section}.gamma "
                f"{self.gamma}; potential-based shaping leaves the task's optimum unchanged only "
                "with the discount the worker uses"
            )
        K = task.n_phases
        if len(self.scorer.prompts) != K:
            raise ValueError(
                f"scorer.prompts: task {task.name} has {K} micro-tasks "
                f"({', '.join(task.phase_names)}); give {K} prompts, got {len(self.scorer.prompts)}"
            )
        if (
            self.selector.kind == "manager"
            and not self.on_policy
            and self.offpolicy.gradient_steps != 0
        ):
            raise ValueError(
                f"worker.algo: {self.worker.algo}; the learned manager trains over an "
                "off-policy worker frozen (offpolicy.gradient_steps=0; rmtl train stage2 sets "
                "it): fine-tuning one is not implemented -- its replay buffer "
                "would mix the rule's transitions with the manager's and its critic was "
                "never trained on the manager's choices; use a PPO worker to fine-tune"
            )
        if self.selector.kind == "manager" and not self.env.phases:
            raise ValueError(
                "selector.kind: the manager drives the worker's phase one-hot; it needs "
                "env.phases=true"
            )
        if self.vlm.is_simulated and self.vlm.backend == "ray":
            raise ValueError("vlm.backend: ray loads an open_clip model; use vlm.backend=local")
        if self.vlm.is_surrogate and self.vlm.backend == "ray":
            raise ValueError(
                "vlm.backend: ray shares an open_clip model between runs; the surrogate has none "
                "(it computes embeddings from simulator state): use vlm.backend=local"
            )
        if self.vlm.is_surrogate:
            problem = self.vlm.surrogate.geometry_problem(task.n_phases)
            if problem:
                raise ValueError(problem)
        if self.vlm.is_student:
            self._check_student(task)
        if self.vlm.is_surrogate and not self.privileged:
            raise ValueError(
                "privileged: the surrogate VLM reads simulator state; set privileged: true "
                "(the surrogate preset does) so every table and plot labels it"
            )
        if not self.on_policy and self.offpolicy.replay_reward == "relevel":
            shaped = self.reward.mode == "vlm" and self.shaping.mode in CALIBRATED_MODES
            if not shaped or self.shaping.potential_gamma is not None:
                raise ValueError(
                    "offpolicy.replay_reward: relevel re-levels a VLM reward under the shaping's "
                    "running calibration (reward.mode=vlm, shaping.mode calibrated or banded, no "
                    f"potential_gamma); this run's reward (reward.mode={self.reward.mode}, "
                    f"shaping.mode={self.shaping.mode}) has none: use stored"
                )
        if self.on_policy and self.ppo.batch_size > self.ppo.n_steps * self.env.n_envs:
            raise ValueError(
                "ppo.batch_size: larger than one rollout (ppo.n_steps x env.n_envs = "
                f"{self.ppo.n_steps * self.env.n_envs})"
            )
        if self.env.max_episode_steps < task.success_streak:
            raise ValueError(
                f"env.max_episode_steps: {self.env.max_episode_steps} is below task {task.name}'s "
                f"success streak ({task.success_streak} steps): no episode could succeed"
            )
        problem = task.check_bins(tuple(self.selector.bins))
        if problem:
            raise ValueError(
                f"selector.bins: {problem} (task {task.name}'s rule: {task.describe_rule()})"
            )
        stages = self.curriculum.stages
        if not stages:
            raise ValueError("curriculum.stages: at least one stage is needed")
        for i, s in enumerate(stages):
            a, b = s.d_range
            if not 0 <= a <= b <= 1:
                raise ValueError(f"curriculum.stages[{i}].d_range: need 0 <= d_min <= d_max <= 1")
            if i and s.difficulty <= stages[i - 1].difficulty:
                raise ValueError(
                    f"curriculum.stages[{i}].difficulty: stages go from easy to hard (ascending "
                    f"difficulty); {s.difficulty} follows {stages[i - 1].difficulty}"
                )
            if i and a < stages[i - 1].d_range[1]:
                raise ValueError(
                    f"curriculum.stages[{i}].d_range: overlaps the previous stage's range "
                    f"(starts at {a} < {stages[i - 1].d_range[1]})"
                )
            if i < len(stages) - 1 and s.threshold is None:
                raise ValueError(
                    f"curriculum.stages[{i}].threshold: only the last stage may be ungated (null)"
                )
        return self

    @property
    def on_policy(self) -> bool:
        """The worker is PPO (``worker.algo: ppo``)."""
        return self.worker.algo == "ppo"

    @property
    def worker_section(self) -> str:
        """The config section of the worker's hyperparameters: ``ppo`` or ``offpolicy``."""
        return "ppo" if self.on_policy else "offpolicy"

    @property
    def steps_per_update(self) -> int:
        """Env steps (all envs) between two updates of the worker: where periodic checkpoints
        land after the step they are due."""
        per_env = self.ppo.n_steps if self.on_policy else self.offpolicy.train_freq
        return per_env * self.env.n_envs

    @property
    def gamma(self) -> float:
        """The worker's discount."""
        return self.ppo.gamma if self.on_policy else self.offpolicy.gamma

    def _check_worker_keys(self) -> None:
        """A key of the other algorithm's section, set away from its default, is a mistake (it
        would be silently ignored): one line naming it."""
        if self.on_policy:
            other, section, own = self.offpolicy, OffPolicyConfig(), "sac/tqc"
            skip: tuple[str, ...] = ()
        else:
            other, section, own = self.ppo, PPOConfig(), "ppo"
            skip = SHARED_PPO_KEYS
        for key in type(other).model_fields:
            if key in skip or getattr(other, key) == getattr(section, key):
                continue
            name = "offpolicy" if self.on_policy else "ppo"
            raise ValueError(
                f"{name}.{key}: a {own} key, set to {getattr(other, key)!r} while worker.algo is "
                f"{self.worker.algo}; set the {self.worker_section} section's keys instead (or "
                f"worker.algo={'sac' if self.on_policy else 'ppo'})"
            )

    def _check_student(self, task) -> None:
        from rmtl.vlm.student_folder import missing_prompts, student_facts

        facts = student_facts(self.vlm.pretrained)
        if facts.task != task.name:
            raise ValueError(
                f"vlm.pretrained: the student in {self.vlm.pretrained} was distilled for task "
                f"{facts.task}, this config's task is {task.name}; distill one for {task.name}"
            )
        sc = self.scorer
        wanted = [*sc.prompts, sc.baseline_prompt, sc.single_prompt]
        if sc.negative_prompt:
            wanted.append(sc.negative_prompt)
        missing = missing_prompts(facts, wanted)
        if missing:
            raise ValueError(
                f"vlm.pretrained: the student in {self.vlm.pretrained} holds no teacher "
                f"embedding of prompt(s) {missing}; distill it with these prompts"
            )
        if self.vlm.backend == "ray":
            raise ValueError(
                "vlm.backend: ray shares an open_clip model between runs; a distilled student "
                "is small and loads in each run: use vlm.backend=local"
            )

    @property
    def needs_vlm(self) -> bool:
        return self.reward.mode == "vlm"

    @property
    def distilled(self) -> bool:
        """The reward's VLM is a distilled student (``rmtl distill``): labelled DISTILLED."""
        return self.needs_vlm and self.vlm.is_student

    @property
    def reward_tag(self) -> str:
        """The mark every table, plot title and eval line puts after this run's name: a student
        of a PRIVILEGED teacher reads only pixels but learned from simulator state, so it is
        marked as both; a privileged reward (oracle, surrogate) as PRIVILEGED; else none."""
        if self.distilled:
            return (
                " [DISTILLED reward, PRIVILEGED teacher]"
                if self.privileged
                else " [DISTILLED reward]"
            )
        return " [PRIVILEGED reward]" if self.privileged else ""

    @property
    def n_phases(self) -> int:
        """Number of micro-tasks of the task (one target prompt each)."""
        return self.task_spec.n_phases

    def camera_specs(self):
        """The configured views as :class:`rmtl.envs.cameras.CameraSpec`, in order."""
        from rmtl.tasks.vocab import CameraSpec

        task = self.task_spec
        bank = dict(task.cameras)
        for name, c in self.render.extra_cameras.items():
            lookat = tuple(c.lookat) if c.lookat is not None else tuple(task.lookat)
            bank[name] = CameraSpec(name, c.azimuth, c.elevation, c.distance, lookat)
        return [bank[v] for v in self.render.views]

    def curriculum_stages(self):
        from rmtl.tasks.vocab import CurriculumStage

        return [
            CurriculumStage(s.difficulty, s.d_range[0], s.d_range[1], s.threshold, s.min_episodes)
            for s in self.curriculum.stages
        ]
