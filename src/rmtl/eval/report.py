"""``rmtl reward-report``: is this VLM reward learnable? Measured before any training.

The task's scripted expert episodes (known phases), its failure variants (lift: closing beside the
cube, or dropping it) from the same start states, and the expert episodes played backwards go
through the training reward path: the same env and renderer, the task's rule choosing the active
micro-task on the state acted in, the
same embedder (frames rendered inside ``step``; the surrogate embeds state), the projection scorer,
the multi-view mean and the shaping (:class:`~rmtl.rewards.shaping.RewardShaper`). Frames are
rendered and embedded once; every variant (prompt set, views, alpha, shaping mode) re-scores the
stored embeddings. Metrics: ``docs/reward_report.md``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rmtl.errors import RmtlError
from rmtl.eval import quality as q
from rmtl.eval.plots import legend_outside

ALPHAS = tuple(round(0.1 * i, 1) for i in range(11))


@dataclass
class Episode:
    """One recorded episode: per step ``t`` (1..T), the state after it and what scored it."""

    kind: str  # expert | failed | reversed
    seed: int
    states: np.ndarray  # (T, S) resulting task states
    phases: np.ndarray  # (T,) active micro-task (rule on the state acted in)
    progress: np.ndarray  # (T, K) privileged progress of every micro-task, resulting state
    embeddings: np.ndarray  # (T, V, D)
    success: bool
    dense: np.ndarray  # (T,) the task's dense distance (lift: gripper-object distance)
    features: dict[str, np.ndarray]  # label -> (T,): what the state sweep bins by
    frames: np.ndarray | None = None  # (T, V, H, W, 3), kept only to save the episode

    @property
    def active_progress(self) -> np.ndarray:
        return self.progress[np.arange(len(self.phases)), self.phases]

    def reversed(self, selector=None) -> Episode:
        """The same frames in reverse order; the rule re-picks the micro-task on each previous
        (reversed) state, exactly as it would for an episode played backwards (without a
        selector -- recorded episodes have no states -- each frame keeps its own label)."""
        states = self.states[::-1].copy()
        before = np.concatenate([states[:1], states[:-1]])
        return Episode(
            "reversed",
            self.seed,
            states,
            self.phases[::-1].copy()
            if selector is None
            else selector.peek(before, np.zeros(len(before), dtype=np.int64)),
            self.progress[::-1].copy(),
            self.embeddings[::-1].copy(),
            False,
            self.dense[::-1].copy(),
            {k: v[::-1].copy() for k, v in self.features.items()},
            None if self.frames is None else self.frames[::-1].copy(),
        )


def policy_actor(run, cfg):
    """The deterministic actions of a trained Stage-1 run's policy (``run``: a run directory,
    ``RUN@STEP`` or a checkpoint) on one env's dict observation, and its checkpoint: the report's
    "expert" episodes become that policy's rollouts, so the reward is judged on the states an RL
    policy visits (off the scripted distribution a student was distilled on).

    Raises:
        RmtlError: a run of another task, a Stage-2 run, or one whose observation differs from
            the report config's (``env.phases``).
    """
    from rmtl.eval.evaluate import normalize_obs
    from rmtl.run.checkpoint import at_step, load_checkpoint_for_eval, load_obs_rms

    rcfg, model, obs_rms, ckpt = load_checkpoint_for_eval(at_step(run))
    if rcfg.task != cfg.task:
        raise RmtlError(f"--policy {run}: a {rcfg.task} run; this report is on task {cfg.task}")
    if rcfg.selector.kind != "rule":
        raise RmtlError(f"--policy {run}: a Stage-2 run; give a Stage-1 (rule) run")
    if rcfg.env.phases != cfg.env.phases:
        raise RmtlError(
            f"--policy {run}: its policy {'sees' if rcfg.env.phases else 'does not see'} the "
            f"micro-task one-hot; set env.phases={str(rcfg.env.phases).lower()} for the report"
        )
    clip = load_obs_rms(ckpt)[1]

    def act(obs):
        return model.predict(normalize_obs(obs, obs_rms, clip), deterministic=True)[0]

    return act, ckpt


def record_episodes(
    cfg,
    reward_model,
    n: int,
    seed: int,
    difficulty: float,
    progress_bar=True,
    keep_frames=False,
    policy=None,
):
    """Roll out ``n`` expert and ``n`` failed scripted episodes and embed them (once); with
    ``keep_frames`` each episode keeps its frames (to save it). ``policy`` (an observation ->
    action callable, :func:`policy_actor`) plays the expert episodes in the scripted expert's
    place, acting on the observation with the rule's micro-task of that step, as in training."""
    from tqdm import tqdm

    from rmtl.envs.make import make_env
    from rmtl.envs.task_env import PHASE_KEY
    from rmtl.phases.rule import RuleSelector
    from rmtl.rewards.terms import StepBatch, gather_facts, oracle_progress
    from rmtl.run.build import env_kwargs, render_resolution

    needs_frames = not reward_model.from_states
    kwargs = env_kwargs(
        cfg,
        render_resolution(cfg, reward_model.embedder),
        needs_frames,
        (difficulty, difficulty),
    )
    task = cfg.task_spec
    task.make_expert("expert")  # a task without a scripted expert says so here, in one line
    if not task.failure_kinds:
        raise RmtlError(f"task {task.name} has no scripted failures (failure_kinds is empty)")
    env = make_env(**kwargs)
    # the report judges the Stage-1 reward path: micro-tasks from the task's rule
    selector = RuleSelector(task, cfg.selector.bins)
    selector.reset(1)
    out: list[Episode] = []
    jobs = [("expert", "expert" if policy is None else "policy", seed + i) for i in range(n)]
    kinds = task.failure_kinds
    jobs += [("failed", kinds[i % len(kinds)], seed + i) for i in range(n)]
    from rmtl.run.logs import bar_interval

    bar = tqdm(
        jobs,
        desc="reward-report",
        unit="ep",
        disable=not progress_bar,
        leave=False,
        mininterval=bar_interval(),
    )
    try:
        for kind, picker_kind, s in bar:
            obs, _ = env.reset(seed=s)
            picker = policy if picker_kind == "policy" else task.make_expert(picker_kind)
            states, phases, infos, frames = [], [], [], []
            success = False
            for _ in range(cfg.env.max_episode_steps):
                phase = int(selector.select(task.state_of(obs)[None], np.ones(1, bool))[0])
                env.set_phase(phase)
                if picker is policy and PHASE_KEY in obs:  # the micro-task it acts in
                    obs = {**obs, PHASE_KEY: np.eye(task.n_phases)[phase]}
                obs, _, term, trunc, info = env.step(picker(obs))
                states.append(task.state_of(obs))
                phases.append(phase)
                infos.append(info)
                if needs_frames:
                    frames.append(info["rmtl/frames"])
                success = success or bool(info["rmtl/success"])
                if term or trunc:
                    break
            S = np.stack(states)
            P = np.asarray(phases, dtype=np.int64)
            F = np.stack(frames) if frames else None
            batch = StepBatch(S, P, F, gather_facts(task.facts, infos))
            _, prog = oracle_progress(batch, task)
            x = reward_model.embed_batch(batch).cpu().numpy()
            out.append(
                Episode(
                    kind,
                    s,
                    S,
                    P,
                    prog,
                    x,
                    success,
                    np.asarray(task.dense(batch), dtype=np.float64),
                    dict(task.report_features(S, batch.facts)),
                    F if keep_frames else None,
                )
            )
    finally:
        env.close()
    out += [e.reversed(selector) for e in out if e.kind == "expert"]
    return out


