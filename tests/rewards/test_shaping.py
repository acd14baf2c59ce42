import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rmtl.config.schema import ShapingConfig
from rmtl.rewards.shaping import RewardShaper, adaptive_step, initial_state, minmax_step

CFG = ShapingConfig(mode="literal")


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
    sh = RewardShaper(CFG, 2, 3)
    sh.step(0, 0.9)
    sh.step(0, 0.9)
    sh.step(1, 0.6)
    assert sh.states[0].hi > 0.70 and len(sh.states[1].raw) == 1
    sh.reset(0)
    assert sh.states[0].hi == 0.70 and len(sh.states[0].raw) == 0
    assert len(sh.states[1].raw) == 1
    restored = RewardShaper(CFG, 2, 3)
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


# -- calibrated / banded ------------------------------------------------------------------------
from rmtl.rewards.shaping import Calibration, calibrated_step  # noqa: E402

CAL = ShapingConfig(mode="calibrated", calib_z=1.0)


def test_calibrated_hand_worked_sequence():
    calib, st = Calibration(CAL, 3), initial_state(CAL)

    def step(r, k):
        return calibrated_step(st, calib, r, k, CAL)

    # t1: first score of approach: mean 0.5, no spread -> progress 0.5, level 0.5, no trend
    o = step(0.5, 0)
    assert (o["progress"], o["level"], o["trend"], o["momentum"]) == (0.5, 0.5, 0.0, 0.0)
    assert o["shaped"] == pytest.approx(-0.5)
    # t2: mean 0.6, var 0.5 * (0.5 * 0.2^2) = 0.01 -> bounds 0.5 / 0.7 (z = 1); p = 1
    o = step(0.7, 0)
    assert (o["lo"], o["hi"]) == (pytest.approx(0.5), pytest.approx(0.7))
    assert o["progress"] == 1.0 and o["trend"] == pytest.approx(0.5)  # (1 - 0.5) / 1
    assert o["momentum"] == pytest.approx(0.15) and o["shaped"] == 0.0  # 1 + .15 + .045 clipped
    # t3: mean 0.6 + 0.1 / 3, var (2/3)(0.01 + 0.01 / 3)
    o = step(0.7, 0)
    mean, sd = 0.6 + 0.1 / 3, np.sqrt(2 / 3 * (0.01 + 0.01 / 3))
    p3 = (0.7 - (mean - sd)) / (2 * sd)
    assert o["progress"] == pytest.approx(p3) and p3 == pytest.approx(0.853553, abs=1e-6)
    trend3 = (p3 - 0.5) / 2  # slope over the window (0.5, 1.0) -> (p3 - 0.5) / 2
    mom3 = 0.7 * 0.15 + 0.3 * trend3
    assert o["trend"] == pytest.approx(trend3) and o["momentum"] == pytest.approx(mom3)
    s3 = p3 + 0.3 * trend3 + 0.3 * mom3 - 1
    assert o["shaped"] == pytest.approx(s3)
    # t4: switch to align; its first score has no spread -> p 0.5; the carry keeps the level
    # (0.853553) and trend/momentum are held: the reward is exactly the previous step's
    o = step(0.8, 1)
    assert o["progress"] == 0.5 and o["carry"] == pytest.approx(p3 - 0.5)
    assert o["level"] == pytest.approx(p3) and o["shaped"] == pytest.approx(s3)
    # the switch is recorded: align's offset = p_end - p_start, for the next episodes
    assert calib.offsets() == pytest.approx([0.0, p3 - 0.5, p3 - 0.5])
    # t5: align mean 0.85, sd 0.05 -> p = 1; this episode keeps its offsets (all 0) and carry
    o = step(0.9, 1)
    assert o["progress"] == pytest.approx(1.0) and o["level"] == pytest.approx(1 + (p3 - 0.5))
    assert o["normalised"] == 1.0  # above the top of the range [0, 1]: clipped
    # a new episode starts from the calibrated offsets: align at p = 1 sits at a1 + 1 = top
    st2 = initial_state(CAL)
    o = calibrated_step(st2, calib, 0.9, 1, CAL)
    a1 = p3 - 0.5
    assert o["level"] == pytest.approx(a1 + o["progress"]) and o["carry"] == 0.0
    assert o["normalised"] == pytest.approx((a1 + o["progress"]) / (a1 + 1))


