"""Stage 2's learned micro-task manager, its REINFORCE loss, segments and BC warm start.

The manager is an MLP (default [128, 128], tanh) over the worker's *normalised* task state with a
softmax over the K micro-tasks. It decides at every episode start and then every H steps, holding
its choice in between; that choice drives both the worker's phase one-hot and the prompt that
scores the step (it is a :class:`~rmtl.phases.base.Selector`).

Training (docs/method.md, "Stage 2"):

* exploration: with probability epsilon a uniform micro-task, else a sample from pi_M; greedy
  argmax at evaluation;
* segments are per env: a decision opens one; it closes after H steps, at the episode's end
  (shorter) or at the rollout's end (closed there; the rest of that hold belongs to no segment);
  R_seg is the undiscounted sum of the step rewards in it, success bonus included;
* after each PPO rollout one Adam step on
  ``-mean(log pi(a|s) * A) - c_H * mean(H[pi(.|s)]) + c_KL * mean(-log pi(rule label | s))``
  with A the z-score of R_seg within the rollout (A = R - mean when the std is below 1e-8); the
  log-probability is that of pi_M for the executed choice, recomputed with gradient.

That z-score compares segments of *different* states: a segment near the cube returns more than
one far from it whatever was chosen. ``selector.baseline: value`` (not the paper's) subtracts a
learned state value first, A = z(R_seg - V(s)), with V an MLP of the manager's widths fitted to
the segment returns by ``baseline_updates`` full-batch Adam steps per rollout (after A is taken).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from rmtl.errors import RmtlError

ZSCORE_EPS = 1e-8


class ManagerNet(nn.Module):
    """MLP + softmax logits over micro-tasks."""

    def __init__(self, obs_dim: int, n_phases: int, hidden=(128, 128)):
        super().__init__()
        layers: list[nn.Module] = []
        d = obs_dim
        for h in hidden:
            layers += [nn.Linear(d, h), nn.Tanh()]
            d = h
        layers.append(nn.Linear(d, n_phases))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def zscore(returns: np.ndarray) -> np.ndarray:
    """Advantages from segment returns: z-score, or ``R - mean`` when the std is below 1e-8."""
    r = np.asarray(returns, dtype=np.float64)
    if len(r) == 0:
        return r
    c = r - r.mean()
    sd = r.std()
    return c / sd if sd >= ZSCORE_EPS else c


def manager_loss(
    logits: torch.Tensor,
    actions: torch.Tensor,
    advantages: torch.Tensor,
    rule_labels: torch.Tensor,
    entropy_coef: float,
    kl_coef: float,
) -> tuple[torch.Tensor, dict[str, float]]:
    """The Stage-2 loss on a batch of decision states; returns (loss, its terms)."""
    logp_all = torch.log_softmax(logits, dim=-1)
    logp = logp_all.gather(1, actions[:, None]).squeeze(1)
    pg = -(logp * advantages).mean()
    entropy = -(logp_all.exp() * logp_all).sum(-1).mean()
    kl = -logp_all.gather(1, rule_labels[:, None]).squeeze(1).mean()  # KL(one-hot rule || pi)
    loss = pg - entropy_coef * entropy + kl_coef * kl
    return loss, {
        "pg_loss": float(pg.detach()),
        "entropy": float(entropy.detach()),
        "kl_to_rule": float(kl.detach()),
        "loss": float(loss.detach()),
    }


class ManagerSelector:
    """The manager as a :class:`~rmtl.phases.base.Selector`.

    Args:
        task: The task spec (K, the input size and the rule come from it; required).
        hidden: Hidden widths.
        hold: H, env steps a decision is held.
        epsilon: epsilon-greedy probability while training.
        seed: Seed of the exploration RNG and of the network's initial weights.
        bins: The rule's thresholds (labels for BC and the KL anchor; None: the task's).
    """

    stateful = True

    def __init__(
        self,
        task,
        hidden=(128, 128),
        hold: int = 3,
        epsilon: float = 0.2,
        seed: int = 0,
        bins=None,
    ):
        from rmtl.phases.rule import RuleSelector

        self._rule = RuleSelector(task, bins)
        self.task = self._rule.task
        self.n_phases = self.task.n_phases
        self.obs_dim = self.task.state_dim
        self.hold = int(hold)
        self.epsilon = float(epsilon)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.net = ManagerNet(self.obs_dim, self.n_phases, tuple(hidden))
        self.rng = np.random.default_rng(seed)
        self.training = True
        self.guide: str | None = None  # "rule": follow the rule's labels (BC data collection)
        # the worker's frozen observation normaliser (for the manager's input)
        self.obs_mean = np.zeros(self.obs_dim)
        self.obs_var = np.ones(self.obs_dim)
        self.clip = 10.0
        self.reset(1)

    # -- input ------------------------------------------------------------------------------------
    def set_normalizer(self, mean, var, clip: float = 10.0) -> None:
        self.obs_mean = np.asarray(mean, dtype=np.float64).copy()
        self.obs_var = np.asarray(var, dtype=np.float64).copy()
        self.clip = float(clip)

    def normalise(self, states: np.ndarray) -> np.ndarray:
        z = (np.asarray(states, dtype=np.float64) - self.obs_mean) / np.sqrt(self.obs_var + 1e-8)
        return np.clip(z, -self.clip, self.clip)

    def logits(self, states: np.ndarray) -> torch.Tensor:
        return self.net(torch.as_tensor(self.normalise(states), dtype=torch.float32))

    def probs(self, states: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return torch.softmax(self.logits(states), -1).double().numpy()

    # -- Selector ---------------------------------------------------------------------------------
    def reset(self, n_envs: int) -> None:
        self.held = np.zeros(n_envs, dtype=np.int64)
        self.steps_left = np.zeros(n_envs, dtype=np.int64)
        self.last_decision = np.ones(n_envs, dtype=bool)
        self.last_logp = np.zeros(n_envs)

    def _choose(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Choices and log pi_M(choice) for decision states."""
        p = self.probs(states)
        n = len(states)
        if self.guide == "rule":
            a = self._rule.label(states)
        elif not self.training:
            a = p.argmax(-1)
        else:
            explore = self.rng.random(n) < self.epsilon
            uniform = self.rng.integers(0, self.n_phases, size=n)
            sampled = np.array([self.rng.choice(self.n_phases, p=pi / pi.sum()) for pi in p])
            a = np.where(explore, uniform, sampled)
        logp = np.log(np.maximum(p[np.arange(n), a], 1e-12))
        return a.astype(np.int64), logp

    def select(self, states: np.ndarray, episode_start: np.ndarray) -> np.ndarray:
        states = np.asarray(states)
        n = len(states)
        if len(self.held) != n:
            self.reset(n)
        decide = np.asarray(episode_start, dtype=bool) | (self.steps_left <= 0)
        self.steps_left = self.steps_left - 1
        self.last_logp = np.zeros(n)
        if decide.any():
            idx = np.flatnonzero(decide)
            a, logp = self._choose(states[idx])
            self.held[idx] = a
            self.steps_left[idx] = self.hold - 1
            self.last_logp[idx] = logp
        self.last_decision = decide
        return self.held.copy()

    def peek(self, states: np.ndarray, env_idx: np.ndarray) -> np.ndarray:
        return self.held[np.asarray(env_idx, dtype=np.int64)].copy()

    def get_episode_state(self) -> dict:
        return {
            "held": self.held.copy(),
            "steps_left": self.steps_left.copy(),
            "last_decision": np.asarray(self.last_decision, dtype=bool).copy(),
            "last_logp": np.asarray(self.last_logp, dtype=np.float64).copy(),
        }

    def set_episode_state(self, state: dict) -> None:
        self.held = np.asarray(state["held"], dtype=np.int64).copy()
        self.steps_left = np.asarray(state["steps_left"], dtype=np.int64).copy()
        self.last_decision = np.asarray(state["last_decision"], dtype=bool).copy()
        self.last_logp = np.asarray(state["last_logp"], dtype=np.float64).copy()

    def state_dict(self) -> dict:
        return {
            "net": {k: v.detach().clone() for k, v in self.net.state_dict().items()},
            "rng": self.rng.bit_generator.state,
            "training": self.training,
            "obs_mean": self.obs_mean.copy(),
            "obs_var": self.obs_var.copy(),
            "clip": self.clip,
            "hold": self.hold,
            "epsilon": self.epsilon,
            "bins": list(self.bins),
        }

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict({k: torch.as_tensor(v) for k, v in state["net"].items()})
        self.rng.bit_generator.state = state["rng"]
        self.training = bool(state["training"])
        self.set_normalizer(state["obs_mean"], state["obs_var"], state["clip"])
        self.hold = int(state["hold"])
        self.epsilon = float(state["epsilon"])
        self.bins = tuple(state["bins"])

    @property
    def bins(self) -> tuple[float, ...]:
        return self._rule.bins

    @bins.setter
    def bins(self, value) -> None:
        self._rule.bins = tuple(value)