def recorded_episodes(cfg, reward_model, folder, progress_bar: bool = True):
    """The report's :class:`~rmtl.eval.report.Episode` list from a folder (frames embedded once
    with the config's model, progress and pairs as the format says), and what the folder held:
    ``views``, ``labelled`` (every episode has micro-task labels), ``progress_given``."""
    from tqdm import tqdm

    from rmtl.eval.recorded import load_recorded
    from rmtl.run.logs import bar_interval

    K = len(cfg.scorer.prompts)
    raw = load_recorded(folder, K)
    single = cfg.scorer.mode == "single_prompt"
    missing = [e["name"] for e in raw if "micro_task" not in e]
    if missing and not single and K > 1:
        raise RmtlError(
            f"episode {missing[0]}: no micro_task labels; label every frame with its micro-task "
            "or score one prompt (--set scorer.mode=single_prompt)"
        )
    if reward_model.from_states:
        raise RmtlError(
            "recorded episodes are frames: the surrogate embeds simulator state; give a model that "
            "reads pixels (vlm.model / vlm.pretrained)"
        )
    rank = {"expert": 0, "failed": 0, "reversed": 0}
    out = []
    bar = tqdm(
        raw,
        desc="recorded",
        unit="ep",
        disable=not progress_bar,
        leave=False,
        mininterval=bar_interval(),
    )
    for e in bar:
        T = e["T"]
        phases = e.get("micro_task", np.zeros(T, dtype=np.int64))
        if "progress" in e:
            prog = e["progress"]
        else:  # OpenGVL: time is progress on successful episodes
            prog = np.repeat((np.arange(1, T + 1) / T)[:, None], K, axis=1)
            if e["kind"] == "reversed":
                prog = prog[::-1].copy()
        seed = e["start"] if e["start"] is not None else rank[e["kind"]]
        rank[e["kind"]] += 1
        x = reward_model.embed_views(e["frames"]).cpu().numpy()
        out.append(
            Episode(
                e["kind"],
                seed,
                np.zeros((T, 0)),
                phases,
                prog,
                x,
                e["success"],
                e.get("dense", np.full(T, np.nan)),
                e["features"],
            )
        )
    if not any(e.kind == "reversed" for e in out):  # the frames played backwards
        out += [e.reversed() for e in out if e.kind == "expert"]
    facts = {
        "views": raw[0]["views"],
        "labelled": not missing,
        "progress_given": all("progress" in e for e in raw if e["kind"] == "expert"),
    }
    return out, facts


@dataclass(frozen=True)
class Variant:
    name: str
    single_prompt: bool
    views: tuple[str, ...]
    alpha: float
    shaping: str


