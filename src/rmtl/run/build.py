"""Factories from a :class:`~rmtl.config.schema.Config` to the objects of a run.

Order matters in one place: the VLM is built before the envs, because with
``render.resolution: model`` the envs render at the VLM's input size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rmtl.config.schema import Config


def make_embedder(cfg: Config):
    import torch

    if cfg.vlm.is_surrogate:
        from rmtl.vlm.surrogate import SurrogateVLM

        return SurrogateVLM(cfg.vlm.surrogate, cfg.scorer, cfg.run.seed, task=cfg.task_spec)

    if cfg.vlm.is_simulated:  # a timing stand-in: latency, no model
        from rmtl.vlm.simulated import SimulatedEmbedder

        sim = cfg.vlm.simulated
        return SimulatedEmbedder(
            sim.latency_s, sim.images, sim.image_size, sim.dim, seed=cfg.run.seed
        )

    if (
        cfg.vlm.is_student
    ):  # a distilled student folder (rmtl distill): pixels in, teacher space out
        from rmtl.vlm.student import StudentEmbedder

        return StudentEmbedder(
            cfg.vlm.pretrained, device=cfg.vlm.device, precision=cfg.vlm.precision
        )

    if cfg.vlm.backend == "ray":  # one model per node/GPU, shared with the other runs there
        from rmtl.vlm.shared import RayEmbedder

        return RayEmbedder(cfg.vlm, cfg.run.seed)

    from rmtl.vlm.embedder import OpenClipEmbedder

    # Random weights (smoke runs) are drawn from run.seed, in a forked RNG: the same run -- and
    # its resume -- always scores with the same random VLM, and the global RNG is untouched.
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.run.seed)
        return OpenClipEmbedder(
            cfg.vlm.model,
            cfg.vlm.pretrained,
            device=cfg.vlm.device,
            precision=cfg.vlm.precision,
            image_size=cfg.vlm.image_size,
        )


def make_reward_model(
    cfg: Config, embedder, *, single: bool | None = None, alpha: float | None = None
):
    """The training reward's scorer over ``embedder``: the config's prompts (``single``: the single
    prompt instead of one per micro-task; None: as ``scorer.mode`` says), baseline, ``alpha``
    (None: the config's) and negative prompt. The reward report re-scores its variants through
    this same constructor."""
    from rmtl.vlm.reward_model import VLMRewardModel

    sc = cfg.scorer
    single = sc.mode == "single_prompt" if single is None else single
    targets = [sc.single_prompt] if single else list(sc.prompts)
    return VLMRewardModel(
        embedder,
        targets,
        sc.baseline_prompt,
        sc.alpha if alpha is None else alpha,
        batch_size=cfg.vlm.batch_size,
        negative_prompt=sc.negative_prompt,
        negative_weight=sc.negative_weight,
        views=list(cfg.render.views),
    )


def make_term(cfg: Config, reward_model=None):
    from rmtl.rewards import terms

    mode = cfg.reward.mode
    task = cfg.task_spec
    if mode == "vlm":
        if reward_model is None:
            raise ValueError("the vlm reward needs a reward model")
        render = cfg.vlm.surrogate.render if cfg.vlm.is_surrogate else True
        return terms.VLMTerm(
            reward_model,
            single_prompt=cfg.scorer.mode == "single_prompt",
            render=render,
            n_phases=task.n_phases,
        )
    return {"dense": terms.DenseTerm, "sparse": terms.SparseTerm, "oracle": terms.OracleTerm}[mode](
        task
    )


def make_selector(cfg: Config):
    """The config's selector: the task's rule, or a (fresh) learned manager."""
    sel = cfg.selector
    if sel.kind == "manager":
        from rmtl.phases.manager import ManagerSelector

        return ManagerSelector(
            cfg.task_spec, sel.hidden, sel.hold, sel.epsilon, seed=cfg.run.seed, bins=sel.bins
        )
    from rmtl.phases.rule import RuleSelector

    return RuleSelector(cfg.task_spec, sel.bins)


def render_resolution(cfg: Config, embedder=None) -> int:
    res = cfg.render.resolution
    if res == "model":
        if embedder is None:
            return 224
        return embedder.input_size
    return int(res)


def env_kwargs(cfg: Config, resolution: int, with_frames: bool, difficulty=(1.0, 1.0)) -> dict:
    return {
        "task": cfg.task_spec,
        "cameras": cfg.camera_specs() if with_frames else [],
        "resolution": resolution,
        "visual_domain": cfg.env.visual_domain,
        "phases": cfg.env.phases,
        "difficulty_range": tuple(difficulty),
        "max_episode_steps": cfg.env.max_episode_steps,
    }


@dataclass
class EnvStack:
    """The training env and the pieces of it that callbacks and checkpoints need."""

    venv: Any  # outermost (VecNormalize or RewardMonitor)
    reward: Any  # VecRewardWrapper (its .phaser is the VecPhaseWrapper)
    normalize: Any | None  # VecNormalize or None
    monitor: Any = None  # RewardMonitor


def build_env_stack(
    cfg: Config,
    n_envs: int,
    seed: int,
    term,
    resolution: int,
    difficulty=(1.0, 1.0),
    training: bool = True,
    vec_kind: str | None = None,
    selector=None,
) -> EnvStack:
    """``vec env -> VecPhaseWrapper -> VecRewardWrapper -> RewardMonitor -> VecNormalize(obs)``.

    ``selector`` defaults to the config's (:func:`make_selector`). A training stack of a VLM
    reward scores in the background (``vlm.overlap``); env worker processes render into a shared
    frame ring (``render.transport: shared``)."""
    from stable_baselines3.common.vec_env import VecNormalize

    from rmtl.envs.make import make_vec_env, uses_subprocesses
    from rmtl.phases.vec_phase import VecPhaseWrapper
    from rmtl.rewards.vec_reward import RewardMonitor, VecRewardWrapper

    kind = vec_kind or cfg.env.vec_env
    overlap = training and cfg.needs_vlm and cfg.vlm.overlap
    ring = None
    if term.needs_frames and cfg.render.transport == "shared" and uses_subprocesses(kind, n_envs):
        from rmtl.envs.frames import FrameRing

        views = len(cfg.camera_specs())
        ring = FrameRing(n_envs, views, resolution, resolution, slots=cfg.vlm.overlap_depth + 2)
    try:
        kw = env_kwargs(cfg, resolution, term.needs_frames, difficulty)
        if uses_subprocesses(kind, n_envs):
            from rmtl.tasks import portable

            kw["task"] = portable(kw["task"])  # a user's task file: the worker imports it too
        base = make_vec_env(n_envs, seed, kind=kind, frame_ring=ring, **kw)
        if ring is not None:
            base.get_attr("render_seconds")  # a round trip: every env is built, the ring mapped
            ring.seal()
    except BaseException:
        if ring is not None:
            ring.close()
        raise
    phaser = VecPhaseWrapper(
        base,
        selector if selector is not None else make_selector(cfg),
        cfg.selector.bins,
        task=cfg.task_spec,
    )
    reward = VecRewardWrapper(
        phaser,
        term,
        shaping=cfg.shaping,
        success_bonus=cfg.reward.success_bonus,
        rule_reward=cfg.selector.kind == "manager" and cfg.selector.segment_return == "rule_reward",
        overlap=overlap,
        overlap_depth=cfg.vlm.overlap_depth,
        frame_ring=ring,
    )
    venv = monitor = RewardMonitor(reward, info_keywords=("rmtl/success",))
    norm = None
    if cfg.ppo.normalize_obs:
        from rmtl.envs.fetch import PHASE_KEY

        # every entry the task's env observes; not the micro-task one-hot rmtl adds (0/1 already)
        keys = [k for k in base.observation_space.spaces if k != PHASE_KEY]
        norm = VecNormalize(
            venv, training=training, norm_obs=True, norm_reward=False, norm_obs_keys=keys
        )
        venv = norm
    return EnvStack(venv=venv, reward=reward, normalize=norm, monitor=monitor)


def lr_schedule(lr: float, schedule: str):
    """SB3's ``learning_rate`` argument: the rate, or its linear anneal to 0 over the run."""
    if schedule == "linear":
        return lambda progress: lr * progress
    return lr


def ppo_schedules(cfg: Config) -> dict:
    return {"learning_rate": lr_schedule(cfg.ppo.learning_rate, cfg.ppo.lr_schedule)}


def make_model(cfg: Config, venv, device: str | None = None, reward=None, eval_shell=False):
    """The run's worker (``worker.algo``): PPO, SAC or TQC, from its config. ``eval_shell``: a
    model only to act with (an off-policy one gets a one-row replay buffer)."""
    if cfg.on_policy:
        return make_ppo(cfg, venv, device=device, reward=reward)
    return make_offpolicy(
        cfg, venv, device=device, reward=reward, buffer_size=1 if eval_shell else None
    )


def make_ppo(cfg: Config, venv, device: str | None = None, reward=None):
    """The run's SB3 PPO from its config (new runs, and the shell a checkpoint's weights fill).

    ``reward``: the stack's reward wrapper; when it scores in the background, PPO's rollout
    buffer makes every reward final before computing returns (:mod:`rmtl.rewards.buffer`)."""
    from stable_baselines3 import PPO

    from rmtl.rewards.buffer import DeferredRewardBuffer, attach

    p = cfg.ppo
    deferred = reward is not None and reward.overlapped
    model = PPO(
        "MultiInputPolicy",
        venv,
        n_steps=p.n_steps,
        batch_size=p.batch_size,
        n_epochs=p.n_epochs,
        gamma=p.gamma,
        gae_lambda=p.gae_lambda,
        clip_range=p.clip_range,
        ent_coef=p.ent_coef,
        vf_coef=p.vf_coef,
        max_grad_norm=p.max_grad_norm,
        target_kl=p.target_kl,
        policy_kwargs={"net_arch": {"pi": list(p.net_arch), "vf": list(p.net_arch)}},
        seed=cfg.run.seed,
        device=device or p.device,
        verbose=0,
        rollout_buffer_class=DeferredRewardBuffer if deferred else None,
        **ppo_schedules(cfg),
    )
    if deferred:
        attach(model, reward)
    return model


def make_offpolicy(cfg: Config, venv, device: str | None = None, reward=None, buffer_size=None):
    """The run's SAC (Stable-Baselines3) or TQC (sb3-contrib) from ``offpolicy``.

    The replay buffer is always :class:`~rmtl.rewards.buffer.DeferredReplayBuffer` (a plain
    ``DictReplayBuffer`` unless the reward scores in the background); ``buffer_size`` overrides
    the config's (evaluation shells need none)."""
    from stable_baselines3 import SAC

    from rmtl.rewards.buffer import DeferredReplayBuffer, attach

    o = cfg.offpolicy
    kwargs: dict = {}
    policy_kwargs: dict = {"net_arch": list(o.net_arch), "n_critics": o.n_critics}
    if cfg.worker.algo == "tqc":
        from sb3_contrib import TQC  # a dependency of rmtl

        algo = TQC
        policy_kwargs["n_quantiles"] = o.n_quantiles
        kwargs["top_quantiles_to_drop_per_net"] = o.top_quantiles_to_drop_per_net
    else:
        algo = SAC
    model = algo(
        "MultiInputPolicy",
        venv,
        learning_rate=lr_schedule(o.learning_rate, o.lr_schedule),
        buffer_size=o.buffer_size if buffer_size is None else buffer_size,
        learning_starts=o.learning_starts,
        batch_size=o.batch_size,
        tau=o.tau,
        gamma=o.gamma,
        train_freq=(o.train_freq, "step"),
        gradient_steps=o.gradient_steps,
        ent_coef=o.ent_coef,
        replay_buffer_class=DeferredReplayBuffer,
        policy_kwargs=policy_kwargs,
        seed=cfg.run.seed,
        device=device or cfg.ppo.device,
        verbose=0,
        **kwargs,
    )
    if reward is not None and reward.overlapped:
        attach(model, reward)
    if reward is not None and o.replay_reward == "relevel" and buffer_size is None:
        model.replay_buffer.keep_relevel_records(reward)
    return model


def spaces_env(cfg: Config):
    """A one-env vec env with the run's observation/action spaces (no rendering), to build a
    policy for evaluation."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rmtl.envs.make import make_env

    kwargs = env_kwargs(cfg, 16, with_frames=False)
    return DummyVecEnv([lambda: make_env(**kwargs)])


def check_gl(cfg: Config) -> None:
    """Fail early, in one line, if the configured views cannot be rendered here."""
    from rmtl.envs.cameras import MultiViewRenderer, ensure_gl_backend

    ensure_gl_backend()
    import mujoco

    xml = "<mujoco><worldbody><geom size='1' type='sphere'/></worldbody></mujoco>"
    model = mujoco.MjModel.from_xml_string(xml)
    # Raises RenderError (one line, with the fix) when no GL context can be made.
    MultiViewRenderer(model, mujoco.MjData(model), cfg.camera_specs()[:1], 16, 16).close()