@dataclass
class Segment:
    state: np.ndarray
    action: int
    rule: int
    ret: float = 0.0
    steps: int = 0


@dataclass
class SegmentTracker:
    """Per-env segments from the phase wrapper's ``info`` (see the module docstring).

    Feed every step with :meth:`step`; :meth:`close_all` at the rollout's end returns the
    rollout's closed segments and starts the next rollout with none open.
    """

    n_envs: int
    return_key: str = "reward"  # "reward": the step reward; "rule_reward": info["rmtl/rule_reward"]
    open: list = field(default_factory=list)
    closed: list = field(default_factory=list)

    def __post_init__(self):
        if not self.open:
            self.open = [None] * self.n_envs

    def step(self, rewards, dones, infos) -> None:
        for i, info in enumerate(infos):
            if info.get("rmtl/decision", False):
                if self.open[i] is not None:
                    self.closed.append(self.open[i])
                self.open[i] = Segment(
                    np.asarray(info["rmtl/decision_state"], dtype=np.float64).copy(),
                    int(info["rmtl/phase"]),
                    int(info["rmtl/rule_phase"]),
                )
            seg = self.open[i]
            if seg is not None:
                r = rewards[i] if self.return_key == "reward" else info["rmtl/rule_reward"]
                seg.ret += float(r)
                seg.steps += 1
            if dones[i] and seg is not None:
                self.closed.append(seg)
                self.open[i] = None

    def close_all(self) -> list[Segment]:
        out = self.closed + [s for s in self.open if s is not None]
        self.open = [None] * self.n_envs
        self.closed = []
        return out

    def state_dict(self) -> dict:
        def enc(s):
            return None if s is None else [s.state, s.action, s.rule, s.ret, s.steps]

        return {"open": [enc(s) for s in self.open], "closed": [enc(s) for s in self.closed]}

    def load_state_dict(self, state: dict) -> None:
        def dec(x):
            return (
                None
                if x is None
                else Segment(np.asarray(x[0]), int(x[1]), int(x[2]), float(x[3]), int(x[4]))
            )

        self.open = [dec(x) for x in state["open"]]
        self.closed = [dec(x) for x in state["closed"]]