def variants_for(cfg, alphas=ALPHAS) -> list[Variant]:
    """The config's own variant (``base``) and one-factor changes of it."""
    from rmtl.config.schema import SHAPING_MODES

    single = cfg.scorer.mode == "single_prompt"
    views = tuple(cfg.render.views)
    base = Variant("base", single, views, cfg.scorer.alpha, cfg.shaping.mode)
    out = [base]
    out.append(
        Variant(
            "micro_task" if single else "single_prompt", not single, views, base.alpha, base.shaping
        )
    )
    if "wide_view" in views and views != ("wide_view",):  # the paper's one-view comparison
        out.append(Variant("wide_view", single, ("wide_view",), base.alpha, base.shaping))
    for a in alphas:
        out.append(Variant(f"alpha={a:g}", single, views, float(a), base.shaping))
    for m in SHAPING_MODES:
        if m != base.shaping:
            out.append(Variant(f"shaping={m}", single, views, base.alpha, m))
    return out


def pick_variants(all_variants: list[Variant], names: list[str] | None) -> list[Variant]:
    if not names:
        return all_variants
    known = {v.name: v for v in all_variants}
    bad = [n for n in names if n not in known]
    if bad:
        raise RmtlError(f"--variants: unknown variant(s) {bad}; known: {', '.join(known)}")
    chosen = [known[n] for n in names]
    return chosen if "base" in names else [known["base"], *chosen]


class Rescorer:
    """Scores stored embeddings under any prompt set / alpha / view subset, each through the
    training reward's own scorer (:func:`rmtl.run.build.make_reward_model`: the same prompts,
    baseline, negative prompt and projection)."""

    def __init__(self, cfg, embedder):
        self._cfg, self._embedder = cfg, embedder
        self.K = len(cfg.scorer.prompts)
        self.views = list(cfg.render.views)
        self._cache: dict = {}

    def model(self, single: bool, alpha: float):
        """The reward model of one (prompt set, alpha) variant (built once)."""
        from rmtl.run.build import make_reward_model

        key = (single, alpha)
        if key not in self._cache:
            self._cache[key] = make_reward_model(
                self._cfg, self._embedder, single=single, alpha=alpha
            )
        return self._cache[key]

    def per_view(self, ep: Episode, single: bool, alpha: float, prompt=None) -> np.ndarray:
        """``(T, V)`` scores of ``ep``; ``prompt`` forces one micro-task's prompt for every step."""
        import torch

        T = len(ep.embeddings)
        if single:
            idx = np.zeros(T, dtype=np.int64)
        else:
            idx = ep.phases if prompt is None else np.full(T, prompt, dtype=np.int64)
        x = torch.as_tensor(ep.embeddings, dtype=torch.float32)
        return self.model(single, alpha).score_embeddings(x, idx)

    def view_index(self, views) -> list[int]:
        return [self.views.index(v) for v in views]


def _mean_or_nan(vals) -> float:
    vals = [v for v in vals if v is not None and np.isfinite(v)]
    return float(np.mean(vals)) if vals else float("nan")


def shuffled_within_micro_task(episodes: list[Episode], raw: dict, phases_of, rng) -> dict:
    """The score control: every step's raw score replaced by a random other step's under the same
    micro-task's prompt, drawn without replacement from all episodes' steps (one permutation per
    micro-task). What is left is the micro-task sequence and each prompt's own score distribution
    -- none of the frames' order within a micro-task -- so any metric the shaped control still
    scores well on comes from the episodes' structure, not from the VLM (as with the surrogate's
    zero-signal preset, for any model)."""
    steps = [(id(e), t, int(k)) for e in episodes for t, k in enumerate(phases_of(e))]
    out = {id(e): np.array(raw[id(e)], dtype=np.float64) for e in episodes}
    for k in sorted({k for _, _, k in steps}):
        mine = [(i, t) for i, t, kk in steps if kk == k]
        vals = np.array([raw[i][t] for i, t in mine])[rng.permutation(len(mine))]
        for (i, t), v in zip(mine, vals):
            out[i][t] = v
    return out


def _shape_all(shaping_cfg, K: int, episodes: list[Episode], raw: dict, phases_of) -> dict:
    """Shaped reward per episode. Bounds live across episodes: one pass over everything
    calibrates them, as a run would have by the time it meets such episodes; the measured pass
    follows with the calibration carried."""
    from rmtl.rewards.shaping import RewardShaper

    shaper = RewardShaper(shaping_cfg, 1, K)
    for e in episodes:
        shaper.shape_episode(raw[id(e)], phases_of(e))
    return {
        id(e): np.array([t["shaped"] for t in shaper.shape_episode(raw[id(e)], phases_of(e))])
        for e in episodes
    }


