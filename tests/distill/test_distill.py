"""rmtl distill: the loop learns, the folder round-trips, runs load it, bad input is one line."""

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

from rmtl.cli import main
from rmtl.config.load import load_config
from rmtl.distill.collect import Dataset, plan_jobs
from rmtl.distill.train import embed_all, train_student
from rmtl.vlm.student import StudentEmbedder, StudentEncoder, load_student, save_student

from .conftest import TINY


def _quadrant_frames(n, rng):
    """32 px frames of four flat-coloured quadrants (12 numbers of latent per frame)."""
    lat = rng.uniform(0, 1, (n, 2, 2, 3))
    img = np.repeat(np.repeat(lat, 16, 1), 16, 2)
    img = np.clip(img + rng.normal(0, 0.02, img.shape), 0, 1)
    return (img * 255).astype(np.uint8), lat.reshape(n, 12)


def _corr(student, frames, teacher, E):
    s = embed_all(student, frames) @ E.T
    t = teacher @ E.T
    return [float(np.corrcoef(s[:, j], t[:, j])[0, 1]) for j in range(len(E))]


@pytest.mark.slow
def test_distillation_recovers_a_known_pixel_teacher(tmp_path):
    """A teacher that is a fixed random projection of the pixels' quadrant colours: the student's
    prompt cosines on held-out frames correlate with the teacher's far above an untrained one's."""
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    D, R, n = 8, 3, 500
    A, b = rng.normal(0, 1, (D, 12)), rng.normal(0, 0.3, D)
    E = rng.normal(0, 1, (R, D))
    E = (E / np.linalg.norm(E, axis=1, keepdims=True)).astype(np.float32)
    frames, lat = _quadrant_frames(n, rng)
    t = (lat - 0.5) @ A.T + b
    emb = (t / np.linalg.norm(t, axis=1, keepdims=True)).astype(np.float32)
    data = Dataset(frames, emb, np.zeros(n, int), np.arange(n), np.zeros(n, int), 1, {})
    cfg = load_config(
        "surrogate",
        [
            "distill.resolution=32",
            "distill.epochs=15",
            "distill.batch_size=32",
            "distill.val_every=5",
        ],
    )
    model, summary = train_student(cfg, data, E, ["a", "b", "c"], tmp_path, progress_bar=False)
    val = np.arange(n) % 5 == 4
    trained = _corr(model, frames[val], emb[val], E)
    torch.manual_seed(1)
    untrained = _corr(StudentEncoder("PE-Core-T-16-384", 32, D), frames[val], emb[val], E)
    assert min(trained) > 0.8, trained
    assert max(abs(c) for c in untrained) < 0.5, untrained
    # the summary's held-out figures are those same frames'
    got = [summary["validation"]["per_prompt"][r]["corr"] for r in ("a", "b", "c")]
    np.testing.assert_allclose(got, trained, atol=1e-4)


def test_the_signal_check_reads_within_view_correlation_not_the_views_offsets():
    """A student of a teacher without signal agrees with it only on the cameras' fixed offsets: its
    pooled correlation is high, within a view it is zero, and the check says it follows nothing.
    One whose contrast follows the teacher's frame to frame in every view passes."""
    from rmtl.distill.train import signal_check, within_view_corr

    rng = np.random.default_rng(0)
    n, V = 3000, 6
    views = np.arange(n) % V
    offset = np.array([-6.0, -3.0, -1.0, 1.0, 3.0, 6.0])[
        views
    ]  # each camera's fixed offset, shared
    teacher = offset + rng.normal(0, 1, n)
    noise_student = offset + rng.normal(0, 1, n)  # the offsets, and noise of its own
    follower = offset + 0.3 * (teacher - offset) + rng.normal(0, 1, n)
    assert np.corrcoef(noise_student, teacher)[0, 1] > 0.8  # pooled: looks like agreement
    assert abs(within_view_corr(noise_student, teacher, views)) < 0.05
    r = within_view_corr(follower, teacher, views)
    assert 0.2 < r < 0.4  # 0.3 / sqrt(1.09) = 0.29 in expectation
    per_prompt = {
        "baseline": {"corr": 0.9},
        "target0": {"within_view_corr": within_view_corr(noise_student, teacher, views)},
        "target1": {"within_view_corr": r},
    }
    sig = signal_check(per_prompt, n)
    assert sig["threshold"] == pytest.approx(3 / np.sqrt(n))
    assert sig["follows"] == ["target1"] and set(sig["within_view_corr"]) == {"target0", "target1"}
    assert sig["reversed"] == []
    backwards = {"target0": {"within_view_corr": within_view_corr(-follower, teacher, views)}}
    assert signal_check(backwards, n)["reversed"] == ["target0"]
    assert signal_check({"target0": per_prompt["target0"]}, n)["follows"] == []


