"""``rmtl reproduce``: the paper's whole evidence as one resumable job, built on ``rmtl sweep``.

Phases, each skipped when a previous session finished it (``--resume``):

1. ``stage1`` -- a sweep: RMTL and every Stage-1 baseline / ablation x seeds (the paper's
   preset and the ``ablations/*`` presets; with ``--reward surrogate|oracle`` the same presets
   with their reward swapped for the PRIVILEGED stand-in). Every run checkpoints at 14/15 of its
   budget: the paper's Stage-2 worker is its 560k-of-600k checkpoint.
2. ``stage2`` -- a sweep: the learned manager (``paper/stage2_rmtl``) over each seed's RMTL worker
   at that checkpoint.
3. ``compare-seedK`` -- ``rmtl compare`` on 1000 paired seeds per seed: the learned manager, the
   rule on the same (Stage-2) worker -- the paper's pair, which differ only in the selector --,
   the rule on the Stage-1 worker, the non-hierarchical worker and the single prompt.
4. ``reward-report`` -- ``rmtl reward-report`` of the RMTL Stage-1 config (the alpha figures).
5. ``figures`` -- ``rmtl figures`` over all of it.
6. ``report.md`` -- the paper's table beside this run's numbers, the Stage-1 sweep table, the
   figures.

``--dry-run`` writes and prints the plan (which runs, in which order, which depends on which)
and runs nothing. Ctrl-C stops at the current phase (sweeps checkpoint their trials);
``rmtl reproduce --out DIR --resume`` continues.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import yaml

from rmtl.errors import ConfigError, RmtlError
from rmtl.run.logs import say
from rmtl.run.signals import signals_interrupt

# The paper's behavioural comparison (fetch grasp-and-lift, 1000 paired seeds, random init).
PAPER = {
    "manager": 0.98,
    "rule (same worker)": 0.94,
    "non-hierarchical worker": 0.89,
    "single prompt": 0.0,
    "agreement": 0.73,
}

# Stage-1 entries: (label, preset); the reward swap applies to all of them.
STAGE1 = [
    ("rmtl", "paper/stage1_rmtl"),
    ("single_prompt_6views", "ablations/single_prompt_6views"),
    ("single_prompt_wide_view", "ablations/single_prompt_wide_view"),
    ("no_curriculum", "ablations/no_curriculum"),
    ("plain_ppo", "ablations/plain_ppo"),
]
REWARDS = {
    "vlm": [],
    # the surrogate preset's changes to the paper's run (its PPO schedule included)
    "surrogate": [
        "privileged=true",
        "vlm.model=surrogate",
        "vlm.device=cpu",
        "ppo.lr_schedule=linear",
        "env.vec_env=dummy",
    ],
    "oracle": ["privileged=true", "reward.mode=oracle", "env.vec_env=dummy"],
}
PLAN_NAME = "plan.json"
DEFAULTS = {"reward": "vlm", "seeds": 3}  # the CLI's: a resume that names neither changed none


def _say(msg: str) -> None:
    say(f"rmtl reproduce: {msg}")


def worker_step(steps: int) -> int:
    """The Stage-2 worker's checkpoint: 14/15 of the budget (the paper's 560k of 600k)."""
    return steps * 14 // 15


# Four runs share each GPU and, through the shared scorer, one copy of the VLM (paper_grid's
# figure): the GPU's memory holds the model once (bigG-448: ~4.5 GiB in bf16), so the share is
# set by throughput, not memory.
GPU_PER_RUN = 0.25


def make_plan(
    reward: str,
    seeds: int,
    steps: int,
    stage2_steps: int,
    episodes: int,
    out: Path,
    overrides: list[str] = (),
    report_episodes: int = 20,
    eval_episodes: int = 200,
    stage2_overrides: list[str] = (),
    max_concurrent: int | None = None,
    gpu_per_run: float = GPU_PER_RUN,
) -> dict:
    """Everything ``rmtl reproduce`` will run, in order, with what each phase needs.

    With ``reward="vlm"`` every run asks Ray for ``gpu_per_run`` of a GPU (Ray hides the GPUs
    from a trial that asks for none) and scores through the shared scorer (``vlm.backend=ray``:
    one copy of the model per GPU, not one per run), as the ``paper_grid`` sweep does."""
    if reward not in REWARDS:
        raise ConfigError(f"--reward: one of {', '.join(REWARDS)}, not {reward!r}")
    if seeds < 1 or steps < 15 or stage2_steps < 1 or episodes < 1:
        raise ConfigError(
            "--seeds, --steps (>= 15), --stage2-steps and --episodes must be positive"
        )
    if report_episodes < 1 or eval_episodes < 1:
        raise ConfigError("--report-episodes and --eval-episodes must be positive")
    if max_concurrent is not None and max_concurrent < 1:
        raise ConfigError(f"--max-concurrent must be at least 1, got {max_concurrent}")
    if not 0 <= gpu_per_run <= 1:
        raise ConfigError(f"--gpu-per-run must be in [0, 1], got {gpu_per_run}")
    out = Path(out)
    vlm_runs = reward == "vlm" and gpu_per_run > 0
    resources = {"cpu": 1, **({"gpu": gpu_per_run} if vlm_runs else {})}
    shared = ["vlm.backend=ray"] if vlm_runs else []
    swap = REWARDS[reward]
    entries = [
        (label, preset)
        for label, preset in STAGE1
        # the oracle ignores prompts: a single-prompt baseline has no meaning with it
        if not (reward == "oracle" and label.startswith("single_prompt"))
    ]
    every = max(steps // 15, 1)
    stage1 = {
        "name": "stage1",
        "out_dir": str(out),
        "seeds": list(range(seeds)),
        "set": [
            *swap,
            f"run.total_steps={steps}",
            f"run.checkpoint_every={every}",
            "run.keep_checkpoints=5",  # the 14/15 one survives interruptions near the end
            "run.threads=1",
            *shared,
            *overrides,
        ],
        "resources": resources,
        "max_concurrent": max_concurrent,
        "eval": {"episodes": eval_episodes, "difficulty": 1.0, "seed": 0, "n_envs": 8},
        "trials": [{"name": label, "preset": preset} for label, preset in entries],
    }
    wstep = worker_step(steps)
    wstep -= wstep % every  # on a checkpoint
    stage1_trials = out / "stage1" / "trials"
    stage2 = {
        "name": "stage2",
        "out_dir": str(out),
        "seeds": list(range(seeds)),
        "set": [
            f"run.total_steps={stage2_steps}",
            f"stage2.freeze_steps={max(stage2_steps // 4, 1)}",
            "run.threads=1",
            *shared,
            *overrides,
            *stage2_overrides,
        ],
        "resources": resources,
        "max_concurrent": max_concurrent,
        "eval": {"episodes": eval_episodes, "difficulty": 1.0, "seed": 0, "n_envs": 8},
        "trials": [
            {
                "name": "manager",
                "preset": "paper/stage2_rmtl",
                "worker": str(stage1_trials / f"rmtl-seed{{seed}}@{wstep}"),
            }
        ],
    }
    phases = [
        {"id": "stage1", "kind": "sweep", "needs": [], "trials": len(entries) * seeds},
        {"id": "stage2", "kind": "sweep", "needs": ["stage1"], "trials": seeds},
    ]
    compares = []
    for k in range(seeds):
        s1 = stage1_trials / f"rmtl-seed{k}"
        rows = [
            ("learned manager", str(out / "stage2" / "trials" / f"manager-seed{k}")),
            ("rule (same worker)", str(out / "stage2" / "trials" / f"manager-seed{k}") + "@rule"),
            ("rule (Stage-1 worker)", f"{s1}@{wstep}"),
            ("non-hierarchical worker", str(stage1_trials / f"plain_ppo-seed{k}")),
        ]
        if reward != "oracle":
            rows.append(("single prompt", str(stage1_trials / f"single_prompt_6views-seed{k}")))
        compares.append(f"compare-seed{k}")
        phases.append(
            {
                "id": f"compare-seed{k}",
                "kind": "compare",
                "needs": ["stage1", "stage2"],
                "rows": rows,
                "episodes": episodes,
            }
        )
    # the reward report measures a VLM reward: the oracle has none (its phase could never run)
    report = [] if reward == "oracle" else ["reward-report"]
    if report:
        phases.append(
            {
                "id": "reward-report",
                "kind": "reward-report",
                "needs": [],
                "preset": "paper/stage1_rmtl",
                "set": [*swap, *overrides],
                "episodes": report_episodes,
            }
        )
    phases.append(
        {
            "id": "figures",
            "kind": "figures",
            "needs": ["stage1", "stage2", *compares, *report],
        }
    )
    phases.append({"id": "report", "kind": "report", "needs": ["figures"]})
    return {
        "reward": reward,
        "privileged": reward != "vlm",
        "seeds": seeds,
        "steps": steps,
        "stage2_steps": stage2_steps,
        "worker_step": wstep,
        "episodes": episodes,
        "overrides": list(overrides),
        "stage2_overrides": list(stage2_overrides),
        "sweeps": {"stage1": stage1, "stage2": stage2},
        "phases": phases,
    }


def describe(plan: dict) -> str:
    lines = [
        f"rmtl reproduce: reward {plan['reward']}"
        + (" (PRIVILEGED rehearsal)" if plan["privileged"] else "")
        + f", {plan['seeds']} seed(s), Stage 1 {plan['steps']:,} env steps, Stage 2 "
        f"{plan['stage2_steps']:,} over the worker at {plan['worker_step']:,}"
    ]
    for i, ph in enumerate(plan["phases"], 1):
        needs = f" (after {', '.join(ph['needs'])})" if ph["needs"] else ""
        lines.append(f"{i}. {ph['id']}{needs}")
        if ph["kind"] == "sweep":
            sw = plan["sweeps"][ph["id"]]
            for t in sw["trials"]:
                w = f" over {t['worker']}" if "worker" in t else ""
                lines.append(f"   {t['name']} x seeds {sw['seeds']}: {t['preset']}{w}")
        if ph["kind"] == "compare":
            for label, target in ph["rows"]:
                lines.append(f"   {label}: {target}")
    return "\n".join(lines)


# -- running ------------------------------------------------------------------------------------
def _done_path(out: Path) -> Path:
    return out / "done.json"


def _done(out: Path) -> dict:
    p = _done_path(out)
    return json.loads(p.read_text()) if p.is_file() else {}


def _partial_path(out: Path) -> Path:
    return out / "partial.json"  # wall time of phases stopped before they finished


def _stopped(out: Path, phase: str, wall_s: float) -> None:
    p = _partial_path(out)
    d = json.loads(p.read_text()) if p.is_file() else {}
    d[phase] = round(d.get(phase, 0.0) + wall_s, 1)
    p.write_text(json.dumps(d, indent=1))


def _mark(out: Path, phase: str, wall_s: float) -> None:
    """A finished phase; its wall time includes the sessions it was stopped in."""
    p = _partial_path(out)
    partial = json.loads(p.read_text()) if p.is_file() else {}
    earlier = partial.pop(phase, 0.0)
    d = _done(out)
    d[phase] = {
        "wall_s": round(wall_s + earlier, 1),
        "earlier_sessions_s": earlier,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    _done_path(out).write_text(json.dumps(d, indent=1))
    p.write_text(json.dumps(partial, indent=1))


def run_phase(plan: dict, ph: dict, out: Path, address: str | None) -> int:
    kind = ph["kind"]
    if kind == "sweep":
        from rmtl.sweep.run import run_sweep

        spec_file = out / f"{ph['id']}.yaml"
        spec_file.write_text(yaml.safe_dump(plan["sweeps"][ph["id"]], sort_keys=False))
        resume = (out / ph["id"] / "sweep.yaml").is_file()
        return run_sweep(spec_file, address=address, resume=resume)
    if kind == "compare":
        from rmtl.eval.compare import compare, markdown, plot

        rows = compare(
            [t for _, t in ph["rows"]],
            ph["episodes"],
            seed=0,
            difficulty=1.0,
            n_envs=8,
            warn=_say,
        )
        for r, (label, _) in zip(rows, ph["rows"]):
            r["role"] = label
        d = out / ph["id"]
        d.mkdir(parents=True, exist_ok=True)
        (d / "compare.json").write_text(json.dumps(rows, indent=1))
        (d / "compare.md").write_text(markdown(rows))
        plot(rows, d / "compare.png")
        return 0
    if kind == "reward-report":
        from rmtl.config.load import load_config
        from rmtl.eval.report import reward_report

        if plan.get("reward") == "oracle":  # a plan written before the phase was left out
            _say("reward-report: skipped (the oracle reward has no VLM to report on)")
            return 0

        cfg = load_config(ph["preset"], ph["set"])
        reward_report(cfg, ph["episodes"], out / "reward-report", progress_bar=False)
        return 0
    if kind == "figures":
        from rmtl.eval.figures import make_figures

        paths = [out / "stage1", out / "stage2", out / "reward-report"]
        paths += [out / p["id"] for p in plan["phases"] if p["kind"] == "compare"][:1]
        story = out / "stage1" / "trials" / "rmtl-seed0"
        make_figures([p for p in paths if p.is_dir()], out / "figures", story=story)
        return 0
    if kind == "report":
        write_report(plan, out)
        return 0
    raise RmtlError(f"unknown phase kind {kind!r}")


def reproduce(plan: dict, out: Path, address: str | None = None) -> int:
    out.mkdir(parents=True, exist_ok=True)
    (out / PLAN_NAME).write_text(json.dumps(plan, indent=1))
    t_all = time.perf_counter()
    for ph in plan["phases"]:
        if ph["id"] in _done(out):
            _say(f"{ph['id']}: done in an earlier session")
            continue
        _say(f"{ph['id']} ...")
        t0 = time.perf_counter()
        try:
            with signals_interrupt("rmtl reproduce"):  # SIGTERM/SIGHUP to the job: as Ctrl-C
                rc = run_phase(plan, ph, out, address)
        except KeyboardInterrupt:
            rc = 130
        if rc != 0:
            _stopped(out, ph["id"], time.perf_counter() - t0)
            _say(
                f"{ph['id']} stopped (exit {rc}); continue with: rmtl reproduce --out {out} --resume"
            )
            return rc
        _mark(out, ph["id"], time.perf_counter() - t0)
    wall = sum(v["wall_s"] for v in _done(out).values())
    _say(
        f"done: {out / 'report.md'} ({time.perf_counter() - t_all:.0f} s this session, {wall:.0f} s in all)"
    )
    return 0


# -- the report ---------------------------------------------------------------------------------
def _pct(x) -> str:
    return "—" if x is None or x != x else f"{100 * x:.1f}"


def write_report(plan: dict, out: Path) -> Path:
    """``report.md``: the paper's behaviour table beside this run's, Stage 1 over seeds, figures."""
    import numpy as np

    from rmtl.sweep.report import seed_interval
    from rmtl.sweep.report import write_report as sweep_report

    tag = " (PRIVILEGED reward: the machinery, not a VLM)" if plan["privileged"] else ""
    per_role: dict[str, list[dict]] = {}
    for ph in plan["phases"]:
        if ph["kind"] == "compare" and (out / ph["id"] / "compare.json").is_file():
            for r in json.loads((out / ph["id"] / "compare.json").read_text()):
                per_role.setdefault(r["role"], []).append(r)
    s2_set = plan.get("sweeps", {}).get("stage2", {}).get("set", [])
    freeze = [o.split("=", 1)[1] for o in s2_set if o.startswith("stage2.freeze_steps=")]
    freeze_text = f" (the worker frozen for the first {int(freeze[-1]):,})" if freeze else ""
    lines = [
        f"# rmtl reproduce: reward {plan['reward']}{tag}",
        "",
        f"{plan['seeds']} training seed(s); Stage 1 {plan['steps']:,} env steps per run; Stage 2 "
        f"{plan['stage2_steps']:,}{freeze_text} over the worker at {plan['worker_step']:,}; each "
        f"policy on {plan['episodes']} paired seeds at d = 1. The paper's numbers are for the "
        "real VLM (PE-Core-bigG-14-448, 600k + 200k steps, the worker frozen for the first 50k).",
        "",
        "| policy | paper | this run: success, mean over seeds (%) | 95% CI across seeds | per seed (95% Wilson) | agreement with the rule |",
        "|---|---|---|---|---|---|",
    ]
    for role in [
        "learned manager",
        "rule (same worker)",
        "rule (Stage-1 worker)",
        "non-hierarchical worker",
        "single prompt",
    ]:
        rs = per_role.get(role)
        paper = {
            "learned manager": PAPER["manager"],
            "rule (same worker)": PAPER["rule (same worker)"],
            "non-hierarchical worker": PAPER["non-hierarchical worker"],
            "single prompt": PAPER["single prompt"],
        }.get(role)
        if not rs:
            lines.append(f"| {role} | {_pct(paper)} | not run | | | |")
            continue
        m, lo, hi = seed_interval([r["success_rate"] for r in rs])
        per_seed = ", ".join(
            f"{100 * r['success_rate']:.1f} [{100 * r['ci95'][0]:.1f}, {100 * r['ci95'][1]:.1f}]"
            for r in rs
        )
        agree = [r["agreement"] for r in rs if r.get("agreement") is not None]
        ag = (
            f"{100 * float(np.mean(agree)):.1f} (paper {100 * PAPER['agreement']:.0f})"
            if role == "learned manager" and agree
            else "—"
        )
        lines.append(
            f"| {role} | {_pct(paper)} | {_pct(m)} | [{_pct(lo)}, {_pct(hi)}] | {per_seed} | {ag} |"
        )
    if plan["reward"] == "surrogate" and per_role.get("single prompt"):
        lines += [
            "",
            "Why the single prompt learns here and not in the paper: the PRIVILEGED surrogate's "
            "global prompt responds as its grasp target does -- to grasp progress and, through "
            "its crosstalk, to the other micro-tasks' progress, all computed from simulator "
            "state -- so it carries a chain-wide signal by construction; a real VLM's single "
            "prompt scored 0% in the paper. This row measures the machinery, not the "
            "single-prompt baseline.",
        ]
    lines += ["", "## Stage 1 over seeds", ""]
    if (out / "stage1" / "sweep.yaml").is_file():
        lines.append(sweep_report(out / "stage1")["markdown_text"])
    lines += ["## Figures", ""]
    figs = out / "figures"
    for png in sorted(figs.glob("*.png")):
        lines.append(f"![{png.stem}](figures/{png.name})")
    lines += [
        "",
        "Data behind each figure: `figures/` (`figures/figures.md` says what came from where).",
    ]
    done = _done(out)
    if done:
        lines += [
            "",
            "## Where the time went",
            "",
            "| phase | wall s (all sessions) | of it in sessions stopped before the end |",
            "|---|---|---|",
        ]
        lines += [
            f"| {k} | {v['wall_s']:.0f} | {v.get('earlier_sessions_s', 0):.0f} |"
            for k, v in done.items()
        ]
        lines.append(f"| **all** | {sum(v['wall_s'] for v in done.values()):.0f} | |")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def validate_plan(plan: dict) -> None:
    """Load every config the plan will run (each Stage-1 trial with its settings, Stage 2's
    preset with its own), so a bad ``--set`` is one line before anything is written."""
    from rmtl.config.load import load_config

    s1 = plan["sweeps"]["stage1"]
    for t in s1["trials"]:
        load_config(t["preset"], [*s1["set"], "run.seed=0"])
    s2 = plan["sweeps"]["stage2"]
    for t in s2["trials"]:
        load_config(t["preset"], [*s2["set"], "run.seed=0"])
    for ph in plan["phases"]:
        if ph["kind"] == "reward-report":
            load_config(ph["preset"], ph["set"])


def read_plan(out: Path) -> dict:
    try:
        plan = json.loads((out / PLAN_NAME).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RmtlError(
            f"--resume: {out / PLAN_NAME} is damaged ({type(exc).__name__}: {exc}); restore it "
            "or start again with another --out"
        ) from None
    if not isinstance(plan, dict) or not {"phases", "sweeps", "reward"} <= set(plan):
        raise RmtlError(f"--resume: {out / PLAN_NAME} is not a reproduce plan")
    return plan


def gpus_reachable(args) -> bool:
    """A GPU this job can schedule on: here, or on the cluster it joins (Ray's count there)."""
    if args.address or os.environ.get("RAY_ADDRESS"):
        return True  # the cluster's GPUs are Ray's to count; its trials wait for them
    import torch

    return torch.cuda.is_available()