def evaluate_variant(cfg, rs: Rescorer, episodes: list[Episode], var: Variant, n_boot, seed):
    """Every metric of one variant (``docs/reward_report.md``), and the same ranking metrics
    under the score control (:func:`shuffled_within_micro_task`)."""
    from rmtl.rewards.shaping import shaping_phases, shaping_tasks

    K = rs.K
    names = cfg.task_spec.phase_names
    vix = rs.view_index(var.views)
    shaping_cfg = cfg.shaping.model_copy(update={"mode": var.shaping})
    raw = {id(e): rs.per_view(e, var.single_prompt, var.alpha)[:, vix].mean(1) for e in episodes}

    def phases_of(e):  # as in training (a single prompt is shaped as one task)
        return shaping_phases(e.phases, var.single_prompt)

    shaped_k = shaping_tasks(K, var.single_prompt)
    shaped = _shape_all(shaping_cfg, shaped_k, episodes, raw, phases_of)
    control_raw = shuffled_within_micro_task(episodes, raw, phases_of, np.random.default_rng(seed))
    control = _shape_all(shaping_cfg, shaped_k, episodes, control_raw, phases_of)
    expert = [e for e in episodes if e.kind == "expert"]
    failed = {e.seed: e for e in episodes if e.kind == "failed"}
    rev = {e.seed: e for e in episodes if e.kind == "reversed"}

    def voc_block(series):
        # per episode: sum and count of its stretches' rho, per micro-task (pooled ratio)
        segs = [q.voc_segments(series[id(e)], e.active_progress, e.phases) for e in expert]
        out = {}
        for k in [*range(K), None]:
            num = [sum(r for kk, r in sg if k is None or kk == k) for sg in segs]
            den = [sum(1 for kk, _ in sg if k is None or kk == k) for sg in segs]
            out["overall" if k is None else names[k]] = q.bootstrap_ratio(num, den, n_boot, seed)
        return out

    def episode_progress(e):
        return (e.phases + e.active_progress) / K

    def voc_episode(series):
        vals = [q.spearman(series[id(e)], episode_progress(e)) for e in expert]
        return q.bootstrap_ratio(vals, np.ones(len(vals)), n_boot, seed)

    res: dict = {
        "variant": {
            "prompt": "single_prompt" if var.single_prompt else "micro_task",
            "views": list(var.views),
            "alpha": var.alpha,
            "shaping": var.shaping,
        },
        "voc": voc_block(raw),
        "voc_shaped": voc_block(shaped),
        "voc_episode_raw": voc_episode(raw),
        "voc_episode_shaped": voc_episode(shaped),
    }
    # Phase AUROC: does prompt k score its own micro-task's frames above the others'?
    if not var.single_prompt:
        per_prompt = {
            id(e): np.stack(
                [rs.per_view(e, False, var.alpha, prompt=k)[:, vix].mean(1) for k in range(K)], 1
            )
            for e in expert
        }

        n_auroc = min(n_boot, AUROC_RESAMPLES)  # not decomposable per episode: fewer

        def auroc_stat(k):
            def stat(eps):
                s = np.concatenate([per_prompt[id(e)][:, k] for e in eps])
                ph = np.concatenate([e.phases for e in eps])
                return q.auroc(s[ph == k], s[ph != k])

            return stat

        res["auroc"] = {
            names[k]: q.bootstrap_ci(expert, auroc_stat(k), n_auroc, seed) for k in range(K)
        }
        res["auroc"]["mean"] = _finite_mean([res["auroc"][names[k]]["mean"] for k in range(K)])
    pairs = [(e, failed[e.seed]) for e in expert if e.success and e.seed in failed]
    pairs = [(a, b) for a, b in pairs if not b.success]

    # Returns over the pair's common horizon: the expert terminates on success, and with a
    # reward in [-1, 0] a shorter episode would win on length alone, whatever the VLM says.
    def wins(ps, series, agg=np.sum):
        out = []
        for a, b in ps:
            h = min(len(a.phases), len(b.phases))
            out.append(q.pairwise_win([agg(series[id(a)][:h])], [agg(series[id(b)][:h])]))
        return out

    ones = np.ones
    res["pairwise_success_vs_failure"] = q.bootstrap_ratio(
        wins(pairs, shaped), ones(len(pairs)), n_boot, seed
    )
    res["pairwise_success_vs_failure_raw_mean"] = q.bootstrap_ratio(
        wins(pairs, raw, np.mean), ones(len(pairs)), n_boot, seed
    )
    fr = [(e, rev[e.seed]) for e in expert if e.seed in rev]
    res["pairwise_forward_vs_reversed"] = q.bootstrap_ratio(
        wins(fr, shaped), ones(len(fr)), n_boot, seed
    )
    res["control"] = {  # the same rankings with the scores shuffled within each micro-task
        "voc_shaped": voc_block(control)["overall"],
        "pairwise_success_vs_failure": q.bootstrap_ratio(
            wins(pairs, control), ones(len(pairs)), n_boot, seed
        ),
        "pairwise_forward_vs_reversed": q.bootstrap_ratio(
            wins(fr, control), ones(len(fr)), n_boot, seed
        ),
    }
    if var.shaping == "banded" and not var.single_prompt:
        # banded hands the worker the rule's staircase: its rankings read the micro-task order
        # as much as the VLM. The same scores shaped `calibrated` (the VLM's own scale, no
        # bands) rank by the VLM alone: shown beside, so the staircase never passes for signal.
        own_cfg = shaping_cfg.model_copy(update={"mode": "calibrated"})
        own = _shape_all(own_cfg, shaped_k, episodes, raw, phases_of)
        res["vlm_own"] = {
            "shaping": "calibrated",
            "voc_shaped": voc_block(own)["overall"],
            "pairwise_success_vs_failure": q.bootstrap_ratio(
                wins(pairs, own), ones(len(pairs)), n_boot, seed
            ),
            "pairwise_forward_vs_reversed": q.bootstrap_ratio(
                wins(fr, own), ones(len(fr)), n_boot, seed
            ),
        }
    deltas = [q.switch_deltas(shaped[id(e)], e.phases) for e in expert]
    raw_deltas = [q.switch_deltas(raw[id(e)], e.phases) for e in expert]
    flat = np.concatenate(deltas) if deltas else np.zeros(0)
    counts = [len(d) for d in deltas]
    res["switch_change_shaped"] = {
        **q.bootstrap_ratio([d.sum() for d in deltas], counts, n_boot, seed),
        "min": float(flat.min()) if len(flat) else None,
        "negative_fraction": float(np.mean(flat < -1e-12)) if len(flat) else None,
        "switches": int(len(flat)),
    }
    res["switch_change_raw"] = q.bootstrap_ratio(
        [d.sum() for d in raw_deltas], counts, n_boot, seed
    )
    all_shaped = np.concatenate([shaped[id(e)] for e in episodes])
    # the potential difference is not clipped (shaping.potential_gamma): no step is at a bound
    bounds = (-np.inf, np.inf) if shaping_cfg.potential_gamma is not None else (-1.0, 0.0)
    res["clipped_fraction"] = q.clipped_fraction(all_shaped, *bounds)
    all_raw = np.concatenate([raw[id(e)] for e in episodes])
    res["raw_score"] = {
        "mean": float(all_raw.mean()),
        "p5": float(np.quantile(all_raw, 0.05)),
        "p95": float(np.quantile(all_raw, 0.95)),
        "std": float(all_raw.std()),
    }
    res["_series"] = (raw, shaped)
    return res


