import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rmtl.config.schema import ShapingConfig
from rmtl.rewards.shaping import RewardShaper, adaptive_step, initial_state, minmax_step

CFG = ShapingConfig()


def run(seq, cfg=CFG):
    state = initial_state(cfg)
    return [adaptive_step(state, r, cfg) for r in seq]


def test_hand_worked_sequence():
    out = run([0.6, 0.7, 0.5, 0.3, 0.9, 0.6])
    # t1: bounds untouched (0.45, 0.70); n = 0.15/0.25 = 0.6; no history: trend 0, momentum 0
    assert out[0]["normalised"] == pytest.approx(0.6)
    assert out[0]["trend"] == 0 and out[0]["momentum"] == 0
    assert out[0]["shaped"] == pytest.approx(0.6 - 1)
    # t2: n = 1; trend = 1 - 0.6 = 0.4; momentum = 0.3 * 0.4 = 0.12; s = 1 + 0.12 + 0.036 -> 0
    assert out[1]["trend"] == pytest.approx(0.4)
    assert out[1]["momentum"] == pytest.approx(0.12)
    assert out[1]["shaped"] == 0.0
    # t3: n = 0.2; trend = 0.2 - mean(0.6, 1) = -0.6 (counted x2); momentum = 0.084 - 0.18
    assert out[2]["trend"] == pytest.approx(-0.6)
    assert out[2]["momentum"] == pytest.approx(-0.096)
    s3 = 0.2 + 0.3 * (2 * -0.6) + 0.3 * -0.096
    assert out[2]["shaped"] == pytest.approx(max(s3 - 1, -1)) == -1.0
    # t4: window (0.7, 0.5, 0.3): min 0.3 < lo -> lo = 0.45 + 0.01 (0.3 - 0.45)
    lo4 = 0.45 + 0.01 * (0.3 - 0.45)
    assert out[3]["lo"] == pytest.approx(lo4) and out[3]["hi"] == pytest.approx(0.70)
    assert out[3]["normalised"] == 0.0
    # t5: window (0.5, 0.3, 0.9): both bounds move
    lo5, hi5 = lo4 + 0.01 * (0.3 - lo4), 0.70 + 0.01 * (0.9 - 0.70)
    assert out[4]["lo"] == pytest.approx(lo5) and out[4]["hi"] == pytest.approx(hi5)
    m5 = 0.7 * (0.7 * -0.096 + 0.3 * -0.6) + 0.3 * (1 - (1 + 0.2 + 0) / 3)
    assert out[4]["momentum"] == pytest.approx(m5)
    # t6: window (0.3, 0.9, 0.6); an interior value
    lo6, hi6 = lo5 + 0.01 * (0.3 - lo5), hi5 + 0.01 * (0.9 - hi5)
    n6 = (0.6 - lo6) / (hi6 - lo6)
    trend6 = n6 - (0.2 + 0.0 + 1.0) / 3
    m6 = 0.7 * m5 + 0.3 * trend6
    assert out[5]["normalised"] == pytest.approx(n6)
    assert out[5]["shaped"] == pytest.approx(n6 + 0.3 * trend6 + 0.3 * m6 - 1)


def test_bounds_only_widen():
    out = run([0.55] * 50)  # inside the initial range: nothing moves
    assert all(o["lo"] == 0.45 and o["hi"] == 0.70 for o in out)
    out = run([0.2] * 200)
    los = [o["lo"] for o in out]
    assert all(b <= a for a, b in zip(los, los[1:])) and los[-1] > 0.2


def test_minimum_range_is_kept():
    cfg = ShapingConfig(init_lo=0.5, init_hi=0.5011, min_range=1e-3)
    out = run([0.5] * 5, cfg)
    assert all(o["hi"] - o["lo"] >= 1e-3 - 1e-12 for o in out)


def test_none_mode_is_running_episode_minmax():
    state = initial_state(CFG)
    vals = [minmax_step(state, r)["shaped"] for r in [0.3, 0.5, 0.4, 0.1, 0.5]]
    assert vals == pytest.approx([-0.5, 0.0, -0.5, -1.0, 0.0])


def test_shaper_resets_per_env():
    sh = RewardShaper(CFG, 2)
    sh.step(0, 0.9)
    sh.step(0, 0.9)
    sh.step(1, 0.6)
    assert sh.states[0].hi > 0.70 and len(sh.states[1].raw) == 1
    sh.reset(0)
    assert sh.states[0].hi == 0.70 and len(sh.states[0].raw) == 0
    assert len(sh.states[1].raw) == 1
    restored = RewardShaper(CFG, 2)
    restored.load_state_dict(sh.state_dict())
    assert restored.step(1, 0.5) == sh.step(1, 0.5)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=60))
def test_output_always_finite_and_in_range(seq):
    for o in run(seq):
        assert math.isfinite(o["shaped"]) and -1.0 <= o["shaped"] <= 0.0
        assert 0.0 <= o["normalised"] <= 1.0
        assert o["hi"] - o["lo"] >= CFG.min_range - 1e-9


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-10, 10, allow_nan=False), min_size=1, max_size=40))
def test_none_mode_always_in_range(seq):
    state = initial_state(CFG)
    for r in seq:
        v = minmax_step(state, r)["shaped"]
        assert -1.0 <= v <= 0.0 and np.isfinite(v)