def test_distill_prints_what_is_followed_reversed_or_nothing():
    from rmtl.commands.distill import signal_lines

    def v(rs, follows, reversed_):
        sig = {"threshold": 0.05, "within_view_corr": rs, "follows": follows}
        return {"signal": {**sig, "reversed": reversed_}}

    lines = signal_lines(v({"target0": 0.3, "target2": -0.2}, ["target0"], ["target2"]), "held out")
    assert len(lines) == 1 and "target0 +0.30, target2 -0.20" in lines[0]
    assert "above 0.050 (3 standard errors): target0; below -0.050 (reversed): target2" in lines[0]
    lines = signal_lines(v({"target0": 0.01}, [], []), "held out")
    assert len(lines) == 2 and ": none" in lines[0] and "reversed" not in lines[0]
    assert lines[1].startswith("  warning: held out, this student follows its teacher within a")
    assert signal_lines({"rmse_std": 1.0}, "held out") == []  # a folder from before the check


def test_a_student_that_follows_nothing_is_warned_of_at_training():
    from rmtl.vlm.student_folder import signal_warning

    def sig(follows):
        return {"threshold": 0.05, "within_view_corr": {"target0": 0.01}, "follows": follows}

    def meta(base, after=None):
        m = {"training": {"validation": {"signal": base}}}
        if after is not None:
            m["refresh"] = {"held_out_error": {"after": {"policy_rollouts": {"signal": after}}}}
        return m

    w = signal_warning(meta(sig([])))
    assert w.startswith("warning: this student follows its teacher within a view on no prompt")
    assert "target0 +0.01" in w and "0.050" in w
    assert signal_warning(meta(sig(["target0"]))) is None
    assert signal_warning(meta(sig([]), after=sig(["target1"]))) is None  # the refresh taught it
    assert signal_warning(meta(sig([]), after=sig([]))) is not None
    assert signal_warning({"training": {"validation": {"rmse_std": 1.0}}}) is None  # older folder


