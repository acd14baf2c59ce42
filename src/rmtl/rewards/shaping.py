"""Reward shaping of the raw aggregated VLM score (SPEC "Reward shaping").

The paper names the knobs (initial bounds 0.45/0.70, adaptation rate 0.01, window 3, trend and
momentum weights 0.3/0.3, drop penalty x2, output in [-1, 0]); SPEC pins the formula:

* ``w`` = the last ``window`` raw rewards (including this one);
  ``lo += rate * (min(w) - lo)`` if ``min(w) < lo``; ``hi += rate * (max(w) - hi)`` if ``max(w) > hi``
  (bounds only widen toward what was seen, and ``hi - lo >= min_range``);
* ``n = clip((r - lo) / (hi - lo), 0, 1)``;
* ``trend = n - mean(previous window of n)`` (0 at the first step);
  ``momentum = decay * momentum + (1 - decay) * trend``;
* ``s = n + trend_weight * trend' + momentum_weight * momentum`` where ``trend' = drop_penalty *
  trend`` if ``trend < 0`` else ``trend``;
* output ``clip(s - 1, -1, 0)``.

The success bonus is added after shaping (by the reward wrapper). State is per env and reset at
each episode start. Mode ``none`` is a running per-episode min-max to [-1, 0] (causal: it only
uses rewards seen so far in the episode; a fresh episode's first step maps to the midpoint).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from rmtl.config.schema import ShapingConfig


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

    def to_dict(self) -> dict:
        return {
            "lo": self.lo,
            "hi": self.hi,
            "raw": list(self.raw),
            "norm": list(self.norm),
            "momentum": self.momentum,
            "ep_min": self.ep_min,
            "ep_max": self.ep_max,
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
        )


def initial_state(cfg: ShapingConfig) -> ShapingState:
    return ShapingState(
        lo=cfg.init_lo,
        hi=cfg.init_hi,
        raw=deque(maxlen=cfg.window),
        norm=deque(maxlen=cfg.window),
    )


def adaptive_step(state: ShapingState, r: float, cfg: ShapingConfig) -> dict[str, float]:
    """One step of the adaptive shaping; mutates ``state``, returns every term by name.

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
    trend = n - sum(state.norm) / len(state.norm) if state.norm else 0.0
    state.norm.append(n)
    state.momentum = cfg.momentum_decay * state.momentum + (1.0 - cfg.momentum_decay) * trend
    trend_term = trend * (cfg.drop_penalty if trend < 0 else 1.0)
    s = n + cfg.trend_weight * trend_term + cfg.momentum_weight * state.momentum
    shaped = min(max(s - 1.0, -1.0), 0.0)
    return {
        "raw": r,
        "lo": state.lo,
        "hi": state.hi,
        "normalised": n,
        "trend": trend,
        "momentum": state.momentum,
        "shaped": shaped,
    }


def minmax_step(state: ShapingState, r: float) -> dict[str, float]:
    """Running per-episode min-max to [-1, 0] (the ``none`` ablation)."""
    state.ep_min = min(state.ep_min, r)
    state.ep_max = max(state.ep_max, r)
    span = state.ep_max - state.ep_min
    n = (r - state.ep_min) / span if span > 0 else 0.5
    return {"raw": r, "normalised": n, "shaped": n - 1.0}


class RewardShaper:
    """Shaping state for ``n_envs`` envs.

    Args:
        cfg: Shaping knobs.
        n_envs: Number of parallel envs.
    """

    def __init__(self, cfg: ShapingConfig, n_envs: int):
        self.cfg = cfg
        self.n_envs = n_envs
        self.states = [initial_state(cfg) for _ in range(n_envs)]

    def reset(self, env_index: int | None = None) -> None:
        """Fresh state for one env (episode start) or all."""
        idx = range(self.n_envs) if env_index is None else [env_index]
        for i in idx:
            self.states[i] = initial_state(self.cfg)

    def step(self, env_index: int, r: float) -> dict[str, float]:
        if self.cfg.mode == "none":
            return minmax_step(self.states[env_index], r)
        return adaptive_step(self.states[env_index], r, self.cfg)

    def state_dict(self) -> dict:
        return {"states": [s.to_dict() for s in self.states]}

    def load_state_dict(self, d: dict) -> None:
        if len(d["states"]) != self.n_envs:
            raise ValueError(f"shaping state has {len(d['states'])} envs, expected {self.n_envs}")
        self.states = [ShapingState.from_dict(s, self.cfg.window) for s in d["states"]]