def _finite_mean(vals) -> float | None:
    vals = [v for v in vals if v is not None]
    return float(np.mean(vals)) if vals else None


def view_metrics(cfg, rs: Rescorer, episodes, n_boot, seed) -> dict:
    """Per-view VOC and the mean inter-view correlation (the config's prompt mode and alpha)."""
    single = cfg.scorer.mode == "single_prompt"
    expert = [e for e in episodes if e.kind == "expert"]
    pv = {id(e): rs.per_view(e, single, cfg.scorer.alpha) for e in expert}
    out: dict = {"per_view_voc": {}, "per_view_voc_by_micro_task": {}}
    names = cfg.task_spec.phase_names
    for v, name in enumerate(rs.views):
        segs = [q.voc_segments(pv[id(e)][:, v], e.active_progress, e.phases) for e in expert]
        out["per_view_voc"][name] = q.bootstrap_ratio(
            [sum(r for _, r in sg) for sg in segs], [len(sg) for sg in segs], n_boot, seed
        )
        # which camera carries which micro-task's signal (pooled as the overall VOC is)
        out["per_view_voc_by_micro_task"][name] = {
            names[k]: q.bootstrap_ratio(
                [sum(r for kk, r in sg if kk == k) for sg in segs],
                [sum(1 for kk, _ in sg if kk == k) for sg in segs],
                n_boot,
                seed,
            )
            for k in range(len(names))
        }
    V = len(rs.views)
    if V > 1:
        corr = [
            [q.pearson(pv[id(e)][:, i], pv[id(e)][:, j]) for i in range(V) for j in range(i + 1, V)]
            for e in expert
        ]
        out["inter_view_correlation"] = q.bootstrap_ratio(
            [sum(c) for c in corr], [len(c) for c in corr], n_boot, seed
        )
    else:
        out["inter_view_correlation"] = None
    return out


# -- output ---------------------------------------------------------------------------------------
def format_ci(d) -> str:
    if not d or d.get("mean") is None:
        return "—"
    if d.get("lo") is None:
        return f"{d['mean']:.2f}"
    return f"{d['mean']:.2f} [{d['lo']:.2f}, {d['hi']:.2f}]"


AUROC_RESAMPLES = 200  # an AUROC is not a sum over episodes: each resample recomputes it


def dropped_resamples(tree) -> tuple[int, int]:
    """(most resamples dropped by one interval, intervals with any dropped) over a report."""
    worst, count = 0, 0
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            d = node.get("dropped")
            if isinstance(d, int) and "lo" in node:
                worst, count = max(worst, d), count + (d > 0)
            stack.extend(v for v in node.values() if isinstance(v, (dict, list)))
        elif isinstance(node, list):
            stack.extend(v for v in node if isinstance(v, (dict, list)))
    return worst, count


def _dropped_text(report: dict) -> str:
    # every interval of the report: the variants' and the per-view ones
    worst, count = dropped_resamples({k: report.get(k) for k in ("variants", "views")})
    n = report.get("bootstrap", 0)
    n_auroc = min(n, AUROC_RESAMPLES)
    each = f"{n} resamples" + (f" ({n_auroc} for the AUROC intervals)" if n_auroc != n else "")
    if not count:
        return f"{each}; none undefined"
    return (
        f"{each}; {count} intervals left out undefined resamples (no stretch of the "
        f"micro-task drawn), at most {worst}"
    )