def test_save_load_round_trip_is_exact(tmp_path):
    torch.manual_seed(0)
    m = StudentEncoder("PE-Core-T-16-384", 32, 16)
    E = np.eye(16, dtype=np.float32)[:3]
    meta = {
        "task": "fetch_lift",
        "teacher": {"model": "x", "privileged": False},
        "prompts": ["p0", "p1", "p2"],
        "prompt_embeddings": E.tolist(),
    }
    save_student(tmp_path / "s", m, meta)
    m2, meta2 = load_student(tmp_path / "s")
    for (k, v), (k2, v2) in zip(m.state_dict().items(), m2.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    frames = np.random.default_rng(0).integers(0, 256, (5, 32, 32, 3), dtype=np.uint8)
    emb = StudentEmbedder(tmp_path / "s", device="cpu")
    m.eval()
    with torch.no_grad():
        want = m.embed_uint8(torch.from_numpy(frames))
    assert torch.equal(emb.embed_images(frames), want)
    assert torch.equal(emb.embed_text(["p1"]), torch.tensor(E[1:2]))
    assert meta2["architecture"] == "PE-Core-T-16-384" and meta2["resolution"] == 32


def test_tiny_student_folder_counts_every_teacher_call(tiny_student):
    out, meta = tiny_student
    d = meta["data"]
    views = len(meta["views"])
    # the surrogate embeds one image per view per step: every one is counted
    assert d["teacher_images"] == d["steps"] * views == d["frames"]
    assert d["rollouts"] == 4 and d["rollouts_by_kind"] == {"expert": 2, "random": 2}
    assert meta["teacher"]["privileged"] is True and meta["teacher"]["model"] == "surrogate"
    assert meta["task"] == "fetch_lift" and meta["resolution"] == 32
    # the rollouts come from the distillation seeds, never the report's or evaluation's 0, 1, ...
    assert d["seeds"] == [1_000_000, 1_000_003]
    assert set(meta["views"]) == set(meta["training"]["validation"]["per_view_rmse_std"])


def test_signal_check_bench_reproduces_the_folders_own_validation(tiny_student, tmp_path):
    """bench/signal_check.py scores a data folder's held-out rollouts with the same function and
    split as the distillation: on the student's own folder it gives the figures in its
    config.json; a folder with no shards, or of other views, is one line."""
    from pathlib import Path

    out, meta = tiny_student
    bench = str(Path(__file__).resolve().parents[2] / "bench")
    sys.path.insert(0, bench)
    try:
        from signal_check import check
    finally:
        sys.path.remove(bench)
    got = check(out, [out])["students"][str(out)]
    want = meta["training"]["validation"]
    assert got["frames"] == want["frames"] > 0
    assert got["rmse_std"] == pytest.approx(want["rmse_std"], rel=1e-5)
    assert set(got["per_prompt"]) == set(want["per_prompt"])
    for role, p in want["per_prompt"].items():
        assert got["per_prompt"][role]["corr"] == pytest.approx(p["corr"], rel=1e-4, abs=1e-6)
        if "within_view_corr" in p:
            g = got["per_prompt"][role]["within_view_corr"]
            assert g == pytest.approx(p["within_view_corr"], rel=1e-4, abs=1e-6)
    assert got["signal"]["follows"] == want["signal"]["follows"]
    assert got["teacher"]["preset"] == meta["teacher"]["preset"]
    # the command prints rmtl distill's own signal lines for each student
    proc = subprocess.run(
        [sys.executable, f"{bench}/signal_check.py", str(out), str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "within-view correlation with the teacher (held-out rollouts" in proc.stdout
    assert f"{want['frames']} held-out frames" in proc.stdout
    empty = tmp_path / "empty"
    (empty / "data").mkdir(parents=True)
    shutil.copy(out / "distill.yaml", empty / "distill.yaml")
    with pytest.raises(SystemExit, match="no data/shard"):
        check(empty, [out])
    other = tmp_path / "other"
    shutil.copytree(out, other)
    cfg = re.sub(r"(?m)^ *- close_up\n", "", (other / "distill.yaml").read_text(), count=1)
    (other / "distill.yaml").write_text(cfg)
    with pytest.raises(SystemExit, match="distilled on views"):
        check(other, [out])


def test_the_plan_spreads_kinds_difficulties_and_failure_variants():
    cfg = load_config("surrogate", ["distill.episodes=40"])
    jobs = plan_jobs(cfg.distill)
    assert {(j.kind, j.difficulty) for j in jobs[:20]} == {
        (k, d) for k in ("expert", "failed", "noisy", "random") for d in (0, 0.25, 0.5, 0.75, 1)
    }
    failed = [j.variant for j in jobs if j.kind == "failed"]
    assert failed == list(range(10))  # both scripted failures are taken in turn
    assert len({j.seed for j in jobs}) == 40


def test_a_config_with_the_student_reads_it_and_labels_it(tiny_student):
    out, _ = tiny_student
    cfg = load_config("paper/stage1_rmtl", [f"vlm.pretrained={out}", "vlm.device=cpu"])
    assert cfg.vlm.is_student and cfg.vlm.model == "PE-Core-T-16-384"
    assert cfg.privileged and cfg.distilled  # its teacher read simulator state
    assert cfg.reward_tag == " [DISTILLED reward, PRIVILEGED teacher]"  # eval, compare, plots
    assert load_config("surrogate").reward_tag == " [PRIVILEGED reward]"
    assert load_config("smoke").reward_tag == ""
    from rmtl.run.build import make_embedder, make_reward_model, render_resolution

    emb = make_embedder(cfg)
    assert isinstance(emb, StudentEmbedder) and render_resolution(cfg, emb) == 32
    rm = make_reward_model(cfg, emb)
    frames = np.zeros((2, len(cfg.render.views), 32, 32, 3), np.uint8)
    scores = rm.score(frames, np.array([0, 2]))
    assert scores.shape == (2, len(cfg.render.views)) and np.isfinite(scores).all()


@pytest.mark.slow
def test_a_preset_with_the_student_trains_a_few_hundred_steps(tiny_student, tmp_path, capsys):
    out, meta = tiny_student
    rc = main(
        [
            "train",
            "smoke",
            "--set",
            f"vlm.pretrained={out}",
            "--set",
            "run.total_steps=320",
            "--set",
            "run.checkpoint_every=320",
            "--set",
            "eval.every_steps=0",
            "--set",
            f"run.out_dir={tmp_path}",
            "--set",
            "run.name=stu",
            "--set",
            "env.vec_env=dummy",
        ]
    )
    assert rc == 0
    rows = [json.loads(x) for x in (tmp_path / "stu" / "metrics.jsonl").read_text().splitlines()]
    assert rows and rows[-1]["env_steps"] >= 320
    saved = (tmp_path / "stu" / "config.yaml").read_text()
    assert str(out) in saved and "privileged: true" in saved
    err = capsys.readouterr().err  # the run's notes say what the reward reads: pixels
    assert "DISTILLED from a PRIVILEGED teacher" in err
    assert "reads simulator state)" not in err
    follows = meta["training"]["validation"]["signal"]["follows"]
    assert ("within a view on no prompt" in err) == (not follows)


def _cli(*args):
    r = subprocess.run(
        [sys.executable, "-m", "rmtl.cli", *args], capture_output=True, text=True, timeout=300
    )
    return r.returncode, r.stderr.strip().splitlines()


def test_prompt_and_task_mismatch_are_one_line(tiny_student, tmp_path):
    out, _ = tiny_student
    rc, err = _cli(
        "config",
        "paper/stage1_rmtl",
        "--set",
        f"vlm.pretrained={out}",
        "--set",
        "scorer.baseline_prompt=a robot arm and a red cube",
    )
    assert rc == 2 and len(err) == 1 and "a robot arm and a red cube" in err[0], err
    rc, err = _cli("config", "push/stage1_rmtl", "--set", f"vlm.pretrained={out}")
    assert rc == 2 and len(err) == 1 and "distilled for task fetch_lift" in err[0], err


def test_damaged_weights_are_refused_by_checksum(tiny_student, tmp_path):
    out, _ = tiny_student
    bad = tmp_path / "bad"
    shutil.copytree(out, bad, ignore=shutil.ignore_patterns("data", "train"))
    w = bad / "model.safetensors"
    w.write_bytes(w.read_bytes()[: w.stat().st_size // 2])  # truncated
    from rmtl.errors import WeightsError

    with pytest.raises(WeightsError, match="checksum"):
        StudentEmbedder(bad, device="cpu")
    rc, err = _cli(
        "reward-report",
        "paper/stage1_rmtl",
        "--set",
        f"vlm.pretrained={bad}",
        "--episodes",
        "1",
        "--out",
        str(tmp_path / "rr"),
    )
    assert rc == 2 and len(err) == 1 and "checksum" in err[0], err


@pytest.mark.parametrize(
    "args, needle",
    [
        (["smoke"], "RANDOM-WEIGHT"),
        (["surrogate", "--set", "distill.resolution=512"], "above the teacher's input"),
        (["surrogate", "--set", "distill.student=NoSuchNet-1"], "unknown open_clip architecture"),
        (["oracle"], "not a VLM"),
    ],
)
def test_bad_distillations_are_one_line_and_leave_nothing(tmp_path, args, needle):
    out = tmp_path / "student"
    rc, err = _cli("distill", *args, "--out", str(out), "--no-progress")
    assert rc == 2 and len(err) == 1 and needle in err[0], err
    assert not out.exists()


def test_resume_of_a_finished_distillation_keeps_the_student(tiny_student, tmp_path, capsys):
    out, meta = tiny_student
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    rc = main(["distill", "--out", str(copy), "--resume", "--no-progress"])
    assert rc == 0
    # the command it suggests trains the teacher's preset (the student's task), not the lift's
    printed = capsys.readouterr().out
    assert f"use it: rmtl train surrogate --set vlm.pretrained={copy}" in printed
    # what the student follows of its teacher within a view, per target prompt, is said and kept
    sig = meta["training"]["validation"]["signal"]
    assert set(sig["within_view_corr"]) >= {"target0", "target1", "target2"}
    assert "baseline" not in sig["within_view_corr"]
    assert "within-view correlation with the teacher (held out;" in printed
    assert ("follows its teacher within a view on no prompt" in printed) == (not sig["follows"])
    again = json.loads((copy / "config.json").read_text())
    assert again["sha256"] == meta["sha256"]  # same data, same finished state: same weights
    assert again["data"]["collected_this_session"]["rollouts"] == 0


def _as_if_killed_in_collection(copy):
    """Leave a copied student folder as a distillation killed before its last shard was written."""
    (copy / "data" / "shard-00001.npz").unlink()
    shutil.rmtree(copy / "train")
    for f in ("config.json", "model.safetensors"):
        (copy / f).unlink()


def test_a_killed_collection_resumes_at_the_missing_shard(tiny_student, tmp_path):
    out, meta = tiny_student
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    _as_if_killed_in_collection(copy)
    rc = main(["distill", "--out", str(copy), "--resume", "--no-progress"])
    assert rc == 0
    again = json.loads((copy / "config.json").read_text())
    assert again["data"]["collected_this_session"]["rollouts"] == 2
    # the same seeds give the same frames and labels, and training from the same start the
    # same weights
    assert again["sha256"] == meta["sha256"]
    assert again["data"]["teacher_images"] == meta["data"]["teacher_images"]


def test_run_progress_false_silences_the_bars_and_applies_on_resume(tiny_student, tmp_path, capsys):
    """Logs of background jobs: `--set run.progress=false` turns the bars off as `--no-progress`
    does, on a resume too (it changes only what the terminal shows, so it is not 'ignored')."""
    out, meta = tiny_student
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    _as_if_killed_in_collection(copy)
    capsys.readouterr()
    assert main(["distill", "--out", str(copy), "--resume", "--set", "run.progress=false"]) == 0
    err = capsys.readouterr().err
    assert "collect:" not in err and "ignored" not in err, err
    assert json.loads((copy / "config.json").read_text())["sha256"] == meta["sha256"]
    # and the bars are there without it (the test can fail); a key a resume does not take is
    # named as ignored, and is: the same weights again
    (copy / "data" / "shard-00001.npz").unlink()
    shutil.rmtree(copy / "train")
    assert main(["distill", "--out", str(copy), "--resume", "--set", "distill.epochs=3"]) == 0
    err = capsys.readouterr().err
    assert "collect:" in err
    assert "ignored: --set distill.epochs=3 (only run.progress apply" in err, err
    assert json.loads((copy / "config.json").read_text())["sha256"] == meta["sha256"]


def test_an_existing_out_is_refused_without_resume(tiny_student):
    out, _ = tiny_student
    rc, err = _cli(
        "distill", "surrogate", "--out", str(out), *sum([["--set", s] for s in TINY], [])
    )
    assert rc == 2 and len(err) == 1 and "--resume" in err[0], err


def _tiny_oracle_run(preset, tmp_path, name):
    over = [
        "env.n_envs=2",
        "env.vec_env=dummy",
        "ppo.n_steps=40",
        "ppo.batch_size=40",
        "ppo.n_epochs=1",
        "ppo.net_arch=[32,32]",
        "run.total_steps=80",
        "run.checkpoint_every=80",
        "run.progress=false",
        "run.tensorboard=false",
        "eval.every_steps=0",
        f"run.out_dir={tmp_path}",
        f"run.name={name}",
    ]
    assert main(["train", preset, *sum((["--set", o] for o in over), [])]) == 0
    return tmp_path / name


@pytest.mark.slow
def test_the_on_policy_refresh_fine_tunes_on_a_policys_rollouts(tiny_student, tmp_path, capsys):
    out, meta = tiny_student
    run = _tiny_oracle_run("oracle", tmp_path, "lift")
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    args = ["distill", "--out", str(copy), "--resume", "--no-progress", "--policy", str(run)]
    rc = main([*args, "--set", "distill.policy_episodes=2", "--set", "distill.refresh_epochs=1"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "refreshed on 2 rollouts" in printed
    assert "within-view correlation with the teacher (on the policy's rollouts;" in printed
    new = json.loads((copy / "config.json").read_text())
    r = new["refresh"]
    assert r["data"]["rollouts_by_kind"] == {"policy": 2}
    assert r["data"]["teacher_images"] == r["data"]["frames"]
    err = r["held_out_error"]
    assert err["before"]["policy_rollouts"]["frames"] > 0 and err["after"]["base_rollouts"]
    assert new["sha256"] != meta["sha256"]  # fine-tuned
    before = json.loads((copy / "before-refresh" / "config.json").read_text())
    assert before["sha256"] == meta["sha256"]
    StudentEmbedder(copy, device="cpu")  # the refreshed folder loads (checksum)

    # another policy: a second round, beside the first one's rollouts, fine-tuned on both
    other = _tiny_oracle_run("oracle", tmp_path, "lift-2")
    again = [*args[:-1], str(other), "--set", "distill.policy_episodes=2"]
    assert main([*again, "--set", "distill.refresh_epochs=1"]) == 0
    assert "(round 1;" in capsys.readouterr().out
    two = json.loads((copy / "config.json").read_text())
    assert two["refresh"]["round"] == 1 and two["refresh"]["checkpoint"].startswith(str(other))
    assert [h["checkpoint"] for h in two["refresh_history"]] == [r["checkpoint"]]
    assert sorted(p.name for p in (copy / "data").glob("policy1-*.npz")) == ["policy1-00000.npz"]
    assert two["refresh"]["data"]["rollouts"] == 2  # this round's
    assert two["refresh"]["training"]["train_frames"] > r["training"]["train_frames"]  # both
    assert two["data"]["teacher_images_total"] == (
        meta["data"]["teacher_images"]
        + r["data"]["teacher_images"]
        + two["refresh"]["data"]["teacher_images"]
    )
    from rmtl.distill.collect import load_dataset, shard_counts

    pools = [("policy", 1), ("policy1", 1)]  # the counts, read without the frames, are the same
    n_base = len(list((copy / "data").glob("shard-*.npz")))
    assert shard_counts(copy, n_base, pools=pools) == load_dataset(copy, n_base, pools=pools).counts
    round_start = json.loads((copy / "before-refresh1" / "config.json").read_text())
    assert round_start["sha256"] == new["sha256"]
    assert two["sha256"] != new["sha256"]
    # the first round's policy again: refused (its rollouts are there; the last round is another)
    capsys.readouterr()
    assert main([*args, "--set", "distill.policy_episodes=2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "already (round 0)" in err, err
    # the last round's policy again: nothing to collect, nothing to train, the same student
    assert main([*again, "--set", "distill.refresh_epochs=1"]) == 0
    assert json.loads((copy / "config.json").read_text())["sha256"] == two["sha256"]
    # a new policy while a round is unfinished: refused
    third = _tiny_oracle_run("oracle", tmp_path, "lift-3")
    c = json.loads((copy / "config.json").read_text())
    c["refresh"]["round"] = 0  # as if round 1 had been killed before it ended
    (copy / "config.json").write_text(json.dumps(c))
    assert main([*args[:-1], str(third), "--set", "distill.policy_episodes=2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "round 1" in err and "did not finish" in err, err


@pytest.mark.slow
def test_a_policy_of_another_task_is_one_line(tiny_student, tmp_path):
    out, _ = tiny_student
    run = _tiny_oracle_run("push/oracle", tmp_path, "push")
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    rc, err = _cli("distill", "--out", str(copy), "--resume", "--policy", str(run))
    assert rc == 2 and len(err) == 1 and "task fetch_push" in err[0], err


def test_a_student_whose_format_key_comes_last_is_still_a_student(tiny_student, tmp_path):
    """A student written before `format` led the file was silently not one: the surrogate scored
    in its place (caught when its reward report equalled the teacher's to the digit)."""
    out, _ = tiny_student
    copy = tmp_path / "late"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("data", "train"))
    meta = json.loads((copy / "config.json").read_text())
    fmt = meta.pop("format")
    (copy / "config.json").write_text(json.dumps({**meta, "format": fmt}, indent=1))
    cfg = load_config("surrogate", [f"vlm.pretrained={copy}"])
    assert cfg.vlm.is_student and cfg.vlm.model == "PE-Core-T-16-384"


def test_a_surrogate_config_pointing_at_a_folder_that_is_no_student_is_refused(tmp_path):
    from rmtl.errors import ConfigError

    with pytest.raises(ConfigError, match="not a distilled student folder"):
        load_config("surrogate", [f"vlm.pretrained={tmp_path}"])


def test_the_loss_scale_by_prompt_and_within_each_micro_task():
    from rmtl.distill.train import loss_scale

    # two prompts; micro-task 0 frames swing prompt 0 by +-1, micro-task 1 frames by +-0.1
    C = np.array([[1.0, 5], [-1.0, 5], [0.1, 3], [-0.1, 3], [9.0, 9]], dtype=np.float64)
    phases = np.array([0, 0, 1, 1, 1])
    train = np.array([True, True, True, True, False])  # the last frame is held out
    by_prompt = loss_scale(C, phases, train, "prompt")
    np.testing.assert_allclose(by_prompt[0], C[:4].std(0) + 1e-6, rtol=1e-6)
    assert (by_prompt == by_prompt[0]).all()
    within = loss_scale(C, phases, train, "micro_task")
    np.testing.assert_allclose(within[0], [1.0 + 1e-6, 1e-6], rtol=1e-5)
    np.testing.assert_allclose(within[2], [0.1 + 1e-6, 1e-6], rtol=1e-5)
    # the held-out frame takes its micro-task's training scale, never its own value
    np.testing.assert_allclose(within[4], within[2])


def test_past_success_plays_the_expert_on_to_the_horizon():
    """At success the cube is 2 cm up; played on, the expert keeps lifting it."""
    from rmtl.distill.collect import Job, RolloutActor, collect_rollout
    from rmtl.envs.make import make_env
    from rmtl.phases.rule import RuleSelector
    from rmtl.run.build import make_embedder, make_reward_model

    cfg = load_config("surrogate", ["render.views=[front]"])
    task = cfg.task_spec
    rm = make_reward_model(cfg, make_embedder(cfg))
    env = make_env(task, cameras=cfg.camera_specs(), resolution=32)
    sel = RuleSelector(task, cfg.selector.bins)
    job = Job(0, "expert", 0.0, 7)
    lengths, lifts = [], []
    for past in (False, True):
        actor = RolloutActor(task, "expert", 0.0, 0, np.random.default_rng(0))
        F, emb, S, P, images = collect_rollout(env, task, sel, rm, job, actor, None, past)
        lengths.append(len(S))
        lifts.append(float(S[:, task.obs_slices["object_pos"]][:, 2].max() - env.rest_height))
        assert images == len(S) * 1 and F.shape[:2] == (len(S), 1)
    env.close()
    assert lengths[0] < lengths[1] == task.horizon
    assert lifts[0] < 0.1 < lifts[1]  # measured: 5.6 cm at success, 58 cm at the horizon


def test_label_every_keeps_every_nth_step_of_the_same_rollout_and_counts_its_labels(tmp_path):
    """``distill.label_every=3``: the rollout is played as before (same seed, same actions), its
    steps 0, 3, 6, ... are kept and labelled, and the shard and the counts say so."""
    from rmtl.distill.collect import (
        Job,
        RolloutActor,
        collect_rollout,
        load_dataset,
        shard_counts,
        write_shard,
    )
    from rmtl.envs.make import make_env
    from rmtl.phases.rule import RuleSelector
    from rmtl.run.build import make_embedder, make_reward_model

    cfg = load_config("surrogate", ["render.views=[front,side]"])
    task = cfg.task_spec
    rm = make_reward_model(cfg, make_embedder(cfg))
    env = make_env(task, cameras=cfg.camera_specs(), resolution=16)
    sel = RuleSelector(task, cfg.selector.bins)
    job = Job(0, "noisy", 1.0, 11)
    out = {}
    for every in (1, 3):
        actor = RolloutActor(task, "noisy", 0.5, 0, np.random.default_rng(5))
        out[every] = collect_rollout(env, task, sel, rm, job, actor, None, True, every)
    env.close()
    F1, _, S1, P1, n1 = out[1]
    F3, E3, S3, P3, n3 = out[3]
    assert len(S1) == task.horizon and len(S3) == -(-task.horizon // 3)
    np.testing.assert_array_equal(F3, F1[::3])
    np.testing.assert_array_equal(S3, S1[::3])
    np.testing.assert_array_equal(P3, P1[::3])
    assert n1 == len(S1) * 2 and n3 == len(S3) * 2 and E3.shape[:2] == (len(S3), 2)

    rollout = {"frames": F3, "embeddings": E3, "states": S3, "phases": P3, "images": n3}
    rollout |= {"kind": "noisy", "difficulty": 1.0, "seed": 11, "index": 0, "label_every": 3}
    write_shard(tmp_path / "data" / "shard-00000.npz", [rollout])
    counts = load_dataset(tmp_path, 1).counts
    assert counts == shard_counts(tmp_path, 1)
    assert counts["label_every"] == [3] and counts["teacher_images"] == n3 == counts["frames"]


def test_wander_holds_each_random_action_and_carries_the_arm_further_than_random():
    """``wander`` rollouts exist for the states an RL policy's exploration reaches and no script
    does: the arm far from its start. A uniform random action every step only jitters it."""
    from rmtl.distill.collect import Job, RolloutActor, collect_rollout, plan_jobs
    from rmtl.envs.make import make_env
    from rmtl.phases.rule import RuleSelector
    from rmtl.run.build import make_embedder, make_reward_model

    cfg = load_config("surrogate", ["render.views=[front]", "distill.kinds=[random,wander]"])
    assert {j.kind for j in plan_jobs(cfg.distill)} == {"random", "wander"}
    task = cfg.task_spec
    env = make_env(task, cameras=cfg.camera_specs(), resolution=16)
    space = env.action_space
    actor = RolloutActor(task, "wander", 0.0, 0, np.random.default_rng(3), hold=4)
    acts = np.stack([actor(None, space) for _ in range(12)])
    assert np.all(acts >= space.low) and np.all(acts <= space.high)
    assert all(np.array_equal(acts[k], acts[4 * (k // 4)]) for k in range(12))  # held 4 steps
    assert not np.array_equal(acts[0], acts[4]) and not np.array_equal(acts[4], acts[8])

    rm = make_reward_model(cfg, make_embedder(cfg))
    sel = RuleSelector(task, cfg.selector.bins)
    reach = {}
    for kind in ("random", "wander"):
        far = []
        for seed in range(4):
            actor = RolloutActor(task, kind, 0.0, 0, np.random.default_rng([seed, 1]), hold=10)
            job = Job(seed, kind, 1.0, 100 + seed)
            _, _, S, _, _ = collect_rollout(env, task, sel, rm, job, actor, None, True)
            grip = S[:, task.obs_slices["grip_pos"]]
            far.append(float(np.linalg.norm(grip - grip[0], axis=1).max()))
        reach[kind] = np.mean(far)
    env.close()
    assert reach["wander"] > 2 * reach["random"], reach


@pytest.mark.parametrize(
    "override, needle",
    [
        ("distill.difficulties=[1.5]", "in [0, 1]"),
        ("distill.kinds=[]", "at least one rollout kind"),
    ],
)
def test_bad_distill_settings_are_one_line(override, needle):
    from rmtl.errors import ConfigError

    with pytest.raises(ConfigError, match=re.escape(needle)):
        load_config("surrogate", [override])
