"""``rmtl reward-report``: recorded episodes, the training path, variants, outputs, bad input."""

import json

import numpy as np
import pytest

from rmtl.cli import main
from rmtl.config.load import load_config


@pytest.fixture(scope="module")
def surrogate_episodes():
    from rmtl.eval.report import record_episodes
    from rmtl.run.build import make_embedder, make_reward_model

    cfg = load_config("surrogate")
    emb = make_embedder(cfg)
    return cfg, emb, record_episodes(cfg, make_reward_model(cfg, emb), 2, 5, 1.0, False)


def test_episode_kinds_and_reversal(surrogate_episodes):
    from rmtl.tasks.fetch_lift import distance_phase as rule_phase

    cfg, _, eps = surrogate_episodes
    kinds = [e.kind for e in eps]
    assert kinds == ["expert", "expert", "failed", "failed", "reversed", "reversed"]
    assert all(e.success for e in eps[:2]) and not any(e.success for e in eps[2:])
    fwd, rev = eps[0], eps[4]
    assert rev.seed == fwd.seed
    # the reversed episode is the same frames (embeddings), states and progress, in reverse
    np.testing.assert_array_equal(rev.embeddings, fwd.embeddings[::-1])
    np.testing.assert_array_equal(rev.states, fwd.states[::-1])
    np.testing.assert_array_equal(rev.progress, fwd.progress[::-1])
    # the rule picks each reversed step's micro-task on the state before it (reversed order)
    want = rule_phase(np.linalg.norm(rev.states[:, 6:9], axis=-1))
    np.testing.assert_array_equal(rev.phases[1:], want[:-1])
    assert rev.phases[0] == want[0]


def test_base_variant_scores_are_the_training_reward_path(surrogate_episodes):
    from rmtl.eval.report import Rescorer, variants_for
    from rmtl.eval.score import run_scored_episode

    cfg, emb, eps = surrogate_episodes
    series = run_scored_episode(cfg, seed=5, difficulty=1.0, embedder=emb)
    rs = Rescorer(cfg, emb)
    base = variants_for(cfg)[0]
    ours = rs.per_view(eps[0], base.single_prompt, base.alpha).mean(1)
    np.testing.assert_allclose(ours, series["raw"], atol=1e-6)
    assert eps[0].phases.tolist() == series["phase"]
    # with the optional negative-prompt term too
    neg = cfg.model_copy(deep=True)
    neg.scorer.negative_prompt, neg.scorer.negative_weight = "a blue ball", 0.5
    series = run_scored_episode(neg, seed=5, difficulty=1.0, embedder=emb)
    ours = Rescorer(neg, emb).per_view(eps[0], base.single_prompt, base.alpha).mean(1)
    np.testing.assert_allclose(ours, series["raw"], atol=1e-6)


def test_every_variant_scores_through_the_training_reward_constructor(surrogate_episodes):
    import torch

    from rmtl.eval.report import Rescorer
    from rmtl.run.build import make_reward_model

    cfg, emb, _ = surrogate_episodes
    rs = Rescorer(cfg, emb)
    for single, alpha in ((False, cfg.scorer.alpha), (True, cfg.scorer.alpha), (False, 0.25)):
        want = cfg.model_copy(deep=True)
        want.scorer.mode = "single_prompt" if single else "micro_task"
        want.scorer.alpha = alpha
        got, ref = rs.model(single, alpha), make_reward_model(want, emb)
        assert got.prompts == ref.prompts and got.scorer.alpha == ref.scorer.alpha == alpha
        for name in ("targets", "baseline", "axes"):
            torch.testing.assert_close(getattr(got.scorer, name), getattr(ref.scorer, name))
        assert rs.model(single, alpha) is got  # built once per variant


def test_variants_are_one_factor_changes():
    from rmtl.eval.report import variants_for

    names = [v.name for v in variants_for(load_config("surrogate"))]
    assert names[:3] == ["base", "single_prompt", "wide_view"]
    assert "alpha=0" in names and "alpha=1" in names and "alpha=0.5" in names
    assert {"shaping=calibrated", "shaping=literal", "shaping=none"} <= set(names)
    assert "shaping=banded" not in names  # the base's own shaping (the default) is no variant


