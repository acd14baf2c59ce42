"""``rmtl distill TEACHER --out DIR``: collect, label, train, write the student folder.

``TEACHER`` is a preset (or YAML) whose VLM is the teacher: an open_clip model with weights (what
users run: ``paper/stage1_rmtl``), or the PRIVILEGED surrogate (``surrogate``: what runs here).
``--set distill.*`` sets the student and the data; any other ``--set`` changes the teacher's
config. ``DIR`` becomes the student folder (``vlm.pretrained=DIR`` loads it) and keeps the data
(``data/``) and the training state (``train/``) beside it, so ``--resume`` loses nothing.
"""

from __future__ import annotations

import time
from pathlib import Path

from rmtl.errors import RmtlError

CONFIG_COPY = "distill.yaml"
REFRESH_KEYS = (
    "distill.policy_episodes",
    "distill.refresh_epochs",
    "distill.refresh_lr",
    "distill.standardise",
    "run.threads",
)
# keys every resume takes from --set: they change only what the terminal shows
RESUME_KEYS = ("run.progress",)
RUN_INFO = "distill.json"


def check_teacher(cfg) -> None:
    """One line for a teacher that cannot be distilled (before anything is built or written)."""
    v = cfg.vlm
    if cfg.reward.mode != "vlm":
        raise RmtlError(
            f"TEACHER: preset {cfg.preset}'s reward is {cfg.reward.mode}, not a VLM; give a preset "
            "whose VLM is the teacher (surrogate, paper/stage1_rmtl, ...)"
        )
    if v.is_simulated:
        raise RmtlError(
            "TEACHER: vlm.model=simulated is a timing stand-in whose embeddings mean nothing; "
            "distill a real VLM or the surrogate"
        )
    if not v.is_surrogate and not v.is_student and v.pretrained is None:
        raise RmtlError(
            "TEACHER: vlm.pretrained is null, a RANDOM-WEIGHT VLM: its embeddings are noise and "
            "a student of it learns nothing; give the teacher's weights (vlm.pretrained=TAG, "
            "FILE or DIR) or distill the surrogate"
        )
    from rmtl.vlm.student import check_architecture

    try:
        check_architecture(cfg.distill.student)
    except RmtlError as exc:
        raise RmtlError(str(exc)) from None


def check_resolution(cfg, teacher) -> None:
    size = int(teacher.input_size)
    if cfg.distill.resolution > size:
        raise RmtlError(
            f"distill.resolution: {cfg.distill.resolution} px is above the teacher's input "
            f"({size} px); a student cannot see more than its teacher did"
        )


def teacher_record(cfg, embedder) -> dict:
    privileged = bool(getattr(embedder, "privileged", False)) or cfg.vlm.is_surrogate
    rec = {
        "model": cfg.vlm.model,
        "pretrained": None if cfg.vlm.is_surrogate else cfg.vlm.pretrained,
        "preset": cfg.preset,
        "privileged": privileged,
        "input_size": int(embedder.input_size),
    }
    if cfg.vlm.is_surrogate:
        rec["surrogate"] = cfg.vlm.surrogate.model_dump(mode="json")
        rec["seed"] = cfg.run.seed
    return rec