class ValueBaseline:
    """V(s) for the manager's advantages: an MLP over the normalised state, fitted by MSE to
    segment returns (``selector.baseline: value``)."""

    def __init__(
        self,
        hidden=(128, 128),
        lr: float = 3e-4,
        updates: int = 10,
        seed: int = 0,
        *,
        obs_dim: int,
    ):
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed + 1)  # not the manager's initial weights
            self.net = ManagerNet(obs_dim, 1, tuple(hidden))
        self.opt = torch.optim.Adam(self.net.parameters(), lr=lr)
        self.updates = int(updates)

    def __call__(self, x: torch.Tensor) -> np.ndarray:
        with torch.no_grad():
            return self.net(x).squeeze(-1).double().numpy()

    def fit(self, x: torch.Tensor, returns: np.ndarray) -> float:
        """``updates`` full-batch Adam steps; returns the MSE before them."""
        y = torch.as_tensor(returns, dtype=torch.float32)
        first = float("nan")
        for i in range(self.updates):
            loss = nn.functional.mse_loss(self.net(x).squeeze(-1), y)
            if i == 0:
                first = float(loss.detach())
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
        return first

    def state_dict(self) -> dict:
        return {
            "net": {k: v.detach().clone() for k, v in self.net.state_dict().items()},
            "opt": _opt_state(self.opt),
        }

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict({k: torch.as_tensor(v) for k, v in state["net"].items()})
        _load_opt_state(self.opt, state["opt"])


