"""Stage 2: a learned micro-task manager over a Stage-1 worker.

``rmtl train stage2 --worker RUN_OR_CHECKPOINT`` starts from a Stage-1 checkpoint: the worker's
policy and value weights and its observation normaliser (frozen from here on: the actor was
trained on those statistics). The manager (:mod:`rmtl.phases.manager`) replaces the distance
rule as the :class:`~rmtl.phases.base.Selector` of the same env stack, so its choice drives the
worker's phase one-hot and the prompt that scores the step.

1. BC warm start: the worker runs ``bc_episodes`` episodes guided by the rule (held for H steps),
   at the curriculum's last stage; the manager is fitted to the rule's labels at decision states
   (``bc_updates`` cross-entropy steps).
2. Online: every PPO rollout feeds per-env segments; at the rollout's end one REINFORCE step on
   the manager (z-scored segment returns, entropy bonus, KL to the rule), then PPO trains the
   worker as in Stage 1 -- with its actor frozen (parameters untouched, critic trainable at
   ``ppo.learning_rate``) for ``stage2.freeze_steps`` env steps, then everything at
   ``stage2.finetune_lr``.

Over an off-policy (SAC/TQC) worker the worker stays frozen for the whole run
(:func:`frozen_offpolicy_worker`): it acts with its own stochastic policy and takes no gradient
step, and the manager's REINFORCE step comes every ``stage2.update_every`` steps of each env.
Fine-tuning it is refused in one line.

Everything reuses Stage 1's run machinery (run directory, lock, metrics, periodic evaluation
with the greedy manager, checkpoints, signals, exact ``--resume``); Stage 2 adds the manager,
its optimiser, the open segments, the BC data and the freeze state to every checkpoint.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from rmtl.config.load import (
    apply_overrides,
    config_from_dict,
    load_run_config,
    read_yaml_with_extends,
    resolve_preset,
)
from rmtl.config.schema import Config
from rmtl.errors import RmtlError
from rmtl.phases.manager import ManagerLearner, SegmentTracker, ValueBaseline, behaviour_clone
from rmtl.run import checkpoint as ck
from rmtl.run.logs import say
from rmtl.train.stage1 import Stage1Trainer

# What Stage 2 takes from the worker's run (the reward and the worker's shape) and what from the
# Stage-2 preset (the manager, the run).
WORKER_KEYS = (
    "task",
    "privileged",
    "env",
    "render",
    "vlm",
    "scorer",
    "shaping",
    "reward",
    "ppo",
    "worker",
    "offpolicy",
)
STAGE2_KEYS = ("preset", "selector", "stage2", "curriculum", "run", "eval")


def _say(msg: str) -> None:
    say(f"rmtl: {msg}")


def stage2_preset_for(worker_preset: str) -> str:
    """The Stage-2 preset made for a worker's preset (``stage2`` if none is)."""
    name = {"paper/stage1_rmtl": "paper/stage2_rmtl"}.get(worker_preset, f"stage2/{worker_preset}")
    try:
        resolve_preset(name)
        return name
    except RmtlError:
        return "stage2"


def _hold_worker(worker) -> tuple[Path, Path]:
    """The worker's run directory and checkpoint, held for reading (a shared lock until the
    process ends): a worker still training does not rotate it away before Stage 2 has loaded it.
    A run directory whose newest checkpoint vanishes between listing and locking falls back to
    the next newest; a named checkpoint (``RUN@STEP``, a folder) that vanishes is one line."""
    for _attempt in range(5):
        try:
            run_dir, ckpt = ck.resolve_checkpoint(ck.at_step(worker), warn=_say)
        except RmtlError as exc:
            raise RmtlError(f"--worker {exc}") from None
        if ck.hold_for_reading(ckpt):
            return run_dir, ckpt
        named = ck.split_at_step(worker)[1] is not None or Path(worker).resolve() == ckpt.resolve()
        if named:  # that very checkpoint is gone: no other one is what was asked for
            break
    raise RmtlError(
        f"--worker {worker}: its checkpoint was removed while being read (the worker's run "
        "rotates checkpoints); give the run directory or a checkpoint it keeps"
    )