def test_cli_report_on_the_surrogate(tmp_path, capsys):
    out = tmp_path / "rep"
    rc = main(
        ["reward-report", "surrogate", "--episodes", "3", "--out", str(out), "--bootstrap", "50"]
    )
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())
    b = rep["variants"]["base"]
    assert set(b["voc"]) == {"approach", "align", "grasp", "overall"}
    for key in (
        "voc_shaped",
        "auroc",
        "clipped_fraction",
        "pairwise_success_vs_failure",
        "pairwise_forward_vs_reversed",
        "switch_change_shaped",
    ):
        assert key in b
    assert rep["privileged"] and "PRIVILEGED" in rep["label"]
    assert set(rep["views"]["per_view_voc"]) == set(load_config("surrogate").render.views)
    by = rep["views"]["per_view_voc_by_micro_task"]
    assert set(by) == set(rep["views"]["per_view_voc"])
    assert all(set(v) == {"approach", "align", "grasp"} for v in by.values())
    # a micro-task's per-view VOCs pool to the view's overall one (same stretches, same weights)
    v0 = next(iter(by))
    assert min(x["mean"] for x in by[v0].values()) <= rep["views"]["per_view_voc"][v0]["mean"]
    assert max(x["mean"] for x in by[v0].values()) >= rep["views"]["per_view_voc"][v0]["mean"]
    for f in ("report.md", "alpha_timeseries.png", "alpha_state_sweep.png", "multiview_trace.png"):
        assert (out / f).is_file()
    # the literal formula's defect is visible: clipped on every step at this score scale
    assert rep["variants"]["shaping=literal"]["clipped_fraction"] == 1.0
    assert b["clipped_fraction"] < 0.2
    got = capsys.readouterr()
    assert "VOC" in got.out and "reward-report:" in got.err  # the bar, by default


@pytest.mark.parametrize("flag", [["--no-progress"], ["--set", "run.progress=false"]])
def test_cli_report_without_bars(tmp_path, capsys, flag):
    rc = main(["reward-report", "surrogate", "--episodes", "1", "--bootstrap", "0"]
              + ["--variants", "base", "--out", str(tmp_path / "r"), *flag])  # fmt: skip
    assert rc == 0
    assert "reward-report:" not in capsys.readouterr().err


@pytest.mark.parametrize(
    "args, msg",
    [
        (["--episodes", "0"], "--episodes"),
        (["--variants", "base,nope"], "unknown variant"),
        (["--alphas", "0,1.5"], "alpha must be in [0, 1]"),
        (["--alphas", "x"], "--alphas"),
        (["--difficulty", "2"], "--difficulty"),
    ],
)
def test_cli_bad_input_is_one_line(tmp_path, capsys, args, msg):
    rc = main(["reward-report", "surrogate", "--out", str(tmp_path / "r"), *args])
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()


def test_cli_needs_a_vlm_reward(tmp_path, capsys):
    assert main(["reward-report", "oracle", "--out", str(tmp_path / "r")]) == 2
    assert "reward.mode" in capsys.readouterr().err


@pytest.mark.slow
def test_report_with_random_pe_core_weights(tmp_path):
    """The real embedder path (rendered frames, random-weight PE-Core-T at 64 px)."""
    out = tmp_path / "smoke"
    rc = main(
        [
            "reward-report",
            "smoke",
            "--episodes",
            "2",
            "--out",
            str(out),
            "--bootstrap",
            "20",
            "--variants",
            "base,shaping=literal",
        ]
    )
    assert rc == 0
    rep = json.loads((out / "report.json").read_text())
    assert "RANDOM WEIGHTS" in rep["label"] and not rep["privileged"]
    assert set(rep["variants"]) == {"base", "shaping=literal"}


@pytest.mark.parametrize("mode", ["calibrated", "banded"])
def test_the_single_prompt_variant_is_shaped_as_one_task(surrogate_episodes, mode):
    """The report shapes a single-prompt reward as training does: the rule's micro-tasks do
    not reach its shaping (the same series whatever the episodes' phases say), and under
    ``banded`` its one band is the calibrated level (not the first of K bands)."""
    import dataclasses

    from rmtl.eval.report import Rescorer, evaluate_variant, variants_for

    cfg, emb, eps = surrogate_episodes
    cfg = cfg.model_copy(update={"shaping": cfg.shaping.model_copy(update={"mode": mode})})
    rs = Rescorer(cfg, emb)
    by_name = {v.name: v for v in variants_for(cfg)}
    flat = [dataclasses.replace(e, phases=np.zeros_like(e.phases)) for e in eps]
    assert any(e.phases.any() for e in eps)  # the rule did switch in these episodes

    def shaped(var, episodes):
        _, s = evaluate_variant(cfg, rs, episodes, var, 0, 0)["_series"]
        return np.concatenate([s[id(e)] for e in episodes])

    single = by_name["single_prompt"]
    np.testing.assert_array_equal(shaped(single, eps), shaped(single, flat))
    # one band is the calibrated level: the same series under either mode
    calibrated = dataclasses.replace(single, shaping="calibrated")
    np.testing.assert_allclose(shaped(single, eps), shaped(calibrated, eps), atol=1e-12)
    base = by_name["base"]  # micro-task prompts: the phases matter (the test can fail)
    assert not np.allclose(shaped(base, eps), shaped(base, flat))