def _opt_state(opt: torch.optim.Optimizer) -> dict:
    # a copy (the optimiser's own tensors change in place with every step); its per-parameter
    # state is keyed by int: store str keys
    sd = copy.deepcopy(opt.state_dict())
    return {"state": {str(k): v for k, v in sd["state"].items()}, "groups": sd["param_groups"]}


def _load_opt_state(opt: torch.optim.Optimizer, state: dict) -> None:
    opt.load_state_dict(
        {"state": {int(k): v for k, v in state["state"].items()}, "param_groups": state["groups"]}
    )


class ManagerLearner:
    """The manager's optimiser and its REINFORCE update (one Adam step per rollout), with an
    optional learned state-value baseline (:class:`ValueBaseline`)."""

    def __init__(
        self,
        manager: ManagerSelector,
        lr: float,
        entropy_coef: float,
        kl_coef: float,
        baseline: ValueBaseline | None = None,
    ):
        self.manager = manager
        self.opt = torch.optim.Adam(manager.net.parameters(), lr=lr)
        self.entropy_coef = float(entropy_coef)
        self.kl_coef = float(kl_coef)
        self.baseline = baseline
        self.updates = 0

    def update(self, segments: list[Segment]) -> dict[str, float | None]:
        if not segments:
            return {}
        states = np.stack([s.state for s in segments])
        rets = np.array([s.ret for s in segments])
        extra: dict[str, float | None] = {}
        if self.baseline is None:
            adv = zscore(rets)
        else:
            x = torch.as_tensor(self.manager.normalise(states), dtype=torch.float32)
            values = self.baseline(x)
            adv = zscore(rets - values)
            var = rets.var()
            extra = {
                "baseline_mse": self.baseline.fit(x, rets),
                # share of the returns' variance the state value explains (before the fit)
                "baseline_explained_variance": (
                    float(1 - np.var(rets - values) / var) if var > 0 else None
                ),
            }
        logits = self.manager.logits(states)
        loss, info = manager_loss(
            logits,
            torch.as_tensor([s.action for s in segments]),
            torch.as_tensor(adv, dtype=torch.float32),
            torch.as_tensor([s.rule for s in segments]),
            self.entropy_coef,
            self.kl_coef,
        )
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        self.updates += 1
        agree = float(np.mean([s.action == s.rule for s in segments]))
        return {
            **info,
            **extra,
            "segments": len(segments),
            "segment_return_mean": float(rets.mean()),
            "segment_return_std": float(rets.std()),
            "segment_agreement": agree,
        }

    def state_dict(self) -> dict:
        out = {"opt": _opt_state(self.opt), "updates": self.updates}
        if self.baseline is not None:
            out["baseline"] = self.baseline.state_dict()
        return out

    def load_state_dict(self, state: dict) -> None:
        _load_opt_state(self.opt, state["opt"])
        self.updates = int(state["updates"])
        if self.baseline is not None:
            if "baseline" not in state:
                raise RmtlError(
                    "this checkpoint's manager has no value baseline (selector.baseline)"
                )
            self.baseline.load_state_dict(state["baseline"])


def behaviour_clone(
    manager: ManagerSelector,
    states: np.ndarray,
    labels: np.ndarray,
    updates: int,
    batch_size: int,
    lr: float,
    seed: int = 0,
    progress: bool = False,
) -> float:
    """Cross-entropy of the manager on (state, rule label) pairs; returns the final accuracy."""
    if updates <= 0 or len(states) == 0:
        return float("nan")
    opt = torch.optim.Adam(manager.net.parameters(), lr=lr)
    rng = np.random.default_rng(seed)
    x = torch.as_tensor(manager.normalise(states), dtype=torch.float32)
    y = torch.as_tensor(np.asarray(labels, dtype=np.int64))
    it = range(updates)
    if progress:
        from tqdm import tqdm

        from rmtl.run.logs import bar_interval

        it = tqdm(it, desc="BC warm start", unit="upd", leave=False, mininterval=bar_interval())
    for _ in it:
        idx = torch.as_tensor(rng.integers(0, len(x), size=min(batch_size, len(x))))
        loss = nn.functional.cross_entropy(manager.net(x[idx]), y[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return float((manager.net(x).argmax(-1) == y).float().mean())
