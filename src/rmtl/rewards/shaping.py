"""Reward shaping of the raw aggregated VLM score (``docs/method.md``, "Reward shaping").

A projection score of unit embeddings sits high and narrow (about 0.94-0.98 at alpha = 0.9,
dominated by the constant text-text distance), and its spread across *images* is a few
hundredths. Shaping must carry that spread, whatever the absolute scale. Four modes:

``calibrated`` (default)
    Run-level, per micro-task ``k``: a running mean ``mu_k`` and variance ``var_k`` of the raw
    scores seen under prompt ``k`` (rate ``max(1/n, rate)``: the first ``1/rate`` scores are a
    plain average -- the short calibration at the start of a run -- then an exponential average
    that follows the scores in both directions). Bounds ``lo_k, hi_k = mu_k -/+ calib_z * sd_k``;
    progress ``p = clip((r - lo_k) / (hi_k - lo_k), 0, 1)``.
    Offsets ``a_k`` put the micro-tasks on one scale *from the VLM's own scores*: at every switch
    ``k -> k+1`` the progress just before (``p_end``) and just after (``p_start``) are averaged
    (same rate rule), and ``a_0 = 0``, ``a_{k+1} = a_k + mean(p_end_k) - mean(p_start_{k+1})``.
    The offsets are frozen for an episode at its first step (switches recorded meanwhile move the
    next episodes'). Per episode, the level ``L = a_k + p + c``: the carry ``c`` is 0 at the episode start and is
    reset at every switch so that ``L`` is exactly continuous there (moving on never lowers the
    reward, and never raises it either: the switch itself pays nothing). With calibrated offsets
    the carry is only the switch's deviation from the average, so the reward stays close to a
    function of the state. Normalised level ``n = clip((L - min a) / (max a + 1 - min a), 0, 1)``.
``banded``
    The same calibrated progress placed in fixed bands in micro-task order: ``n = (k + p) / K``.
    It hands the worker the rule's distance staircase (privileged structure, not the VLM's).
``literal``
    The first formula: per-episode bounds starting at ``init_lo``/``init_hi`` that only widen by
    ``rate`` toward the window's min/max; ``n = clip((r - lo) / (hi - lo), 0, 1)``. At real score
    scales (raw above ``init_hi``) it is clipped to 1 -- a shaped reward of 0 -- on every step.
``none``
    Running per-episode min-max to [-1, 0].

The paper's trend terms follow, per episode, on the normalised ``n``: ``momentum = decay *
momentum + (1 - decay) * trend``, ``s = n + trend_weight * trend' + momentum_weight * momentum``
with ``trend' = drop_penalty * trend`` when negative; output ``clip(s - 1, -1, 0)``. ``literal``
uses ``trend = n - mean(previous window of n)``; ``calibrated``/``banded`` use the slope over the
window, ``(n_t - n_{t-w}) / w``, which passes on less per-frame noise, and ``calibrated`` holds
trend and momentum on a switch step, so with the level continuous there the reward is exactly
the previous step's: a prompt change is never read as a drop (nor as a gain). The success bonus
is added after shaping (by the reward wrapper).

With ``potential_gamma`` set (``calibrated``/``banded``), the output is instead the potential
difference ``gamma * n_t - n_{t-1}`` of the normalised level (0 on an episode's first step; no
trend or momentum): the level pays for being raised, not for being held.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from rmtl.config.schema import CALIBRATED_MODES, ShapingConfig


@dataclass
class ShapingState:
    """Per-env shaping state (reset at each episode start)."""

    lo: float
    hi: float
    raw: deque = field(default_factory=deque)
    norm: deque = field(default_factory=deque)
    momentum: float = 0.0
    ep_min: float = math.inf
    ep_max: float = -math.inf
    prev_phase: int = -1  # micro-task of the previous step (-1: episode start)
    prev_progress: float = 0.0
    level: float = 0.0
    carry: float = 0.0
    trend: float = 0.0  # the last step's trend (held on a switch step)
    smoothed: float = 0.0  # the smoothed score of the previous step (``smooth`` > 0)
    prev_norm: float | None = None  # the previous step's normalised level (``potential_gamma``)
    offsets: list | None = None  # the calibration's offsets, frozen for this episode

    def to_dict(self) -> dict:
        return {
            "lo": self.lo,
            "hi": self.hi,
            "raw": list(self.raw),
            "norm": list(self.norm),
            "momentum": self.momentum,
            "ep_min": self.ep_min,
            "ep_max": self.ep_max,
            "prev_phase": self.prev_phase,
            "prev_progress": self.prev_progress,
            "level": self.level,
            "carry": self.carry,
            "trend": self.trend,
            "smoothed": self.smoothed,
            "prev_norm": self.prev_norm,
            "offsets": None if self.offsets is None else list(self.offsets),
        }

    @classmethod
    def from_dict(cls, d: dict, window: int) -> ShapingState:
        return cls(
            lo=d["lo"],
            hi=d["hi"],
            raw=deque(d["raw"], maxlen=window),
            norm=deque(d["norm"], maxlen=window),
            momentum=d["momentum"],
            ep_min=d["ep_min"],
            ep_max=d["ep_max"],
            prev_phase=int(d.get("prev_phase", -1)),
            prev_progress=float(d.get("prev_progress", 0.0)),
            level=float(d.get("level", 0.0)),
            carry=float(d.get("carry", 0.0)),
            trend=float(d.get("trend", 0.0)),
            smoothed=float(d.get("smoothed", 0.0)),
            prev_norm=None if d.get("prev_norm") is None else float(d["prev_norm"]),
            offsets=None if d.get("offsets") is None else [float(x) for x in d["offsets"]],
        )


def initial_state(cfg: ShapingConfig) -> ShapingState:
    return ShapingState(
        lo=cfg.init_lo,
        hi=cfg.init_hi,
        raw=deque(maxlen=cfg.window),
        norm=deque(maxlen=cfg.window),
    )


def _running_update(n: int, mean: float, var: float, x: float, rate: float):
    """One step of the running mean/variance with rate ``max(1/n, rate)``; returns (n, mean, var).

    With rate ``1/n`` this is Welford's exact mean and (population) variance; past ``1/rate``
    samples it becomes an exponential moving average that forgets old scores.
    """
    n += 1
    eta = max(1.0 / n, rate)
    delta = x - mean
    mean += eta * delta
    var = (1.0 - eta) * (var + eta * delta * delta)
    return n, mean, var


class Calibration:
    """Run-level per-micro-task score statistics and switch offsets (checkpointed).

    Args:
        cfg: Shaping knobs (``rate``, ``calib_z``, ``init_lo``/``init_hi``).
        n_phases: Number of micro-tasks.
    """

    def __init__(self, cfg: ShapingConfig, n_phases: int):
        self.cfg = cfg
        self.n_phases = int(n_phases)
        k = self.n_phases
        self.count = [0] * k
        self.mean = [0.0] * k
        self.var = [0.0] * k
        # switch k -> k+1: progress just before leaving k, just after entering k+1
        self.switch_count = [0] * max(k - 1, 0)
        self.end_mean = [0.0] * max(k - 1, 0)
        self.start_mean = [0.0] * max(k - 1, 0)

    def update(self, phase: int, r: float) -> None:
        self.count[phase], self.mean[phase], self.var[phase] = _running_update(
            self.count[phase], self.mean[phase], self.var[phase], r, self.cfg.rate
        )

    def bounds(self, phase: int) -> tuple[float, float]:
        if self.count[phase] == 0:
            return self.cfg.init_lo, self.cfg.init_hi
        half = self.cfg.calib_z * math.sqrt(max(self.var[phase], 0.0))
        return self.mean[phase] - half, self.mean[phase] + half

    def progress(self, phase: int, r: float) -> float:
        lo, hi = self.bounds(phase)
        if not hi > lo:  # no spread seen yet
            return 0.5
        return min(max((r - lo) / (hi - lo), 0.0), 1.0)

    def record_switch(self, from_phase: int, p_end: float, p_start: float) -> None:
        """A forward switch ``from_phase -> from_phase + 1`` with the progress either side."""
        j = from_phase
        n = self.switch_count[j] + 1
        eta = max(1.0 / n, self.cfg.rate)
        self.switch_count[j] = n
        self.end_mean[j] += eta * (p_end - self.end_mean[j])
        self.start_mean[j] += eta * (p_start - self.start_mean[j])

    def offsets(self) -> list[float]:
        """``a_k``: micro-task k's level offset, from the switches seen (0 before any)."""
        a = [0.0]
        for j in range(self.n_phases - 1):
            step = self.end_mean[j] - self.start_mean[j] if self.switch_count[j] else 0.0
            a.append(a[-1] + step)
        return a

    def summary(self, names: tuple[str, ...] | None = None) -> dict[str, float]:
        """``lo``/``hi``/``offset`` per micro-task, for the metrics."""
        names = names or tuple(str(k) for k in range(self.n_phases))
        out = {}
        for k, (name, a) in enumerate(zip(names, self.offsets())):
            lo, hi = self.bounds(k)
            out[f"shaping_lo_{name}"] = lo
            out[f"shaping_hi_{name}"] = hi
            out[f"shaping_offset_{name}"] = a
        return out

    def state_dict(self) -> dict:
        return {
            "count": list(self.count),
            "mean": list(self.mean),
            "var": list(self.var),
            "switch_count": list(self.switch_count),
            "end_mean": list(self.end_mean),
            "start_mean": list(self.start_mean),
        }

    def load_state_dict(self, d: dict) -> None:
        k = self.n_phases
        if len(d["count"]) > k and not any(d["count"][k:]) and not any(d["switch_count"]):
            # a one-task calibration saved with unused micro-task slots (a single-prompt run
            # checkpointed before its shaper was one task): the slots never saw a score
            d = {
                key: v[:k] if key in ("count", "mean", "var") else v[: max(k - 1, 0)]
                for key, v in d.items()
            }
        if len(d["count"]) != self.n_phases:
            raise ValueError(
                f"shaping calibration has {len(d['count'])} micro-tasks, expected {self.n_phases}"
            )
        self.count = [int(x) for x in d["count"]]
        self.mean = [float(x) for x in d["mean"]]
        self.var = [float(x) for x in d["var"]]
        self.switch_count = [int(x) for x in d["switch_count"]]
        self.end_mean = [float(x) for x in d["end_mean"]]
        self.start_mean = [float(x) for x in d["start_mean"]]


