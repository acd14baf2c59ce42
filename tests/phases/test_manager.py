"""The Stage-2 manager's pieces against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

from rmtl.errors import RmtlError
from rmtl.phases.manager import (
    ManagerLearner,
    ManagerSelector,
    Segment,
    SegmentTracker,
    ValueBaseline,
    behaviour_clone,
    manager_loss,
    zscore,
)
from rmtl.phases.rule import RuleSelector
from rmtl.phases.vec_phase import VecPhaseWrapper
from rmtl.tasks.fetch_lift import distance_phase as rule_phase
from tests.fakes import LIFT, FakeLiftEnv


def test_loss_on_a_tiny_batch_by_hand():
    logits = torch.tensor([[0.0, 0.0, 0.0], [math.log(2.0), 0.0, 0.0]])
    actions = torch.tensor([0, 1])
    adv = torch.tensor([1.0, -1.0])
    rule = torch.tensor([2, 0])
    loss, terms = manager_loss(logits, actions, adv, rule, entropy_coef=0.01, kl_coef=0.3)
    # pi_1 = [1/3, 1/3, 1/3]; pi_2 = [1/2, 1/4, 1/4]
    pg = -(math.log(1 / 3) * 1.0 + math.log(1 / 4) * -1.0) / 2
    h1 = math.log(3)
    h2 = -(0.5 * math.log(0.5) + 2 * 0.25 * math.log(0.25))
    ent = (h1 + h2) / 2
    kl = -(math.log(1 / 3) + math.log(1 / 2)) / 2  # -log pi(rule label)
    assert terms["pg_loss"] == pytest.approx(pg, rel=1e-6)
    assert terms["entropy"] == pytest.approx(ent, rel=1e-6)
    assert terms["kl_to_rule"] == pytest.approx(kl, rel=1e-6)
    assert float(loss) == pytest.approx(pg - 0.01 * ent + 0.3 * kl, rel=1e-6)


def test_zscore_and_its_zero_std_case():
    np.testing.assert_allclose(zscore([1.0, 3.0]), [-1.0, 1.0])
    np.testing.assert_allclose(zscore([2.0, 2.0, 2.0]), [0.0, 0.0, 0.0])  # sigma = 0: R - mean
    np.testing.assert_allclose(zscore([5.0]), [0.0])
    r = np.array([1.0, 1.0 + 1e-10])  # sigma below 1e-8: centred, not blown up
    np.testing.assert_allclose(zscore(r), r - r.mean())


def test_decisions_are_held_for_h_steps_and_renewed_at_episode_start():
    m = ManagerSelector(LIFT, hold=3, epsilon=0.0, seed=0)
    m.reset(2)
    s = np.zeros((2, 25))
    decisions = []
    for t in range(8):
        start = np.array([t == 0, t in (0, 4)])
        m.select(s, start)
        decisions.append(m.last_decision.tolist())
    d0 = [d[0] for d in decisions]
    d1 = [d[1] for d in decisions]
    assert d0 == [True, False, False, True, False, False, True, False]
    assert d1 == [True, False, False, True, True, False, False, True]  # reset at t=4


def test_held_choice_is_kept_between_decisions():
    m = ManagerSelector(LIFT, hold=3, epsilon=1.0, seed=1)  # uniform: choices change at decisions
    m.reset(64)
    s = np.random.default_rng(0).normal(size=(64, 25))
    a0 = m.select(s, np.ones(64, bool))
    assert (m.select(s, np.zeros(64, bool)) == a0).all()
    assert (m.select(s, np.zeros(64, bool)) == a0).all()
    assert np.isnan(m.last_logp).sum() == 0 and (m.last_logp == 0).all()  # no decision: 0
    m.select(s, np.zeros(64, bool))
    assert m.last_decision.all()
    assert (m.peek(s[:3], np.array([5, 6, 7])) == m.held[5:8]).all()


def test_epsilon_greedy_frequency():
    # a manager certain of micro-task 0: only exploration picks 1 or 2 (each with eps / 3)
    m = ManagerSelector(LIFT, epsilon=0.2, hold=1, seed=3)
    with torch.no_grad():
        last = m.net.net[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([50.0, 0.0, 0.0]))
    n = 20000
    m.reset(n)
    a = m.select(np.zeros((n, 25)), np.ones(n, bool))
    other = np.mean(a != 0)
    assert other == pytest.approx(0.2 * 2 / 3, abs=0.012)
    m.training = False
    assert (m.select(np.zeros((n, 25)), np.ones(n, bool)) == 0).all()  # greedy at evaluation


def test_logp_is_that_of_pi_m_for_the_executed_choice():
    m = ManagerSelector(LIFT, epsilon=0.5, hold=1, seed=4)
    s = np.random.default_rng(1).normal(size=(200, 25))
    m.reset(200)
    a = m.select(s, np.ones(200, bool))
    p = m.probs(s)
    np.testing.assert_allclose(m.last_logp, np.log(p[np.arange(200), a]), rtol=1e-6)


def _info(decision, phase=0, rule=0, state=None, rr=0.0):
    d = {"rmtl/decision": decision, "rmtl/phase": phase, "rmtl/rule_phase": rule}
    if decision:
        d["rmtl/decision_state"] = np.zeros(25) if state is None else state
    d["rmtl/rule_reward"] = rr
    return d


def test_segments_close_at_h_at_episode_end_and_at_the_rollout_boundary():
    tr = SegmentTracker(1)
    # decision (phase 2), 2 held steps, new decision (phase 1), episode ends on its 2nd step
    tr.step([1.0], [False], [_info(True, phase=2, rule=1)])
    tr.step([2.0], [False], [_info(False)])
    tr.step([3.0], [False], [_info(False)])
    tr.step([10.0], [False], [_info(True, phase=1, rule=1)])
    tr.step([20.0], [True], [_info(False)])  # episode end: closed, shorter
    tr.step([0.5], [False], [_info(True, phase=0, rule=0)])  # next episode's first decision
    segs = tr.close_all()  # rollout end: the open one is closed there
    assert [(s.action, s.rule, s.ret, s.steps) for s in segs] == [
        (2, 1, 6.0, 3),
        (1, 1, 30.0, 2),
        (0, 0, 0.5, 1),
    ]
    # the rest of that hold, in the next rollout, belongs to no segment
    tr.step([7.0], [False], [_info(False)])
    assert tr.close_all() == []


def test_rule_reward_segments_read_the_choice_invariant_return():
    tr = SegmentTracker(1, return_key="rule_reward")
    tr.step([9.0], [False], [_info(True, rr=1.5)])
    tr.step([9.0], [True], [_info(False, rr=-0.5)])
    assert [s.ret for s in tr.close_all()] == [1.0]


def test_segment_tracker_state_round_trip():
    tr = SegmentTracker(2)
    tr.step([1.0, 2.0], [False, True], [_info(True, 1, 1), _info(True, 2, 0)])
    tr2 = SegmentTracker(2)
    tr2.load_state_dict(tr.state_dict())
    a, b = tr.close_all(), tr2.close_all()
    assert [(s.action, s.ret, s.steps) for s in a] == [(s.action, s.ret, s.steps) for s in b]


def test_bc_reaches_high_accuracy_on_rule_labels():
    rng = np.random.default_rng(0)
    s = np.zeros((3000, 25))
    rel = rng.uniform(-0.3, 0.3, size=(3000, 3)) * rng.uniform(0, 1, size=(3000, 1))
    s[:, 6:9] = rel
    y = rule_phase(np.linalg.norm(rel, axis=1))
    m = ManagerSelector(LIFT, seed=0)
    m.set_normalizer(s.mean(0), s.var(0) + 1e-6)
    acc = behaviour_clone(m, s, y, updates=1500, batch_size=64, lr=1e-3, seed=0)
    assert acc >= 0.95


def test_reinforce_step_moves_probability_toward_the_better_choice():
    m = ManagerSelector(LIFT, seed=0, epsilon=0.0)
    learner = ManagerLearner(m, lr=1e-2, entropy_coef=0.0, kl_coef=0.0)
    s = np.zeros(25)
    segs = [Segment(s, 2, 0, ret=1.0), Segment(s, 0, 0, ret=0.0)] * 8
    p0 = m.probs(s[None])[0]
    for _ in range(20):
        learner.update(segs)
    p1 = m.probs(s[None])[0]
    assert p1[2] > p0[2] and p1[0] < p0[0]


class FixedValues:
    """A stand-in baseline with known values, recording what it is fitted to."""

    def __init__(self, values):
        self.values = np.asarray(values, dtype=np.float64)
        self.fitted = None

    def __call__(self, x):
        return self.values

    def fit(self, x, returns):
        self.fitted = np.asarray(returns)
        return 0.0


def test_the_value_baseline_advantage_is_the_zscore_of_return_minus_value():
    m = ManagerSelector(LIFT, seed=0)
    rets, values, acts = [3.0, 1.0, 2.0], [2.5, 0.0, 2.0], [0, 1, 2]
    rng = np.random.default_rng(0)
    segs = [Segment(rng.normal(size=25), a, 0, ret=r) for a, r in zip(acts, rets)]
    states = np.stack([s.state for s in segs])
    with torch.no_grad():
        logp = torch.log_softmax(m.logits(states), -1).numpy()
    base = FixedValues(values)
    out = ManagerLearner(m, lr=1e-3, entropy_coef=0.0, kl_coef=0.0, baseline=base).update(segs)
    resid = np.array(rets) - np.array(values)  # [0.5, 1.0, 0.0]
    adv = (resid - resid.mean()) / resid.std()
    by_hand = -np.mean(logp[np.arange(3), acts] * adv)
    assert out["pg_loss"] == pytest.approx(by_hand, rel=1e-5)
    # and not the paper's advantage (z-score of the returns alone)
    paper = -np.mean(logp[np.arange(3), acts] * zscore(rets))
    assert abs(by_hand - paper) > 1e-3
    np.testing.assert_array_equal(base.fitted, rets)  # V is fitted to the segment returns
    ev = 1 - np.var(resid) / np.var(rets)
    assert out["baseline_explained_variance"] == pytest.approx(ev)


def test_the_value_baseline_learns_a_state_dependent_return():
    rng = np.random.default_rng(1)
    states = rng.normal(size=(256, 25))
    rets = 2.0 * states[:, 0] + 1.0  # the return is a function of the state alone
    b = ValueBaseline(hidden=(32, 32), lr=1e-2, updates=20, seed=0, obs_dim=LIFT.state_dim)
    x = torch.as_tensor(states, dtype=torch.float32)
    first = b.fit(x, rets)
    for _ in range(10):
        last = b.fit(x, rets)
    assert last < 0.05 * first
    resid = rets - b(x)
    assert 1 - resid.var() / rets.var() > 0.95


def test_learner_with_a_baseline_round_trips_and_continues_identically():
    rng = np.random.default_rng(3)
    segs = [
        Segment(rng.normal(size=25), int(a), 0, ret=float(r))
        for a, r in zip(rng.integers(0, 3, 12), rng.normal(size=12))
    ]

    def make(seed):
        m = ManagerSelector(LIFT, seed=seed)
        return ManagerLearner(
            m, 1e-2, 0.01, 0.3, ValueBaseline((16,), 1e-2, 3, seed=seed, obs_dim=LIFT.state_dim)
        )

    a = make(0)
    a.update(segs)
    saved_m, saved_l = a.manager.state_dict(), a.state_dict()
    b = make(7)
    b.manager.load_state_dict(saved_m)
    b.load_state_dict(saved_l)
    for _ in range(3):
        assert a.update(segs) == b.update(segs)
    for pa, pb in zip(a.baseline.net.parameters(), b.baseline.net.parameters()):
        torch.testing.assert_close(pa, pb, rtol=0, atol=0)
    with pytest.raises(RmtlError, match="no value baseline"):
        make(0).load_state_dict(ManagerLearner(ManagerSelector(LIFT), 1e-2, 0.0, 0.0).state_dict())


def test_manager_state_round_trip_continues_identically():
    m = ManagerSelector(LIFT, seed=5)
    m.reset(4)
    s = np.random.default_rng(2).normal(size=(4, 25))
    m.select(s, np.ones(4, bool))
    saved, ep = m.state_dict(), m.get_episode_state()
    m2 = ManagerSelector(LIFT, seed=99)
    m2.load_state_dict(saved)
    m2.set_episode_state(ep)
    for _ in range(6):
        np.testing.assert_array_equal(
            m.select(s, np.zeros(4, bool)), m2.select(s, np.zeros(4, bool))
        )


def test_phase_wrapper_reports_the_acted_choice_and_holds_it_for_terminal_observations():
    venv = DummyVecEnv([lambda: FakeLiftEnv(horizon=4) for _ in range(2)])
    m = ManagerSelector(LIFT, hold=3, epsilon=1.0, seed=0)
    w = VecPhaseWrapper(venv, m)
    obs = w.reset()
    for t in range(4):
        acted = w.phases
        assert (obs["phase"].argmax(1) == acted).all()
        obs, _, dones, infos = w.step(np.zeros((2, 4)))
        assert [i["rmtl/phase"] for i in infos] == acted.tolist()
        assert [i["rmtl/decision"] for i in infos] == [t % 3 == 0] * 2
    assert dones.all()
    for info in infos:  # a stateful selector's terminal answer is its held choice
        assert info["terminal_observation"]["phase"].argmax() == info["rmtl/phase"]
    # the rule, stateless, answers for the terminal state itself
    assert RuleSelector(LIFT).peek(np.zeros((1, 25)), np.array([0])).tolist() == [2]