def test_the_score_control_shuffles_within_each_micro_task_only(surrogate_episodes):
    from rmtl.eval.report import shuffled_within_micro_task

    _, _, eps = surrogate_episodes
    rng = np.random.default_rng(0)
    raw = {id(e): rng.normal(size=len(e.phases)) + 10 * e.phases for e in eps}

    def phases(e):
        return e.phases

    ctl = shuffled_within_micro_task(eps, raw, phases, np.random.default_rng(3))
    assert ctl is not raw and all(ctl[id(e)] is not raw[id(e)] for e in eps)
    for k in range(3):  # each micro-task keeps its own scores (a permutation of them), no other's
        mine = np.concatenate([raw[id(e)][e.phases == k] for e in eps])
        got = np.concatenate([ctl[id(e)][e.phases == k] for e in eps])
        np.testing.assert_array_equal(np.sort(got), np.sort(mine))
        assert not np.array_equal(got, mine)  # and in another order
    again = shuffled_within_micro_task(eps, raw, phases, np.random.default_rng(3))
    assert all(np.array_equal(again[id(e)], ctl[id(e)]) for e in eps)  # seeded
    # a single prompt is one pool: scores move across micro-tasks too
    one = shuffled_within_micro_task(
        eps, raw, lambda e: np.zeros_like(e.phases), np.random.default_rng(3)
    )
    moved = np.concatenate([one[id(e)][e.phases == 0] for e in eps])
    assert moved.max() > 5  # a score of micro-task 1 or 2 (offset 10, 20) now sits in micro-task 0


def test_the_report_ranks_the_control_like_the_variant(surrogate_episodes):
    """The control goes through the same ranking code: with the control's scores given as the
    variant's own, its rankings are the variant's."""
    from rmtl.eval import report as rp

    cfg, emb, eps = surrogate_episodes
    rs = rp.Rescorer(cfg, emb)
    base = rp.variants_for(cfg)[0]
    res = rp.evaluate_variant(cfg, rs, eps, base, 0, 0)
    assert set(res["control"]) == {
        "voc_shaped",
        "pairwise_success_vs_failure",
        "pairwise_forward_vs_reversed",
    }
    raw, _ = res["_series"]
    ctl = rp.shuffled_within_micro_task(eps, raw, lambda e: e.phases, np.random.default_rng(0))

    class Fixed(rp.Rescorer):  # per_view returns the control's scores for the base variant
        def per_view(self, ep, single, alpha, prompt=None):
            if prompt is not None:
                return super().per_view(ep, single, alpha, prompt)
            return np.repeat(ctl[id(ep)][:, None], len(self.views), 1)

    fixed = Fixed(cfg, emb)
    as_variant = rp.evaluate_variant(cfg, fixed, eps, base, 0, 0)
    for key in ("pairwise_success_vs_failure", "pairwise_forward_vs_reversed"):
        assert as_variant[key]["mean"] == res["control"][key]["mean"]
    assert as_variant["voc_shaped"]["overall"]["mean"] == res["control"]["voc_shaped"]["mean"]


def test_potential_shaping_has_no_clipped_steps_in_the_report(surrogate_episodes):
    from rmtl.eval import report as rp

    cfg, emb, eps = surrogate_episodes
    pot = cfg.model_copy(
        update={"shaping": cfg.shaping.model_copy(update={"potential_gamma": cfg.ppo.gamma})}
    )
    res = rp.evaluate_variant(pot, rp.Rescorer(pot, emb), eps, rp.variants_for(pot)[0], 0, 0)
    _, shaped = res.pop("_series")
    flat = np.concatenate(list(shaped.values()))
    assert (flat > 0).any() and res["clipped_fraction"] == 0.0  # positive steps are not clipped


def test_the_header_counts_the_per_view_intervals_dropped_resamples_and_the_auroc_resamples():
    from rmtl.eval.report import _dropped_text

    iv = {"mean": 0.5, "lo": 0.4, "hi": 0.6, "dropped": 0}
    rep = {
        "bootstrap": 1000,
        "variants": {"base": {"voc": {"approach": dict(iv)}}},
        "views": {"per_view_voc": {"front": {**iv, "dropped": 7}}},
    }
    text = _dropped_text(rep)
    assert "1000 resamples (200 for the AUROC intervals)" in text
    assert "1 intervals left out undefined resamples" in text and "at most 7" in text
    rep["views"]["per_view_voc"]["front"]["dropped"] = 0
    assert _dropped_text(rep).endswith("none undefined")
    assert _dropped_text({**rep, "bootstrap": 100}) == "100 resamples; none undefined"