def stage2_config(preset: str, worker, overrides: list[str]) -> tuple[Config, Path]:
    """The Stage-2 config: the worker run's reward and shapes + the Stage-2 preset + ``--set``.

    ``worker`` is a run directory (its newest intact checkpoint), ``RUN@STEP`` (the checkpoint
    at that env step, e.g. ``RUN@560k``) or a checkpoint folder. ``preset`` ``stage2`` picks the
    preset made for the worker's preset (``stage2/oracle``, ``stage2/surrogate``,
    ``paper/stage2_rmtl``), else the generic ``stage2``.
    """
    base, _ = ck.split_at_step(worker)
    if not base.exists():
        raise RmtlError(f"--worker {base}: no such run directory or checkpoint")
    run_dir, ckpt = _hold_worker(worker)
    wdata = read_yaml_with_extends(run_dir / "config.yaml")
    wcfg = load_run_config(run_dir)  # an unknown task of the user's own: one line naming it
    if wcfg.selector.kind != "rule":
        raise RmtlError(f"--worker {worker}: a Stage-2 run; give a Stage-1 (rule) worker")
    if not wcfg.env.phases:
        raise RmtlError(
            f"--worker {worker}: this worker has no phase one-hot input (env.phases=false), "
            "so a manager cannot drive it"
        )
    auto = preset == "stage2"
    if auto:
        preset = stage2_preset_for(wcfg.preset)
    path = resolve_preset(preset)
    pdata = read_yaml_with_extends(path)
    pdata.setdefault("preset", preset)
    from rmtl.tasks import DEFAULT_TASK

    wtask, ptask = wcfg.task, pdata.get("task", DEFAULT_TASK)
    if ptask != wtask and auto:
        # no Stage-2 preset was made for this task: the one picked for the worker's preset takes
        # the worker's task (the task-dependent keys -- rule bins, curriculum stages -- it leaves
        # unset, so they come from that task)
        _say(f"Stage 2 of a {wtask} worker with {preset}'s settings on task {wtask}")
        ptask = pdata["task"] = wtask
    if ptask != wtask:
        raise RmtlError(
            f"--worker {worker}: a {wtask} worker; the Stage-2 preset {preset} is for task "
            f"{ptask} (its rule and curriculum are that task's): give a Stage-2 preset of "
            f"{wtask}, e.g. a YAML of the two lines 'extends: stage2' and 'task: {wtask}', "
            "or the default (no preset) to take the worker's task"
        )
    data = {k: wdata[k] for k in WORKER_KEYS if k in wdata}
    data.update({k: pdata[k] for k in STAGE2_KEYS if k in pdata})
    data.setdefault("selector", {"kind": "manager"})
    data.setdefault("stage2", {})
    data["stage2"]["worker"] = str(Path(ckpt).resolve())
    staircase = choice_dependent_reward(wcfg)
    named = {o.split("=", 1)[0].strip() for o in overrides}
    neutral = {"segment_return": "rule_reward", "baseline": "value"}
    neutral = {k: v for k, v in neutral.items() if f"selector.{k}" not in named}
    if staircase and neutral:
        # the default over a staircase worker: the return and baseline that neutralise its hazard
        # (said once the worker has loaded: warn_of_choice_dependent_returns)
        data["selector"] = {**data["selector"], **neutral}
    if not wcfg.on_policy:
        data = frozen_offpolicy_worker(data, wcfg, overrides, named)
    data = apply_overrides(data, overrides)
    cfg = config_from_dict(data)
    if cfg.selector.kind != "manager":
        raise RmtlError(f"{preset}: not a Stage-2 preset (selector.kind is {cfg.selector.kind})")
    return cfg, ckpt