def _output(state: ShapingState, n: float, trend: float, cfg: ShapingConfig) -> dict[str, float]:
    """``s = n + trend_weight * trend' + momentum_weight * momentum`` (``trend'`` = trend, times
    the drop penalty when negative), output ``clip(s - 1, -1, 0)``."""
    trend_term = trend * (cfg.drop_penalty if trend < 0 else 1.0)
    s = n + cfg.trend_weight * trend_term + cfg.momentum_weight * state.momentum
    return {
        "normalised": n,
        "trend": trend,
        "momentum": state.momentum,
        "shaped": min(max(s - 1.0, -1.0), 0.0),
    }


def _trend_terms(state: ShapingState, n: float, cfg: ShapingConfig) -> dict[str, float]:
    """The first formula's trend: ``n`` minus the mean of the previous window of ``n``."""
    trend = n - sum(state.norm) / len(state.norm) if state.norm else 0.0
    state.norm.append(n)
    state.momentum = cfg.momentum_decay * state.momentum + (1.0 - cfg.momentum_decay) * trend
    return _output(state, n, trend, cfg)


def _slope_terms(state: ShapingState, n: float, cfg: ShapingConfig, hold: bool) -> dict[str, float]:
    """Trend terms of the calibrated modes: the trend is the slope of ``n`` over the window,
    ``(n_t - n_{t-w}) / w`` (steps since the episode start while fewer), which averages out the
    per-frame noise a one-step difference would pass on. On a switch step (``hold``) the trend and
    momentum are held, so with the level continuous the reward is exactly the previous step's."""
    if hold:
        trend = state.trend
    elif state.norm:
        trend = (n - state.norm[0]) / len(state.norm)
        state.momentum = cfg.momentum_decay * state.momentum + (1.0 - cfg.momentum_decay) * trend
    else:
        trend = 0.0
    state.norm.append(n)
    state.trend = trend
    return _output(state, n, trend, cfg)