def test_a_banded_variant_shows_the_vlms_own_ranking_beside_it(surrogate_episodes, tmp_path):
    """Under ``banded`` the report adds the same scores' rankings under ``calibrated`` (no
    staircase): they are exactly the ``shaping=calibrated`` variant's."""
    from rmtl.eval import report as rp

    cfg, emb, eps = surrogate_episodes
    banded = cfg.model_copy(update={"shaping": cfg.shaping.model_copy(update={"mode": "banded"})})
    rs = rp.Rescorer(banded, emb)
    variants = {v.name: v for v in rp.variants_for(banded)}
    base = rp.evaluate_variant(banded, rs, eps, variants["base"], 50, 0)
    calib = rp.evaluate_variant(banded, rs, eps, variants["shaping=calibrated"], 50, 0)
    own = base["vlm_own"]
    for key in ("pairwise_success_vs_failure", "pairwise_forward_vs_reversed"):
        assert own[key] == calib[key]
    assert own["voc_shaped"] == calib["voc_shaped"]["overall"]
    assert "vlm_own" not in calib  # only the staircase gets the side-by-side
    base.pop("_series")
    report = {
        "variants": {"base": base},
        "views": {"per_view_voc": {}},
        "figures": [],
        "model": "m",
        "label": "l",
        "preset": "p",
        "seed": 0,
        "difficulty": 1.0,
        "episodes": {
            "expert": 2,
            "failed": 2,
            "reversed": 2,
            "expert_success": 1.0,
            "failed_success": 0.0,
        },
        "wall_s": 0.0,
        "bootstrap": 50,
    }
    rp.write_markdown(report, tmp_path / "r.md")
    assert "VLM's own" in (tmp_path / "r.md").read_text()


def test_a_policy_plays_the_expert_episodes(tmp_path, capsys):
    """`--policy RUN`: a trained run's deterministic policy plays the expert episodes (the reward
    judged on the states it visits), acting on the rule's micro-task of each step; the failures
    stay scripted. A run of another task is one line."""
    from rmtl.eval.report import policy_actor, record_episodes
    from rmtl.run.build import make_embedder, make_reward_model
    from rmtl.train.run import run_training
    from tests.train.test_train import tiny

    run_training(tiny("oracle", tmp_path, "eval.every_steps=0"), argv=["t"])
    run = tmp_path / "run"
    cfg = load_config("surrogate", ["env.max_episode_steps=12"])
    rm = make_reward_model(cfg, make_embedder(cfg))
    act, ckpt = policy_actor(run, cfg)
    played = record_episodes(cfg, rm, 2, 0, 1.0, progress_bar=False, policy=act)
    scripted = record_episodes(cfg, rm, 2, 0, 1.0, progress_bar=False)
    for kind in ("expert", "reversed"):
        a = [e for e in played if e.kind == kind]
        b = [e for e in scripted if e.kind == kind]
        assert len(a) == 2 and not all(np.array_equal(x.states, y.states) for x, y in zip(a, b))
    # an actor sees, at each step, the micro-task the episode records for that step (one that
    # moves through the chain: the scripted expert's actions under the spy)
    seen, expert = [], cfg.task_spec.make_expert("expert")

    def spy(obs):
        seen.append(int(np.argmax(obs["phase"])))
        return expert(obs)

    cfg40 = load_config("surrogate")
    spied = record_episodes(cfg40, rm, 1, 0, 1.0, progress_bar=False, policy=spy)
    ph = next(e.phases for e in spied if e.kind == "expert")
    assert len(set(ph.tolist())) == 3 and seen == ph.tolist()
    fa = [e.states for e in played if e.kind == "failed"]
    fb = [e.states for e in scripted if e.kind == "failed"]
    assert all(np.array_equal(x, y) for x, y in zip(fa, fb))  # failures: still the scripts'

    out = tmp_path / "rep"
    args = ["reward-report", "surrogate", "--episodes", "2", "--bootstrap", "0"]
    args += ["--variants", "base", "--policy", str(run), "--out", str(out)]
    assert main(args) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["policy"] == str(ckpt) and "the policy of" in (out / "report.md").read_text()
    capsys.readouterr()
    bad = ["reward-report", "pick_place/surrogate", "--episodes", "1", "--policy", str(run)]
    assert main([*bad, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "a fetch_lift run" in err and "fetch_pick_place" in err