def frozen_offpolicy_worker(data: dict, wcfg: Config, overrides: list[str], named: set) -> dict:
    """Stage 2 over an off-policy (SAC/TQC) worker: the worker frozen for the whole run -- no
    gradient step (``offpolicy.gradient_steps: 0``), its own actions from the first step
    (``learning_starts: 0``; SAC acts at random before it), a replay buffer of two manager
    updates (nothing samples it) -- and ``stage2.freeze_steps`` the run's budget. Fine-tuning
    asked for (a ``stage2.freeze_steps`` below the budget, gradient steps) is one line."""
    for key in ("offpolicy.gradient_steps", "offpolicy.learning_starts"):
        if key in named:
            raise RmtlError(
                f"{key}: Stage 2 over a {wcfg.worker.algo} worker keeps the worker frozen and "
                "sets it (fine-tuning an off-policy worker under the manager is not implemented: "
                "its replay buffer would mix the rule's transitions with the manager's, and its "
                "critic never saw the manager's choices); use a PPO worker to fine-tune"
            )
    from rmtl.config.schema import EnvConfig, RunConfig, Stage2Config

    probe = apply_overrides(data, overrides)  # (a copy) the budget and cadence as they will be
    total = int(probe.get("run", {}).get("total_steps", RunConfig().total_steps))
    s2 = {**Stage2Config().model_dump(), **(probe.get("stage2") or {})}
    n_envs = int(probe.get("env", {}).get("n_envs", EnvConfig().n_envs))
    if "stage2.freeze_steps" in named and int(s2["freeze_steps"]) < total:
        raise RmtlError(
            f"stage2.freeze_steps: {s2['freeze_steps']} is below run.total_steps {total}, "
            f"which asks to fine-tune the {wcfg.worker.algo} worker: not implemented (its replay "
            "buffer would mix the rule's transitions with the manager's, and its critic never saw "
            "the manager's choices); leave stage2.freeze_steps unset (frozen throughout) or use "
            "a PPO worker"
        )
    every = int(s2["update_every"]) * n_envs
    data["offpolicy"] = {
        **data.get("offpolicy", {}),
        "gradient_steps": 0,
        "learning_starts": 0,
        "buffer_size": 2 * every,
    }
    data["stage2"] = {**data["stage2"], "freeze_steps": total}
    return data