def adaptive_step(state: ShapingState, r: float, cfg: ShapingConfig) -> dict[str, float]:
    """One step of the ``literal`` shaping; mutates ``state``, returns every term by name.

    ``r`` must be finite (the wrapper clamps non-finite inputs before calling this).
    """
    state.raw.append(r)
    w_min, w_max = min(state.raw), max(state.raw)
    if w_min < state.lo:
        state.lo += cfg.rate * (w_min - state.lo)
    if w_max > state.hi:
        state.hi += cfg.rate * (w_max - state.hi)
    if state.hi - state.lo < cfg.min_range:
        mid = 0.5 * (state.hi + state.lo)
        state.lo, state.hi = mid - 0.5 * cfg.min_range, mid + 0.5 * cfg.min_range
    n = min(max((r - state.lo) / (state.hi - state.lo), 0.0), 1.0)
    return {"raw": r, "lo": state.lo, "hi": state.hi, **_trend_terms(state, n, cfg)}


def calibrated_step(
    state: ShapingState,
    calib: Calibration,
    r: float,
    phase: int,
    cfg: ShapingConfig,
    banded: bool = False,
) -> dict[str, float]:
    """One step of the ``calibrated`` (or ``banded``) shaping; mutates ``state`` and ``calib``.

    Args:
        state: The env's episode state.
        calib: The run-level calibration (shared by all envs).
        r: Finite raw score of this step, under the prompt of ``phase``.
        phase: The micro-task the step was taken in (its prompt scored the frames).
        cfg: Knobs.
        banded: Fixed bands in micro-task order instead of the VLM-calibrated level.
    """
    prev = state.prev_phase
    switch = prev >= 0 and phase != prev
    raw = r
    if cfg.smooth > 0.0 and prev == phase:  # within one micro-task's stretch of the episode
        r = cfg.smooth * state.smoothed + (1.0 - cfg.smooth) * r
    state.smoothed = r
    calib.update(phase, r)
    p = calib.progress(phase, r)
    if banded:
        level = phase + p
        lo_level, hi_level = 0.0, float(calib.n_phases)
        state.carry = 0.0
    else:
        # frozen per episode: switches recorded meanwhile move the next episodes' offsets, so
        # within an episode the level never jumps for a reason other than the score
        if state.offsets is None:
            state.offsets = calib.offsets()
        a = state.offsets
        markov = a[phase] + p
        if prev < 0:
            state.carry = 0.0
        if switch:  # exactly continuous at the switch
            state.carry = state.level - markov
            level = state.level
        else:
            level = markov + state.carry
        lo_level, hi_level = min(a), max(a) + 1.0
    n = min(max((level - lo_level) / (hi_level - lo_level), 0.0), 1.0)
    state_prev_progress = state.prev_progress
    state.level, state.prev_phase, state.prev_progress = level, phase, p
    lo, hi = calib.bounds(phase)
    out = {"raw": raw, "lo": lo, "hi": hi, "progress": p, "level": level, "carry": state.carry}
    if cfg.smooth > 0.0:
        out["smoothed"] = r
    if cfg.potential_gamma is not None:
        first = state.prev_norm is None
        shaped = 0.0 if first else cfg.potential_gamma * n - state.prev_norm
        state.prev_norm = n
        out.update(normalised=n, trend=0.0, momentum=0.0, shaped=shaped)
    else:
        # banded: the band jump is the staircase's reward, not a drop; calibrated: held (no cliff)
        out.update(_slope_terms(state, n, cfg, hold=switch and not banded))
    if prev >= 0 and phase == prev + 1:
        calib.record_switch(prev, state_prev_progress, p)
    return out