def distill(cfg, out: Path, resume: bool = False, progress_bar: bool = True, say=print) -> dict:
    """The whole job; returns the student's ``config.json`` contents."""
    import torch

    from rmtl.config.load import dump_config
    from rmtl.distill.collect import collect, load_dataset, plan_jobs
    from rmtl.distill.train import prompt_table, train_student
    from rmtl.run.build import make_embedder, make_reward_model
    from rmtl.vlm.student import count_flops, save_student

    check_teacher(cfg)
    if cfg.run.threads:
        torch.set_num_threads(cfg.run.threads)
    t0 = time.perf_counter()
    embedder = make_embedder(cfg)
    check_resolution(cfg, embedder)
    reward_model = make_reward_model(cfg, embedder)
    out.mkdir(parents=True, exist_ok=True)
    if not resume:
        (out / CONFIG_COPY).write_text(dump_config(cfg))
    jobs = plan_jobs(cfg.distill)
    now = collect(cfg, reward_model, out, jobs, progress_bar)
    t_collect = time.perf_counter() - t0
    n_shards = -(-len(jobs) // cfg.distill.shard_episodes)
    data = load_dataset(out, n_shards)
    texts, E, roles = prompt_table(cfg, embedder)
    role_list = [roles[t] for t in texts]
    t1 = time.perf_counter()
    model, summary = train_student(cfg, data, E, role_list, out, progress_bar)
    t_train = time.perf_counter() - t1
    from rmtl import __version__

    meta = {
        "rmtl_version": __version__,
        "task": cfg.task,
        "views": list(cfg.render.views),
        "teacher": teacher_record(cfg, embedder),
        "prompts": texts,
        "prompt_roles": role_list,
        "prompt_embeddings": E.tolist(),
        "data": {
            **data.counts,
            "seeds": [cfg.distill.seed, cfg.distill.seed + cfg.distill.episodes - 1],
            "difficulties": list(cfg.distill.difficulties),
            "kinds": list(cfg.distill.kinds),
            "collected_this_session": now,
            "teacher_text_prompts": len(texts),
        },
        "training": summary,
        "flops_per_image": count_flops(model),
        "parameters": int(sum(p.numel() for p in model.parameters())),
        "wall_s": {"collect": round(t_collect, 1), "train": round(t_train, 1)},
    }
    save_student(out, model, meta)
    from rmtl.vlm.student_folder import read_student_config

    return read_student_config(out)


def _load_policy(cfg, run: str):
    """The run's newest policy, as a :class:`~rmtl.distill.collect.PolicyActor` (its task must be
    the student's)."""
    from rmtl.distill.collect import PolicyActor
    from rmtl.run.checkpoint import load_checkpoint_for_eval

    run_cfg, model, obs_rms, ckpt = load_checkpoint_for_eval(Path(run).expanduser())
    if run_cfg.task != cfg.task:
        raise RmtlError(
            f"--policy: {run} is a run of task {run_cfg.task}; the student is of task {cfg.task}"
        )
    if run_cfg.env.phases != cfg.env.phases:
        raise RmtlError(
            f"--policy: {run} was trained with env.phases={run_cfg.env.phases}, the distillation "
            f"renders with env.phases={cfg.env.phases}"
        )
    from rmtl.run.checkpoint import load_obs_rms

    _, clip = load_obs_rms(ckpt)
    return PolicyActor(model, obs_rms, clip), ckpt


POLICY_SOURCE = "policy-source.json"
"""``data/policy-source.json``: the refresh rounds, in order, each its policy's checkpoint and how
many rollouts it collected (round 0's in ``data/policy-*.npz``, round r's in
``data/policy{r}-*.npz``)."""


def _refresh_rounds(out: Path, meta: dict) -> list[dict]:
    import json

    marker = out / "data" / POLICY_SOURCE
    if marker.is_file():
        return json.loads(marker.read_text())["rounds"]
    if isinstance(meta.get("refresh"), dict):  # refreshed before the marker existed
        r = meta["refresh"]
        ckpt = str(Path(r["checkpoint"]).expanduser().resolve())
        return [{"checkpoint": ckpt, "episodes": r["data"]["rollouts"]}]
    return []


def _claim_round(out: Path, ckpt, meta: dict, episodes: int) -> tuple[int, list[dict]]:
    """The refresh round this ``--policy`` is: the last round again (its checkpoint: a killed
    refresh resumes, a finished one does nothing), or a new round after the last finished one,
    whose fine-tuning sees the base data and every round's policy rollouts (the data aggregate,
    as DAgger's do). An earlier round's policy, or a new policy while the last round is
    unfinished, is refused in one line: its rollouts would be reused or mixed up."""
    import json
    import os

    src = str(Path(ckpt).expanduser().resolve())
    rounds = _refresh_rounds(out, meta)
    if rounds and rounds[-1]["checkpoint"] == src:
        return len(rounds) - 1, rounds
    for k, r in enumerate(rounds[:-1]):
        if r["checkpoint"] == src:
            raise RmtlError(
                f"--policy: {out} was refreshed on {src} already (round {k}); its last round is "
                f"{rounds[-1]['checkpoint']}: give a new policy, or that one to resume it"
            )
    done = meta.get("refresh", {}).get("round", 0 if "refresh" in meta else -1)
    if rounds and done != len(rounds) - 1:
        raise RmtlError(
            f"--policy: {out}'s refresh round {len(rounds) - 1} on {rounds[-1]['checkpoint']} did "
            "not finish; resume it first (--policy with that checkpoint)"
        )
    rounds = [*rounds, {"checkpoint": src, "episodes": int(episodes)}]
    marker = out / "data" / POLICY_SOURCE
    marker.parent.mkdir(parents=True, exist_ok=True)
    tmp = marker.with_name(f".tmp-{marker.name}")
    tmp.write_text(json.dumps({"rounds": rounds}) + "\n")
    os.replace(tmp, marker)
    return len(rounds) - 1, rounds


def refresh(cfg, out: Path, run: str, progress_bar: bool = True) -> dict:
    """The on-policy refresh: the trained policy's rollouts, teacher-labelled, added to the data;
    the student fine-tuned on both. The student before it stays in ``before-refresh/``; the
    held-out error on the policy's rollouts before and after goes in ``config.json``.

    A refreshed folder refreshed again on another policy is a new round ``r``: its rollouts go
    beside the earlier rounds' (``data/policy{r}-*.npz``), the student of the round before stays in
    ``before-refresh{r}/``, and the fine-tuning sees the base data and every round's rollouts."""
    import shutil

    import torch

    from rmtl.distill.collect import (
        POLICY_INDEX,
        ROUND_STRIDE,
        collect,
        load_dataset,
        plan_policy_jobs,
        policy_prefix,
        shard_counts,
    )
    from rmtl.distill.train import held_out, prompt_table, train_student, validation
    from rmtl.run.build import make_embedder, make_reward_model
    from rmtl.vlm.student import load_student, save_student
    from rmtl.vlm.student_folder import CONFIG_NAME, WEIGHTS_NAME, read_student_config

    if not (out / CONFIG_NAME).is_file():
        raise RmtlError(
            f"--policy: {out} holds no finished student; distill it first (rmtl distill TEACHER "
            f"--out {out}), then refresh it with --policy"
        )
    check_teacher(cfg)
    if cfg.run.threads:
        torch.set_num_threads(cfg.run.threads)
    policy, ckpt = _load_policy(cfg, run)
    d = cfg.distill
    current = read_student_config(out)
    r, rounds = _claim_round(out, ckpt, current, d.policy_episodes)
    if rounds[r]["episodes"] != d.policy_episodes:
        raise RmtlError(
            f"distill.policy_episodes: round {r} on this policy collected "
            f"{rounds[r]['episodes']}; resume it with --set distill.policy_episodes="
            f"{rounds[r]['episodes']}"
        )
    before_dir = out / ("before-refresh" if r == 0 else f"before-refresh{r}")
    if not (before_dir / CONFIG_NAME).is_file():  # keep the student the refresh starts from
        tmp = out / ".tmp-before-refresh"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        for f in (WEIGHTS_NAME, CONFIG_NAME):
            shutil.copy2(out / f, tmp / f)
        tmp.rename(before_dir)
    base_meta = read_student_config(out / "before-refresh")  # the student no round has touched
    round_meta = read_student_config(before_dir)
    init, _ = load_student(before_dir)
    embedder = make_embedder(cfg)
    reward_model = make_reward_model(cfg, embedder)
    t0 = time.perf_counter()
    jobs = plan_policy_jobs(d, r)
    prefix = policy_prefix(r)
    now = collect(cfg, reward_model, out, jobs, progress_bar, policy=policy, prefix=prefix)
    t_collect = time.perf_counter() - t0
    n_base = -(-d.episodes // d.shard_episodes)
    pools = [
        (policy_prefix(k), -(-x["episodes"] // d.shard_episodes))
        for k, x in enumerate(rounds[: r + 1])
    ]
    data = load_dataset(out, n_base, pools=pools)
    texts, E, roles = prompt_table(cfg, embedder)
    role_list = [roles[t] for t in texts]
    names = {"views": list(cfg.render.views), "roles": role_list}
    val = held_out(data.rollout, d.val_every)
    lo = POLICY_INDEX + r * ROUND_STRIDE
    pol = (data.rollout >= lo) & (data.rollout < lo + ROUND_STRIDE)  # this round's
    C = data.embeddings[~val] @ E.T
    mu, sd = C.mean(0), C.std(0) + 1e-6

    def errors(model) -> dict:
        return {
            "policy_rollouts": validation(model, data, val & pol, E, mu, sd, names),
            "base_rollouts": validation(
                model, data, val & (data.rollout < POLICY_INDEX), E, mu, sd, names
            ),
        }

    before = errors(init)
    t1 = time.perf_counter()
    model, summary = train_student(
        cfg,
        data,
        E,
        role_list,
        out,
        progress_bar,
        init=init,
        epochs=d.refresh_epochs,
        lr=d.refresh_lr,
        state_name="train-refresh" if r == 0 else f"train-refresh{r}",
    )
    after = errors(model)
    counts = shard_counts(out, 0, pools=pools[r:])  # this round's rollouts
    everything = shard_counts(out, 0, pools=pools)
    meta = {
        **{
            k: v
            for k, v in base_meta.items()
            if k not in ("format", "architecture", "resolution", "dim", "preprocess", "sha256")
        },
        "refresh_history": [
            *round_meta.get("refresh_history", []),
            *([round_meta["refresh"]] if "refresh" in round_meta else []),
        ],
        "refresh": {
            "round": r,
            "policy": str(run),
            "checkpoint": str(ckpt),
            "data": {**counts, "collected_this_session": now},
            "training": summary,
            "held_out_error": {"before": before, "after": after},
            "wall_s": {"collect": round(t_collect, 1), "train": round(time.perf_counter() - t1, 1)},
        },
    }
    meta["data"] = {
        **base_meta["data"],
        "teacher_images_total": base_meta["data"]["teacher_images"] + everything["teacher_images"],
    }
    save_student(out, model, meta)
    return read_student_config(out)