def _run(seq, phases, cfg=CAL, calib=None):
    calib = calib or Calibration(cfg, 3)
    st = initial_state(cfg)
    return [
        calibrated_step(st, calib, r, k, cfg, banded=cfg.mode == "banded")
        for r, k in zip(seq, phases)
    ], calib


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(0.9, 1.0), min_size=8, max_size=40),
    st.lists(st.integers(0, 2), min_size=8, max_size=40),
)
def test_calibrated_switch_never_lowers_the_reward(seq, phases):
    n = min(len(seq), len(phases))
    phases = sorted(phases[:n])  # the micro-task only moves on
    out, _ = _run(seq[:n], phases)
    for t in range(1, n):
        if phases[t] != phases[t - 1]:
            assert out[t]["shaped"] == out[t - 1]["shaped"]
        assert -1.0 <= out[t]["shaped"] <= 0.0


def test_banded_switch_raises_the_reward():
    seq = [0.95, 0.96, 0.97, 0.95, 0.96, 0.97, 0.95]
    out, _ = _run(seq, [0, 0, 0, 1, 1, 1, 2], ShapingConfig(mode="banded", calib_z=1.0))
    assert out[3]["shaped"] > out[2]["shaped"] and out[6]["shaped"] > out[5]["shaped"]


def test_calibrated_is_scale_invariant():
    rng = np.random.default_rng(0)
    warm = rng.normal(0.95, 0.004, 300)
    warm_ph = rng.integers(0, 3, 300)
    test = rng.normal(0.95, 0.004, 40)
    test_ph = np.repeat([0, 1, 2], [14, 13, 13])
    base, _ = _run(np.concatenate([warm, test]), np.concatenate([warm_ph, test_ph]))
    for a, b in ((1.0, 5.0), (100.0, -3.0), (0.25, 0.0)):
        other, _ = _run(a * np.concatenate([warm, test]) + b, np.concatenate([warm_ph, test_ph]))
        for x, y in zip(base[300:], other[300:]):
            assert y["shaped"] == pytest.approx(x["shaped"], abs=1e-7)
            assert y["progress"] == pytest.approx(x["progress"], abs=1e-7)


def test_calibration_follows_the_scores_both_ways_and_round_trips():
    import json

    cfg = ShapingConfig(mode="calibrated")
    calib = Calibration(cfg, 3)
    for r in np.linspace(0.94, 0.96, 500):
        calib.update(0, float(r))
    lo1, hi1 = calib.bounds(0)
    for _ in range(1000):  # the scores move up and narrow: the bounds follow
        calib.update(0, 0.97)
    lo2, hi2 = calib.bounds(0)
    assert lo2 > lo1 and hi2 - lo2 < hi1 - lo1
    assert calib.bounds(1) == (cfg.init_lo, cfg.init_hi)  # nothing seen yet
    calib.record_switch(0, 0.9, 0.2)
    saved = json.loads(json.dumps(calib.state_dict()))
    other = Calibration(cfg, 3)
    other.load_state_dict(saved)
    assert other.state_dict() == calib.state_dict()
    a, _ = _run([0.97, 0.96, 0.98], [0, 0, 1], cfg, calib)
    b, _ = _run([0.97, 0.96, 0.98], [0, 0, 1], cfg, other)
    assert a == b


def test_a_one_task_calibration_loads_from_a_checkpoint_with_unused_micro_task_slots():
    """A single-prompt run checkpointed while its shaper still had K slots (only the first ever
    scored) resumes into the one-task shaper; a K-task calibration that used its slots does not."""
    cfg = ShapingConfig(mode="banded")
    wide = Calibration(cfg, 3)
    for r in (0.95, 0.96, 0.94):
        wide.update(0, r)
    one = Calibration(cfg, 1)
    one.load_state_dict(wide.state_dict())
    assert one.bounds(0) == wide.bounds(0) and one.count == [3]
    wide.update(2, 0.97)
    with pytest.raises(ValueError, match="3 micro-tasks, expected 1"):
        Calibration(cfg, 1).load_state_dict(wide.state_dict())


def test_old_mode_name_means_literal():
    assert ShapingConfig(mode="adaptive").mode == "literal"