def minmax_step(state: ShapingState, r: float) -> dict[str, float]:
    """Running per-episode min-max to [-1, 0] (the ``none`` ablation)."""
    state.ep_min = min(state.ep_min, r)
    state.ep_max = max(state.ep_max, r)
    span = state.ep_max - state.ep_min
    n = (r - state.ep_min) / span if span > 0 else 0.5
    return {"raw": r, "normalised": n, "shaped": n - 1.0}


def shaping_tasks(n_phases: int, single_prompt: bool) -> int:
    """How many micro-tasks a reward is shaped as: one prompt is one task (one calibration, one
    band -- ``banded`` would otherwise squeeze the whole reward into the first of K bands)."""
    return 1 if single_prompt else int(n_phases)


def shaping_phases(phases: np.ndarray, single_prompt: bool) -> np.ndarray:
    """The micro-task each step's reward is shaped under (:func:`shaping_tasks`): the acted one,
    or 0 for a single-prompt reward (no switches, no carry at the rule's switches). Training and
    the reward report both shape through this."""
    phases = np.asarray(phases)
    return np.zeros_like(phases) if single_prompt else phases


class RewardShaper:
    """Shaping state for ``n_envs`` envs (per episode) and the run-level calibration.

    Args:
        cfg: Shaping knobs.
        n_envs: Number of parallel envs.
        n_phases: Number of micro-tasks (the calibration is per micro-task).
    """

    def __init__(self, cfg: ShapingConfig, n_envs: int, n_phases: int):
        self.cfg = cfg
        self.n_envs = n_envs
        self.n_phases = n_phases
        self.states = [initial_state(cfg) for _ in range(n_envs)]
        self.calibration = Calibration(cfg, n_phases) if cfg.mode in CALIBRATED_MODES else None

    def reset(self, env_index: int | None = None) -> None:
        """Fresh episode state for one env (episode start) or all; the calibration stays."""
        idx = range(self.n_envs) if env_index is None else [env_index]
        for i in idx:
            self.states[i] = initial_state(self.cfg)

    def step(self, env_index: int, r: float, phase: int = 0) -> dict[str, float]:
        """Shape one env's raw score ``r`` of a step taken in micro-task ``phase``."""
        mode = self.cfg.mode
        if mode == "none":
            return minmax_step(self.states[env_index], r)
        if mode == "literal":
            return adaptive_step(self.states[env_index], r, self.cfg)
        return calibrated_step(
            self.states[env_index],
            self.calibration,
            r,
            int(phase),
            self.cfg,
            banded=mode == "banded",
        )

    def shape_episode(self, raw, phases) -> list[dict[str, float]]:
        """Shape a whole episode in env slot 0 (the report re-scores recorded episodes)."""
        self.reset(0)
        return [self.step(0, float(r), int(k)) for r, k in zip(raw, phases)]

    def state_dict(self) -> dict:
        """Per-episode states (the episodes in flight)."""
        return {"states": [s.to_dict() for s in self.states]}

    def load_state_dict(self, d: dict) -> None:
        if len(d["states"]) != self.n_envs:
            raise ValueError(f"shaping state has {len(d['states'])} envs, expected {self.n_envs}")
        self.states = [ShapingState.from_dict(s, self.cfg.window) for s in d["states"]]