def write_markdown(report: dict, path: Path) -> None:
    names = [n for n in report["variants"]["base"]["voc"] if n != "overall"]
    lines = [
        f"# Reward report — {report['model']}",
        "",
        f"{report['label']}",
        "",
        (
            f"Preset `{report['preset']}`; recorded episodes from `{report['recorded']}` "
            f"(progress: {report['progress']}); "
            if report.get("recorded")
            else f"Preset `{report['preset']}`; "
        )
        + (
            f"the expert episodes are the policy of `{report['policy']}` (deterministic actions, "
            "the rule's micro-tasks), not the scripted expert; "
            if report.get("policy")
            else ""
        )
        + f"{report['episodes']['expert']} expert, "
        f"{report['episodes']['failed']} failed, {report['episodes']['reversed']} reversed episodes "
        f"(expert success {report['episodes']['expert_success']:.2f}, failed success "
        f"{report['episodes']['failed_success']:.2f}); "
        + ("" if report.get("recorded") else f"seed {report['seed']}, d = {report['difficulty']}; ")
        + f"95% expanded-BCa bootstrap intervals over episodes "
        f"({_dropped_text(report)}). Wall time {report['wall_s']:.1f} s.",
        "",
        "VOC: Spearman of the active prompt's score with progress (simulated episodes: the"
        " task's privileged progress) while that micro-task is active (per stretch, averaged). AUROC: prompt k scores its own micro-task's frames"
        " above the others'. Pairwise: share of paired episodes whose shaped return ranks right."
        " Control: success>failure with every score shuffled among the steps of its micro-task"
        " (no VLM signal left; what the episodes' structure alone earns). Switch Δ: change of the"
        " shaped reward when the micro-task moves on. Clipped: share of shaped steps at 0 or −1.",
        "",
        "| variant | "
        + " | ".join(f"VOC {n}" for n in names)
        + " | VOC shaped | AUROC | success>failure | control success>failure | forward>reversed "
        "| switch Δ shaped | clipped | raw p5–p95 |",
        "|---|" + "---|" * (len(names) + 8),
    ]
    for name, r in report["variants"].items():
        au = r.get("auroc", {}).get("mean")
        rs = r["raw_score"]
        lines.append(
            f"| {name} | "
            + " | ".join(format_ci(r["voc"][n]) for n in names)
            + f" | {format_ci(r['voc_shaped']['overall'])} | {'—' if au is None else f'{au:.2f}'} | "
            f"{format_ci(r['pairwise_success_vs_failure'])} | "
            f"{format_ci(r.get('control', {}).get('pairwise_success_vs_failure'))} | "
            f"{format_ci(r['pairwise_forward_vs_reversed'])} | "
            f"{format_ci(r['switch_change_shaped'])} | {r['clipped_fraction']:.3f} | "
            f"{rs['p5']:.4f}–{rs['p95']:.4f} |"
        )
    own = {n: r["vlm_own"] for n, r in report["variants"].items() if r.get("vlm_own")}
    if own:
        lines += [
            "",
            "`banded` rows lay the micro-tasks out as a staircase in the rule's order, so their "
            "rankings read that order as much as the VLM. The same scores under `calibrated` "
            "shaping (the VLM's own scale, no bands) rank by the VLM alone:",
            "",
            "| variant | VLM's own: VOC shaped | success>failure | forward>reversed |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {n} | {format_ci(o['voc_shaped'])} | {format_ci(o['pairwise_success_vs_failure'])} | "
            f"{format_ci(o['pairwise_forward_vs_reversed'])} |"
            for n, o in own.items()
        ]
    vm = report["views"]
    by = vm.get("per_view_voc_by_micro_task") or {}
    mts = list(next(iter(by.values()))) if by else []
    lines += [
        "",
        "## Per view (base variant)",
        "",
        "| view | VOC | " + " | ".join(f"VOC {m}" for m in mts) + " |",
        "|---|---|" + "---|" * len(mts),
    ]
    lines += [
        f"| {v} | {format_ci(d)} | "
        + " | ".join(format_ci(by.get(v, {}).get(m)) for m in mts)
        + " |"
        for v, d in vm["per_view_voc"].items()
    ]
    if vm.get("inter_view_correlation"):
        lines += ["", f"Mean inter-view correlation: {format_ci(vm['inter_view_correlation'])}."]
    lines += ["", "Figures: " + ", ".join(f"`{f}`" for f in report["figures"]), ""]
    path.write_text("\n".join(lines))


def _bands(ax, phases, colours):
    for t, p in enumerate(phases):
        ax.axvspan(t + 0.5, t + 1.5, color=colours[p % len(colours)], lw=0)


def _rescale(x):
    x = np.asarray(x, dtype=np.float64)
    span = x.max() - x.min()
    return (x - x.min()) / span if span > 0 else np.zeros_like(x)