# -- temporal denoising (shaping.smooth) --------------------------------------------------------
def test_smooth_is_an_ema_within_a_stretch_restarted_at_switches_and_episodes():
    cfg = ShapingConfig(mode="calibrated", calib_z=1.0, smooth=0.5)
    calib, st = Calibration(cfg, 3), initial_state(cfg)
    outs = [calibrated_step(st, calib, r, k, cfg) for r, k in [(0.5, 0), (0.7, 0), (0.7, 0)]]
    # r' = 0.5, then 0.5 * 0.5 + 0.5 * 0.7 = 0.6, then 0.5 * 0.6 + 0.5 * 0.7 = 0.65
    assert [o["smoothed"] for o in outs] == pytest.approx([0.5, 0.6, 0.65])
    assert [o["raw"] for o in outs] == [0.5, 0.7, 0.7]  # the raw score is reported as it came
    # the calibration reads r', by hand:
    # n=2: mean 0.55, var 0.5 * (0 + 0.5 * 0.1^2) = 0.0025; n=3: delta 0.1, mean 0.55 + 0.1/3,
    # var (2/3)(0.0025 + (1/3) 0.01)
    mean3 = 0.55 + 0.1 / 3
    var3 = 2 / 3 * (0.0025 + 0.01 / 3)
    assert calib.mean[0] == pytest.approx(mean3) and calib.var[0] == pytest.approx(var3)
    sd = np.sqrt(var3)
    p3 = (0.65 - (mean3 - sd)) / (2 * sd)  # 1.0345: above the calibrated top, clipped to 1
    assert p3 > 1 and outs[2]["progress"] == 1.0
    assert outs[1]["progress"] == pytest.approx((0.6 - 0.5) / 0.1)  # bounds 0.55 -/+ 0.05
    # a switch restarts the average: align's first r' is its raw score
    o = calibrated_step(st, calib, 0.9, 1, cfg)
    assert o["smoothed"] == 0.9
    o = calibrated_step(st, calib, 0.8, 1, cfg)
    assert o["smoothed"] == pytest.approx(0.85)
    # so does a new episode (fresh state), even in the same micro-task
    o = calibrated_step(initial_state(cfg), calib, 0.7, 1, cfg)
    assert o["smoothed"] == 0.7


def test_smooth_zero_changes_nothing_and_state_round_trips():
    import json

    rng = np.random.default_rng(3)
    seq, ph = rng.normal(0.95, 0.01, 60), np.repeat([0, 1, 2], 20)
    off, _ = _run(seq, ph, ShapingConfig(mode="calibrated"))
    assert "smoothed" not in off[0]
    # off: the calibration and progress read the raw score itself, step by step
    calib = Calibration(ShapingConfig(mode="calibrated"), 3)
    for o, r, k in zip(off, seq, ph):
        calib.update(int(k), float(r))
        assert o["progress"] == calib.progress(int(k), float(r))
    on, _ = _run(seq, ph, ShapingConfig(mode="calibrated", smooth=0.5))
    assert [o["progress"] for o in on] != [o["progress"] for o in off]
    cfg = ShapingConfig(mode="banded", smooth=0.7)
    sh = RewardShaper(cfg, 2, 3)
    for r, k in zip(seq[:7], ph[:7]):
        sh.step(1, float(r), int(k))
    restored = RewardShaper(cfg, 2, 3)
    restored.load_state_dict(json.loads(json.dumps(sh.state_dict())))
    restored.calibration.load_state_dict(sh.calibration.state_dict())
    assert restored.states[1].smoothed == sh.states[1].smoothed != 0.0
    assert sh.step(1, 0.96, 0) == restored.step(1, 0.96, 0)


def test_smooth_needs_a_calibrated_mode():
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="shaping.smooth applies to the calibrated"):
        ShapingConfig(mode="literal", smooth=0.5)
    with pytest.raises(ValidationError):
        ShapingConfig(mode="calibrated", smooth=1.0)


def test_potential_shaping_pays_the_change_of_the_banded_level_by_hand():
    cfg = ShapingConfig(mode="banded", calib_z=1.0, potential_gamma=0.9)
    calib, st = Calibration(cfg, 3), initial_state(cfg)
    steps = [(0.5, 0), (0.7, 0), (0.6, 1), (0.6, 1)]
    outs = [calibrated_step(st, calib, r, k, cfg, banded=True) for r, k in steps]
    # progress by hand (bounds mean -/+ 1 sd of the scores seen so far under that prompt):
    # step 1: one score, no spread -> 0.5; step 2: mean 0.6, sd 0.1 -> (0.7 - 0.5) / 0.2 = 1;
    # step 3: align's first score -> 0.5; step 4: no spread yet -> 0.5
    assert [o["progress"] for o in outs] == pytest.approx([0.5, 1.0, 0.5, 0.5])
    n = [(0 + 0.5) / 3, (0 + 1.0) / 3, (1 + 0.5) / 3, (1 + 0.5) / 3]
    assert [o["normalised"] for o in outs] == pytest.approx(n)
    # reward gamma * n_t - n_{t-1}; 0 on the episode's first step; no trend or momentum
    want = [0.0, 0.9 * n[1] - n[0], 0.9 * n[2] - n[1], 0.9 * n[3] - n[2]]
    assert [o["shaped"] for o in outs] == pytest.approx(want)
    assert outs[3]["shaped"] < 0  # held still in a band: a small cost (1 - gamma) * n, no rent
    assert all(o["trend"] == 0 and o["momentum"] == 0 for o in outs)
    # a new episode starts again at 0
    assert calibrated_step(initial_state(cfg), calib, 0.9, 2, cfg, banded=True)["shaped"] == 0.0


