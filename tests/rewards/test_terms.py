import numpy as np
import pytest

from rmtl.phases.rule import RuleSelector
from rmtl.rewards.terms import DenseTerm, OracleTerm, StepBatch
from rmtl.tasks.fetch_lift import ALIGN, APPROACH, GRASP, ORACLE_BANDS
from rmtl.tasks.fetch_lift import distance_phase as rule_phase
from tests.fakes import LIFT


def state(grip, obj, fingers=(0.05, 0.05)):
    s = np.zeros(25)
    s[0:3], s[3:6], s[6:9], s[9:11] = grip, obj, np.subtract(obj, grip), fingers
    return s


def batch(states, phases, grasped=None):
    states = np.array(states)
    g = np.zeros(len(states), bool) if grasped is None else np.array(grasped)
    n = len(states)
    facts = {"rest_height": np.full(n, 0.425), "grasped": g, "object_start": np.zeros((n, 3))}
    return StepBatch(states, np.array(phases), None, facts)


def test_rule_bins_at_the_boundaries():
    d = np.array([0.0, 0.039999, 0.04, 0.040001, 0.15, 0.150001, 2.0])
    assert rule_phase(d).tolist() == [GRASP, GRASP, GRASP, ALIGN, ALIGN, APPROACH, APPROACH]
    assert rule_phase(d, bins=(0.02, 0.1)).tolist() == [
        GRASP,
        ALIGN,
        ALIGN,
        ALIGN,
        APPROACH,
        APPROACH,
        APPROACH,
    ]
    s = np.stack([state([1.3, 0.75, 0.5], [1.3, 0.75, 0.5 - x]) for x in (0.03, 0.1, 0.3)])
    assert RuleSelector(LIFT).select(s, np.ones(3, bool)).tolist() == [GRASP, ALIGN, APPROACH]


def test_dense_is_negative_distance():
    b = batch([state([1.3, 0.75, 0.5], [1.3, 0.75, 0.425])], [0])
    r, extra = DenseTerm(LIFT)(b)
    assert r[0] == pytest.approx(-0.075)


def test_oracle_bands_are_ordered_and_respected():
    assert ORACLE_BANDS[APPROACH][1] <= ORACLE_BANDS[ALIGN][0]
    assert ORACLE_BANDS[ALIGN][1] <= ORACLE_BANDS[GRASP][0]
    rng = np.random.default_rng(0)
    obj = np.array([1.3, 0.75, 0.425])
    sts = [
        state(obj + rng.uniform(-0.4, 0.4, 3), obj + [0, 0, rng.uniform(0, 0.1)])
        for _ in range(100)
    ]
    for p in (APPROACH, ALIGN, GRASP):
        r, _ = OracleTerm(LIFT)(batch(sts, [p] * 100, rng.random(100) < 0.5))
        lo, hi = ORACLE_BANDS[p]
        assert np.all((r >= lo) & (r <= hi))


def test_oracle_never_drops_when_the_micro_task_advances():
    obj = np.array([1.3, 0.75, 0.425])
    # the gripper crosses the 0.15 m approach/align edge, then the 0.04 m align/grasp edge
    for d in (0.151, 0.149, 0.041, 0.039):
        s = state(obj + [0, 0, d], obj)
        before = rule_phase(np.array([d + 0.01]))[0]  # the phase it acted in
        after = rule_phase(np.array([d]))[0]
        r_before, _ = OracleTerm(LIFT)(batch([s], [before]))
        r_after, _ = OracleTerm(LIFT)(batch([s], [after]))
        assert r_after[0] >= r_before[0]


def test_oracle_progress_increases_towards_the_goal_of_each_micro_task():
    obj = np.array([1.3, 0.75, 0.425])
    far, near = state(obj + [0.3, 0, 0.2], obj), state(obj + [0.05, 0, 0.06], obj)
    r, _ = OracleTerm(LIFT)(batch([far, near], [APPROACH, APPROACH]))
    assert r[1] > r[0]
    loose, tight = state(obj + [0.08, 0, 0], obj), state(obj + [0.01, 0, 0], obj)
    r, _ = OracleTerm(LIFT)(batch([loose, tight], [ALIGN, ALIGN]))
    assert r[1] > r[0]
    low, high = state(obj, obj), state(obj + [0, 0, 0.04], obj + [0, 0, 0.04], (0.025, 0.025))
    r, _ = OracleTerm(LIFT)(batch([low, high], [GRASP, GRASP], [True, True]))
    assert r[1] > r[0] and r[1] == pytest.approx(-0.3 + 0.3 * (0.3 + 0.2 + 0.5 * 0.8))
    # lifting a cube held 4 cm off-centre pays far less than lifting it centred
    off = state(obj + [0.04, 0, 0.04], obj + [0, 0, 0.04], (0.025, 0.025))
    r_off, _ = OracleTerm(LIFT)(batch([off], [GRASP], [True]))
    assert r_off[0] < r[1] - 0.1