# -- re-levelling a stored step under the calibration of now (offpolicy.replay_reward: relevel) --

RELEVEL_COLUMNS = ("score", "phase", "carry", "extra", "bonus", "given")
"""What a replay row keeps to be re-levelled: the score shaping read (smoothed, if smoothing),
its micro-task, the carry, the trend and momentum part of the shaped sum, the success bonus, and
the reward as given at step time."""


def relevel_record(terms: dict, phase: int, bonus: float, cfg: ShapingConfig) -> tuple:
    """One shaped step's :data:`RELEVEL_COLUMNS` (all but ``given``) from its shaping terms."""
    trend = terms["trend"]
    trend_term = trend * (cfg.drop_penalty if trend < 0 else 1.0)
    extra = cfg.trend_weight * trend_term + cfg.momentum_weight * terms["momentum"]
    score = terms.get("smoothed", terms["raw"])
    return score, phase, terms.get("carry", 0.0), extra, bonus


def relevel(cols: dict, calib: Calibration, banded: bool, cfg: ShapingConfig):
    """Stored steps' rewards under ``calib`` as it is now: each score's progress from today's
    bounds of its micro-task and, ``calibrated``, today's offsets (the carry and the trend terms
    stay as they were shaped: they belong to the step's episode). ``cols`` holds arrays of
    :data:`RELEVEL_COLUMNS`; returns float32 rewards of their shape. A step re-levelled under
    the calibration it was shaped with gets its reward back (its episode's offsets then equal
    today's)."""
    if cfg.potential_gamma is not None:
        raise ValueError("relevel: a potential-difference reward reads the previous step's level")
    k = calib.n_phases
    bounds = np.array([calib.bounds(j) for j in range(k)], dtype=np.float64)
    phase = cols["phase"].astype(np.int64)
    lo, hi = bounds[phase, 0], bounds[phase, 1]
    span = hi - lo
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(span > 0, np.clip((cols["score"] - lo) / span, 0.0, 1.0), 0.5)
    if banded:
        level, lo_level, hi_level = phase + p, 0.0, float(k)
    else:
        a = np.asarray(calib.offsets(), dtype=np.float64)
        level = a[phase] + p + cols["carry"]
        lo_level, hi_level = float(a.min()), float(a.max()) + 1.0
    n = np.clip((level - lo_level) / (hi_level - lo_level), 0.0, 1.0)
    shaped = np.clip(n + cols["extra"] - 1.0, -1.0, 0.0).astype(np.float32)
    return shaped + cols["bonus"].astype(np.float32)