class Stage2Callback(BaseCallback):
    """Segments each step; at each rollout's end the manager's REINFORCE step, its statistics
    into the metrics row, and the worker's unfreeze once ``freeze_steps`` are reached."""

    def __init__(self, trainer: Stage2Trainer):
        super().__init__()
        self.t = trainer
        self._on_rule: list[np.ndarray] = []  # per step, per env: acted micro-task == the rule's

    @property
    def _choice(self) -> list[int]:  # the window's decisions (in checkpoints: Trainer.window)
        return self.t.window["choice"]

    @property
    def _rule(self) -> list[int]:  # the rule's label at each of them
        return self.t.window["rule"]

    def _reset(self):
        self._choice.clear()
        self._rule.clear()
        self._on_rule = []

    def _on_training_start(self) -> None:
        # segment returns sum final rewards: the reward wrapper feeds the tracker (in step order)
        self.t.stack.reward.listeners.append(self.t.tracker.step)

    def _on_training_end(self) -> None:
        listeners = self.t.stack.reward.listeners
        if self.t.tracker.step in listeners:
            listeners.remove(self.t.tracker.step)

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        self._on_rule.append(np.array([i["rmtl/phase"] == i["rmtl/rule_phase"] for i in infos]))
        for info in infos:
            if info.get("rmtl/decision"):
                self._choice.append(info["rmtl/phase"])
                self._rule.append(info["rmtl/rule_phase"])
        return True

    def _on_rollout_end(self) -> None:
        t = self.t
        if not t.cfg.on_policy:
            # an off-policy worker's "rollout" is train_freq steps: the manager updates every
            # stage2.update_every steps of each env instead, on final rewards (the scorer
            # drained), and the replay buffer, which nothing samples, is settled
            every = t.cfg.stage2.update_every * t.cfg.env.n_envs
            if self.num_timesteps - t.window["last_update"] < every:
                return
            t.window["last_update"] = int(self.num_timesteps)
            t.stack.reward.drain()
            t.model.replay_buffer.finalize_rewards()
        # PPO's update after this rollout is frozen while it trains on the first freeze_steps
        elif t.frozen and self.num_timesteps > t.cfg.stage2.freeze_steps:
            t.set_frozen(False)
            say(
                f"rmtl train: worker actor unfrozen at {self.num_timesteps} env steps "
                f"(lr {t.cfg.stage2.finetune_lr:g})"
            )
        stats = t.learner.update(t.tracker.close_all())
        c, r = np.array(self._choice), np.array(self._rule)
        # positions in the chain, no task's meaning: "far" is where the rule says the chain's
        # first micro-task (the Fetch chains': approach, far from the cube; the kitchen's: the
        # microwave, nothing done yet)
        far = r == 0
        last = t.manager.n_phases - 1
        t.metrics_extra = {
            "manager_entropy": stats.get("entropy"),
            "manager_kl_to_rule": stats.get("kl_to_rule"),
            "manager_pg_loss": stats.get("pg_loss"),
            "manager_segments": stats.get("segments", 0),
            "segment_return_mean": stats.get("segment_return_mean"),
            "segment_return_std": stats.get("segment_return_std"),
            # training decisions (epsilon-greedy): share equal to the rule's label
            "manager_agreement": float(np.mean(c == r)) if len(c) else None,
            # the hazard of a reward that pays later micro-tasks more (a staircase): a micro-task
            # later than the rule's, anywhere in the chain (on every task)
            "manager_later_than_rule": float(np.mean(c > r)) if len(c) else None,
            # ... where the rule says the first
            "manager_later_when_far": float(np.mean(c[far] > 0)) if far.any() else None,
            # ... and the last one (the lift task's grasp; the name is kept for its old logs)
            "manager_grasp_when_far": float(np.mean(c[far] == last)) if far.any() else None,
            "worker_frozen": int(t.frozen),  # for the PPO update after this rollout
            **t.worker_drift(np.array(self._on_rule)),
        }
        if t.learner.baseline is not None:
            t.metrics_extra["manager_baseline_mse"] = stats.get("baseline_mse")
            t.metrics_extra["manager_baseline_explained_variance"] = stats.get(
                "baseline_explained_variance"
            )
        self._reset()


def choice_dependent_reward(cfg) -> str | None:
    """Why the worker's reward pays a later micro-task more for the same state, if it does: the
    oracle's fixed bands, or ``banded`` shaping of a micro-task VLM reward (a staircase in
    micro-task order). None for rewards whose level does not step with the micro-task."""
    if cfg.reward.mode == "oracle":
        return "reward.mode=oracle, fixed bands in micro-task order"
    vlm = cfg.reward.mode == "vlm" and cfg.scorer.mode == "micro_task"
    return "shaping.mode=banded" if vlm and cfg.shaping.mode == "banded" else None