def test_potential_shaping_state_round_trips_and_its_config_errors():
    import json

    from pydantic import ValidationError

    from rmtl.config.load import load_config
    from rmtl.errors import ConfigError

    cfg = ShapingConfig(mode="calibrated", potential_gamma=0.95)
    rng = np.random.default_rng(4)
    seq, ph = rng.normal(0.95, 0.01, 9), np.repeat([0, 1, 2], 3)
    sh = RewardShaper(cfg, 2, 3)
    for r, k in zip(seq, ph):
        sh.step(1, float(r), int(k))
    restored = RewardShaper(cfg, 2, 3)
    restored.load_state_dict(json.loads(json.dumps(sh.state_dict())))
    restored.calibration.load_state_dict(sh.calibration.state_dict())
    assert restored.states[1].prev_norm == sh.states[1].prev_norm is not None
    assert restored.states[0].prev_norm is None
    assert sh.step(1, 0.96, 2) == restored.step(1, 0.96, 2)
    with pytest.raises(ValidationError, match="potential_gamma applies to the calibrated"):
        ShapingConfig(mode="none", potential_gamma=0.95)
    with pytest.raises(ConfigError, match="differs from ppo.gamma"):
        load_config("surrogate", ["shaping.potential_gamma=0.99", "ppo.gamma=0.95"])
    assert load_config("surrogate", ["shaping.potential_gamma=0.95"]).ppo.gamma == 0.95


@pytest.mark.parametrize("mode, smooth", [("calibrated", 0.0), ("banded", 0.0), ("banded", 0.5)])
def test_a_step_relevelled_under_its_own_calibration_gets_its_reward_back(mode, smooth):
    """replay_reward=relevel: a stored step re-levelled under the calibration it was shaped
    with (its episode's offsets) is the step's own reward; under a later calibration it moves."""
    import copy

    from rmtl.rewards.shaping import RELEVEL_COLUMNS, relevel, relevel_record

    cfg = ShapingConfig(mode=mode, smooth=smooth, rate=0.05)
    rng = np.random.default_rng(0)
    shaper = RewardShaper(cfg, 1, 3)
    recs, given, calibs = [], [], []
    for _ep in range(6):
        shaper.reset(0)
        phase = 0
        for t in range(30):
            phase = min(phase + (rng.random() < 0.15), 2)
            r = 0.3 + 0.01 * phase + 0.004 * t / 30 + 0.002 * rng.standard_normal()
            bonus = 1.0 if (phase == 2 and t == 29) else 0.0
            out = shaper.step(0, r, phase)
            recs.append((*relevel_record(out, phase, bonus, cfg), 0.0))
            given.append(np.float32(out["shaped"]) + np.float32(bonus))
            snap = copy.deepcopy(shaper.calibration)
            episode_offsets = list(shaper.states[0].offsets or snap.offsets())
            snap.offsets = lambda a=episode_offsets: a  # the episode's frozen offsets
            calibs.append(snap)
    cols_all = {c: np.array([rec[i] for rec in recs]) for i, c in enumerate(RELEVEL_COLUMNS)}
    back = [
        relevel({c: v[i : i + 1] for c, v in cols_all.items()}, calibs[i], mode == "banded", cfg)[0]
        for i in range(len(recs))
    ]
    np.testing.assert_allclose(back, given, rtol=0, atol=1e-6)
    now = relevel(cols_all, shaper.calibration, mode == "banded", cfg)
    assert np.abs(now - np.array(given)).max() > 1e-3  # the calibration moved under them
    with pytest.raises(ValueError, match="potential"):
        relevel(cols_all, shaper.calibration, True, ShapingConfig(mode=mode, potential_gamma=0.9))