def write_figures(cfg, rs: Rescorer, episodes, out: Path, title: str, alphas) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    task = cfg.task_spec
    PHASE_COLOURS = task.colours
    single = cfg.scorer.mode == "single_prompt"
    expert = [e for e in episodes if e.kind == "expert"]
    ep = expert[0]
    t = np.arange(1, len(ep.phases) + 1)
    cmap = plt.get_cmap("viridis")
    files = []

    data: dict = {"phases": [int(p) for p in ep.phases], "alphas": [float(a) for a in alphas]}
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for ax in axes:
        _bands(ax, ep.phases, PHASE_COLOURS)
    data["raw_by_alpha"] = {}
    for i, a in enumerate(alphas):
        s = rs.per_view(ep, single, a).mean(1)
        data["raw_by_alpha"][f"{a:g}"] = s.tolist()
        c = cmap(i / max(len(alphas) - 1, 1))
        mine = abs(a - cfg.scorer.alpha) < 1e-9  # the config's α: drawn over the rest, dashed
        style = {"lw": 2.4, "ls": "--", "zorder": 5} if mine else {"lw": 1.3}
        label = f"α={a:g}" + (" (the config's)" if mine else "")
        axes[0].plot(t, s, color=c, label=label, **style)
        axes[1].plot(t, _rescale(s), color=c, **style)
    axes[0].set_ylabel("raw score (mean of views)")
    axes[1].set_ylabel("min-max rescaled")
    axes[1].set_xlabel("env step (background: active micro-task)")
    legend_outside(axes[0], fontsize=7)
    from matplotlib.patches import Patch

    shown = sorted({int(p) for p in ep.phases})
    who = "the rule's micro-task (one prompt scores all)" if single else "active micro-task"
    axes[1].legend(
        handles=[
            Patch(color=PHASE_COLOURS[k % len(PHASE_COLOURS)], label=task.phase_names[k])
            for k in shown
        ],
        fontsize=7,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        frameon=False,
        title=f"background: {who}",
        title_fontsize=7,
    )
    fig.suptitle(f"{title}\nα sweep on one expert episode", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "alpha_timeseries.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    (out / "alpha_timeseries.json").write_text(json.dumps(data))
    files += ["alpha_timeseries.png", "alpha_timeseries.json"]
    fig, ax = plt.subplots(figsize=(9, 3.8))
    _bands(ax, ep.phases, PHASE_COLOURS)
    pv = rs.per_view(ep, single, cfg.scorer.alpha)
    ax.plot(t, _rescale(pv.mean(1)), "k", lw=2, label=f"mean of {pv.shape[1]} views")
    if "wide_view" in rs.views:
        ax.plot(t, _rescale(pv[:, rs.views.index("wide_view")]), "C0", lw=1.3, label="wide_view")
    if np.isfinite(ep.dense).all():  # recorded episodes may come without the dense reference
        ax.plot(
            t, _rescale(-ep.dense), "C2--", lw=1.3, label=f"{task.dense_text} (dense reference)"
        )
    ax.set_ylabel("rescaled to [0, 1]")
    ax.set_xlabel("env step (background: active micro-task)")
    legend_outside(ax, fontsize=8)
    ax.set_title(f"{title}\nmulti-view vs single view, α={cfg.scorer.alpha}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "multiview_trace.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    files.append("multiview_trace.png")
    pool = [e for e in episodes if e.kind in ("expert", "failed")]
    labels = list(pool[0].features)
    if labels:  # recorded episodes may come without state features
        files += _state_sweep(cfg, rs, pool, labels, out, title, alphas, single, cmap)
    return files


def _state_sweep(cfg, rs, pool, labels, out, title, alphas, single, cmap) -> list[str]:
    import matplotlib.pyplot as plt

    sweep: dict = {"features": {}, "alphas": [float(a) for a in alphas]}
    feats = [np.concatenate([e.features[k] for e in pool]) for k in labels]
    fig, axes = plt.subplots(1, len(labels), figsize=(5 * len(labels), 4), squeeze=False)
    axes = axes[0]
    # the first feature in deciles; the others (heights, distances in metres) on a fixed grid
    edges_all = [np.quantile(feats[0], np.linspace(0, 1, 11))]
    edges_all += [np.linspace(min(x.min(), 0.0), max(x.max(), 0.06), 9) for x in feats[1:]]
    for i, a in enumerate(alphas):
        s = np.concatenate([rs.per_view(e, single, a).mean(1) for e in pool])
        c = cmap(i / max(len(alphas) - 1, 1))
        for ax, x, edges, label in zip(axes, feats, edges_all, labels):
            b = np.clip(np.digitize(x, edges[1:-1]), 0, len(edges) - 2)
            centres = 0.5 * (edges[:-1] + edges[1:])
            m = np.array(
                [s[b == j].mean() if (b == j).any() else np.nan for j in range(len(centres))]
            )
            ok = np.isfinite(m)
            ax.plot(centres[ok], _rescale(m[ok]), "-o", ms=3, color=c, label=f"α={a:g}")
            rec = sweep["features"].setdefault(label, {})
            rec.setdefault("bin_centres", centres.tolist())
            rec[f"mean_score_alpha_{a:g}"] = [None if not np.isfinite(v) else float(v) for v in m]
    for ax, label in zip(axes, labels):
        ax.set_xlabel(label)
    for ax in axes:
        ax.set_ylabel("mean score per bin (rescaled)")
    legend_outside(axes[-1], fontsize=7)
    fig.suptitle(f"{title}\nstate-conditioned α sweep (expert + failed steps)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "alpha_state_sweep.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    (out / "alpha_state_sweep.json").write_text(json.dumps(sweep))
    return ["alpha_state_sweep.png", "alpha_state_sweep.json"]


def reward_report(
    cfg,
    episodes: int,
    out: Path,
    seed: int = 0,
    difficulty: float = 1.0,
    variant_names: list[str] | None = None,
    alphas=ALPHAS,
    n_boot: int = 1000,
    progress_bar: bool = True,
    embedder=None,
    recorded: Path | None = None,
    save_episodes: Path | None = None,
    policy: str | Path | None = None,
) -> dict:
    """Record, embed once, re-score every variant, write ``report.json``/``report.md``/figures.

    With ``recorded`` the episodes are read from that folder instead of simulated
    (:mod:`rmtl.eval.recorded`); ``save_episodes`` writes the simulated ones in that format;
    ``policy`` (a Stage-1 run) plays the expert episodes (:func:`policy_actor`)."""
    from rmtl.run.build import make_embedder, make_reward_model

    t0 = time.perf_counter()
    if cfg.reward.mode != "vlm":
        raise RmtlError(f"the reward report scores a VLM reward; reward.mode is {cfg.reward.mode}")
    if recorded is not None:
        from rmtl.eval.recorded import load_recorded

        views = load_recorded(recorded, len(cfg.scorer.prompts))[0]["views"]  # fail before loading
        cfg = cfg.model_copy(update={"render": cfg.render.model_copy(update={"views": views})})
    chosen = pick_variants(variants_for(cfg, alphas), variant_names)
    actor, policy_ckpt = (None, None) if policy is None else policy_actor(policy, cfg)
    embedder = embedder or make_embedder(cfg)
    rm = make_reward_model(cfg, embedder)
    progress_source = "simulator (privileged progress of each micro-task)"
    if recorded is not None:
        eps, facts = recorded_episodes(cfg, rm, recorded, progress_bar)
        if not facts["labelled"] and len(cfg.scorer.prompts) > 1:
            chosen = [v for v in chosen if v.single_prompt]  # no labels: one prompt only
        progress_source = (
            "given per frame"
            if facts["progress_given"]
            else "time t/T on successful episodes (OpenGVL's convention)"
        )
    else:
        if save_episodes is not None and rm.from_states:
            raise RmtlError(
                "--save-episodes writes frames: the surrogate embeds simulator state and renders "
                "none; use a model that reads pixels"
            )
        eps = record_episodes(
            cfg,
            rm,
            episodes,
            seed,
            difficulty,
            progress_bar,
            keep_frames=save_episodes is not None,
            policy=actor,
        )
    out.mkdir(parents=True, exist_ok=True)
    if save_episodes is not None:
        _save_episodes(eps, save_episodes, list(cfg.render.views))
    t_rec = time.perf_counter() - t0
    rs = Rescorer(cfg, embedder)
    privileged = bool(getattr(embedder, "privileged", False)) or cfg.privileged
    random_w = cfg.vlm.pretrained is None and not cfg.vlm.is_surrogate
    label = (
        "PRIVILEGED surrogate VLM (embeddings from simulator state): measures the machinery, "
        "not a VLM."
        if cfg.vlm.is_surrogate
        else f"student {cfg.vlm.pretrained}, {embedder.label}: reads pixels only."
        if getattr(embedder, "distilled", False)
        else "RANDOM WEIGHTS: what no signal looks like."
        if random_w
        else f"weights: {cfg.vlm.pretrained}"
    )
    variants = {}
    series = {}
    for v in chosen:
        r = evaluate_variant(cfg, rs, eps, v, n_boot, seed)
        series[v.name] = r.pop("_series")
        variants[v.name] = r
    title = f"{cfg.vlm.model} — {label}"
    figures = write_figures(cfg, rs, eps, out, title, alphas)
    by_kind = {k: [e for e in eps if e.kind == k] for k in ("expert", "failed", "reversed")}
    report = {
        "model": cfg.vlm.model,
        "pretrained": cfg.vlm.pretrained,
        "preset": cfg.preset,
        "privileged": privileged,
        "label": label,
        "seed": seed,
        "difficulty": difficulty,
        "recorded": None if recorded is None else str(recorded),
        "policy": None if policy_ckpt is None else str(policy_ckpt),
        "progress": progress_source,
        "episodes": {
            **{k: len(v) for k, v in by_kind.items()},
            "steps": int(sum(len(e.phases) for e in eps)),
            "expert_success": _mean_or_nan([e.success for e in by_kind["expert"]]),
            "failed_success": _mean_or_nan([e.success for e in by_kind["failed"]]),
        },
        "views": view_metrics(cfg, rs, eps, n_boot, seed),
        "variants": variants,
        "figures": figures,
        "bootstrap": int(n_boot),
        "interval": "expanded BCa (bias-corrected, accelerated; t-expanded for small n)",
        "record_s": round(t_rec, 2),
    }
    report["wall_s"] = round(time.perf_counter() - t0, 2)
    (out / "report.json").write_text(json.dumps(report, indent=1))
    write_markdown(report, out / "report.md")
    return report


def _save_episodes(eps: list[Episode], folder: Path, views: list[str]) -> None:
    """Every episode (with its frames) in the recorded-episode format."""
    from rmtl.eval.recorded import write_episode

    for i, e in enumerate(eps):
        write_episode(
            Path(folder) / f"{i:03d}-{e.kind}-{e.seed}",
            e.frames,
            micro_task=e.phases,
            progress=e.progress,
            success=e.success,
            views=views,
            start=e.seed,
            kind=e.kind,
            dense=e.dense,
            features=e.features,
        )