class Stage2Trainer(Stage1Trainer):
    """One Stage-2 run (see the module docstring)."""

    RUN_LOGS = (*Stage1Trainer.RUN_LOGS, "stage2_bc.json")

    frozen = False
    bc: dict | None = None
    # the manager's current update window: its decisions, the rule's labels and (off-policy,
    # where a checkpoint may fall inside a window) the env step of the last update
    window: dict
    # the selector is the config's (selector.kind: manager): Stage1Trainer.make_selector

    def actor_parameters(self) -> list:
        """The worker's actor: features, policy net, action net, log std (off-policy: the
        actor network, whose features extractor is its own)."""
        if not self.cfg.on_policy:
            return list(self.model.actor.parameters())
        p = self.model.policy
        params = list(p.mlp_extractor.policy_net.parameters()) + list(p.action_net.parameters())
        params.append(p.log_std)
        if not p.share_features_extractor:
            params += list(p.pi_features_extractor.parameters())
        return params

    def set_frozen(self, frozen: bool) -> None:
        for q in self.actor_parameters():
            q.requires_grad_(not frozen)
        self.frozen = bool(frozen)

    reference = None  # the Stage-1 worker's policy as loaded (the drift's reference)

    def worker_drift(self, on_rule: np.ndarray) -> dict[str, float | None]:
        """How far fine-tuning has moved the worker: the mean KL(worker now || Stage-1 worker)
        of the action distributions on this rollout's observations, split into the steps whose
        micro-task was the rule's and the others (the manager's other choices and exploration).
        0 while the actor is frozen; None where a split has no steps (or no reference)."""
        out = {"worker_kl_to_stage1_on_rule": None, "worker_kl_to_stage1_off_rule": None}
        if self.reference is None:  # (an off-policy worker: frozen, no reference kept)
            return out
        buf = self.model.rollout_buffer
        if on_rule.shape != (buf.buffer_size, buf.n_envs):
            return out
        import torch

        obs = buf.observations
        # (steps, envs, ...) during collection; SB3's update flattens it env-major in place
        flat_dims = 1 if buf.generator_ready else 2
        mask = (on_rule.T if buf.generator_ready else on_rule).reshape(-1)

        def flat_of(v):
            return torch.as_tensor(v.reshape(-1, *v.shape[flat_dims:]))

        flat = {k: flat_of(v) for k, v in obs.items()} if isinstance(obs, dict) else flat_of(obs)
        with torch.no_grad():
            now = self.model.policy.get_distribution(flat).distribution
            ref = self.reference.get_distribution(flat).distribution
            kl = torch.distributions.kl_divergence(now, ref).sum(-1).cpu().numpy()
        for key, sel in (("on_rule", mask), ("off_rule", ~mask)):
            if sel.any():
                out[f"worker_kl_to_stage1_{key}"] = float(kl[sel].mean())
        return out

    def _keep_reference(self, state: dict | None = None) -> None:
        import copy

        self.reference = copy.deepcopy(self.model.policy)
        if state is not None:
            self.reference.load_state_dict(state)
        self.reference.requires_grad_(False)
        self.reference.set_training_mode(False)

    def _learning_rate(self, _progress: float) -> float:
        """The worker's learning rate for the PPO update about to run (read by SB3 before each
        update, after the rollout: ``num_timesteps`` counts it)."""
        s2 = self.cfg.stage2
        if self.frozen:
            return self.cfg.ppo.learning_rate
        if s2.finetune_schedule == "constant":
            return s2.finetune_lr
        total, start = self.cfg.run.total_steps, s2.freeze_steps
        left = (total - self.model.num_timesteps) / max(total - start, 1)
        return s2.finetune_lr * min(1.0, max(0.0, left))

    def setup_extra(self, ckpt: Path | None, state: dict) -> None:
        cfg = self.cfg
        m = cfg.selector
        self.manager = self.stack.reward.selector
        baseline = None
        if m.baseline == "value":
            baseline = ValueBaseline(
                m.hidden,
                m.learning_rate,
                m.baseline_updates,
                cfg.run.seed,
                obs_dim=self.manager.obs_dim,
            )
        self.learner = ManagerLearner(
            self.manager, m.learning_rate, m.entropy_coef, m.kl_coef, baseline
        )
        self.tracker = SegmentTracker(cfg.env.n_envs, m.segment_return)
        self.window = {"last_update": 0, "choice": [], "rule": []}
        if cfg.on_policy:  # an off-policy worker stays frozen: it takes no gradient step
            self.model.lr_schedule = self._learning_rate
        if self.stack.normalize is not None:
            self.stack.normalize.training = False  # the worker's statistics, frozen
        if ckpt is not None:  # resume
            saved = ck.read_tree(ckpt, "stage2")
            if saved is None:
                raise RmtlError(f"{ckpt}: no Stage-2 state (stage2.json) in this checkpoint")
            self.learner.load_state_dict(saved["learner"])
            self.tracker.load_state_dict(saved["tracker"])
            self.bc = saved["bc"]
            if not cfg.on_policy and saved.get("window") is not None:
                # off-policy, a checkpoint may fall inside a manager window (PPO's: at a
                # rollout's start, or a stop whose partial rollout is not trained on)
                w = saved["window"]
                self.window = {
                    "last_update": int(w["last_update"]),
                    "choice": [int(x) for x in np.asarray(w["choice"]).ravel()],
                    "rule": [int(x) for x in np.asarray(w["rule"]).ravel()],
                }
            self.set_frozen(bool(saved["frozen"]))
            if saved.get("reference") is not None:  # checkpoints before the drift metric: none
                self._keep_reference(saved["reference"])
            if self.bc is None:  # stopped in its warm start: the checkpoint holds the RNG of
                self.bc = self.warm_start()  # the warm start's first step, so this is exact
        else:
            self.load_worker(Path(cfg.stage2.worker))
            if cfg.on_policy:  # (an off-policy worker stays frozen: it cannot drift)
                self._keep_reference()
        # after the worker loaded: a refused worker is one line, not a warning and a line
        self.warn_of_choice_dependent_returns()
        if ckpt is None:
            # A signal in the warm start stops it (collection) or lets it finish (the fit, a few
            # seconds) and then saves a checkpoint at env step 0, instead of killing the setup.
            with self.signals_stop():
                self.bc = self.warm_start()
            self.set_frozen(cfg.stage2.freeze_steps > 0)

    def warn_of_choice_dependent_returns(self) -> None:
        """One line each where the manager's return depends on its own choice (docs/method.md,
        Stage 2: the hazard)."""
        m = self.cfg.selector
        if m.segment_return != "reward":
            staircase = choice_dependent_reward(self.cfg)
            if staircase and not getattr(self, "_said_return", False):
                self._said_return = True
                say(
                    f"rmtl: the worker's reward is a staircase in micro-task order ({staircase}): "
                    f"Stage 2 uses selector.segment_return={m.segment_return} with "
                    f"selector.baseline={m.baseline} (over such a worker the default; --set "
                    "selector.segment_return=reward selector.baseline=none is the paper's recipe)"
                )
            return
        if m.baseline == "value":
            say(
                "warning: selector.baseline=value with selector.segment_return=reward: the value "
                "baseline removes the state's credit and leaves the reward's dependence on the "
                "manager's own choice as the signal (on the oracle it drove the manager to later "
                "micro-tasks far from the cube); pair it with segment_return=rule_reward"
            )
        staircase = choice_dependent_reward(self.cfg)
        if staircase:
            say(
                f"warning: the worker's reward ({staircase}) pays a later micro-task more for the "
                "same state, and selector.segment_return=reward (the paper's) pays the manager "
                "that reward: measured, it then chooses later micro-tasks far from the object "
                "(22-45% of the decisions where the rule says approach, against epsilon's "
                "13-15%); selector.segment_return=rule_reward with selector.baseline=value "
                "removes it (docs/method.md, Stage 2)"
            )

    def load_worker(self, wckpt: Path) -> None:
        blob = ck.read_policy(wckpt)
        try:
            self.model.policy.load_state_dict(blob["policy"])
        except RuntimeError as exc:
            first = str(exc).strip().splitlines()[-1].strip()
            raise RmtlError(
                f"--worker {wckpt}: its policy does not fit this run's observation layout ({first})"
            ) from None
        obs_rms, clip = ck.load_obs_rms(wckpt)
        if self.stack.normalize is not None:
            if obs_rms is None:
                raise RmtlError(f"--worker {wckpt}: no observation normaliser (vecnormalize.npz)")
            self.stack.normalize.obs_rms = obs_rms
            # the manager reads the task state: the normaliser's statistics of its entries
            keys = self.cfg.task_spec.state_keys
            mean = np.concatenate([np.asarray(obs_rms[k].mean, dtype=np.float64) for k in keys])
            var = np.concatenate([np.asarray(obs_rms[k].var, dtype=np.float64) for k in keys])
            self.manager.set_normalizer(mean, var, clip)

    def warm_start(self) -> dict:
        """BC: the worker guided by the rule; fit the manager to the rule's labels."""
        import copy

        from rmtl.eval.evaluate import eval_stack

        cfg, m = self.cfg, self.cfg.selector
        if m.bc_episodes == 0 or m.bc_updates == 0:
            return {
                "episodes": 0,
                "states": np.zeros((0, self.manager.obs_dim)),
                "labels": np.zeros(0, np.int64),
            }
        guide = copy.deepcopy(self.manager)
        guide.guide = "rule"
        obs_rms = None if self.stack.normalize is None else self.stack.normalize.obs_rms
        clip = self.stack.normalize.clip_obs if self.stack.normalize is not None else 10.0
        venv, phaser = eval_stack(
            cfg,
            guide,
            obs_rms,
            clip,
            seed=cfg.run.seed + 10_000_000,  # away from the evaluation seeds
            episodes=m.bc_episodes,
            difficulty=None,
            n_envs=cfg.eval.n_envs,
            record=0,
            d_range=self.curriculum.d_range,
        )
        from tqdm import tqdm

        from rmtl.run.logs import bar_interval

        states, labels, finished, successes = [], [], 0, 0
        rng0 = ck.rng_state()  # a stop here resumes from this state (the warm start redone)
        say(f"rmtl train: BC warm start: collecting {m.bc_episodes} rule-guided episodes")
        bar = tqdm(
            total=m.bc_episodes,
            desc="BC episodes",
            unit="ep",
            leave=False,
            mininterval=bar_interval(),
        )
        try:
            obs = venv.reset()
            while finished < m.bc_episodes or len(states) < m.bc_min_segments:
                if self._stop:  # a signal (SIGINT/SIGTERM/SIGHUP) in the collection
                    break
                actions, _ = self.model.predict(obs, deterministic=False)
                obs, _, dones, infos = venv.step(actions)
                for j, info in enumerate(infos):
                    if info["rmtl/decision"]:
                        states.append(info["rmtl/decision_state"])
                        labels.append(info["rmtl/rule_phase"])
                    if dones[j]:
                        finished += 1
                        successes += bool(info.get("rmtl/success", False))
                        bar.update(1)
                if phaser.venv.next_ep > 100 * max(m.bc_episodes, 1):
                    break  # a worker that never finishes episodes: stop collecting
        finally:
            bar.close()
            venv.close()
        if self._stop:
            ck.set_rng_state(rng0)
            _say(
                f"rmtl train: stopped in the BC warm start after {finished} of {m.bc_episodes} "
                "episodes; the checkpoint at env step 0 redoes it on --resume"
            )
            return None
        x, y = np.stack(states), np.asarray(labels, dtype=np.int64)
        acc = behaviour_clone(
            self.manager,
            x,
            y,
            m.bc_updates,
            m.bc_batch_size,
            m.bc_learning_rate,
            seed=cfg.run.seed,
            progress=cfg.run.progress,
        )
        info = {
            "episodes": finished,
            "worker_success": successes / max(finished, 1),
            "decision_states": len(y),
            "label_share": np.bincount(y, minlength=self.manager.n_phases) / max(len(y), 1),
            "accuracy": acc,
        }
        (self.run_dir / "stage2_bc.json").write_text(
            json.dumps(
                {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in info.items()},
                indent=1,
            )
        )
        say(
            f"rmtl train: BC warm start on {len(y)} decision states of {finished} rule-guided "
            f"episodes: accuracy {acc:.3f}"
        )
        return {**info, "states": x, "labels": y}

    def stage_callbacks(self) -> list:
        return [Stage2Callback(self)]

    def checkpoint_trees(self) -> dict:
        return {
            **super().checkpoint_trees(),
            "stage2": {
                "learner": self.learner.state_dict(),
                "tracker": self.tracker.state_dict(),
                "frozen": self.frozen,
                "bc": self.bc,
                "reference": None if self.reference is None else self.reference.state_dict(),
                "window": {
                    "last_update": self.window["last_update"],
                    "choice": np.asarray(self.window["choice"], dtype=np.int64),
                    "rule": np.asarray(self.window["rule"], dtype=np.int64),
                },
            },
        }
