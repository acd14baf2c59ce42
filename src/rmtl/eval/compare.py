"""``rmtl compare RUN[@SELECTOR] ... --episodes 1000 --seed 0``: the paper's comparison table.

Every run is evaluated on the *same* paired seeds (episode i starts from seed + i at difficulty
d), so differences between rows are differences between policies, not between start states.
A row is a run directory or checkpoint with its own selector, or ``RUN@rule`` / ``RUN@manager``
for the same worker under another selector (e.g. a Stage-2 run's worker under the rule);
``RUN@STEP`` (``RUN@560k``, also ``RUN@560k@rule``) takes the run's checkpoint at that step. The
paper's four rows: the learned manager (a Stage-2 run), the rule (its Stage-1 worker), the
non-hierarchical worker (``ablations/plain_ppo``) and the single prompt
(``ablations/single_prompt_6views``).

Writes ``compare.json``, ``compare.md`` and ``compare.png`` (success with its 95% interval and
the task's outcome breakdown per row -- lift: reached / grasped / lifted) into ``--out``. Runs
of different tasks (or horizons) are refused: they cannot share paired seeds.
"""

from __future__ import annotations

from pathlib import Path

from rmtl.errors import RmtlError
from rmtl.run.logs import say


def parse_target(text: str) -> tuple[Path, str]:
    """``RUN``, ``RUN@rule`` / ``RUN@manager`` (another selector), ``RUN@STEP`` (the checkpoint at
    that env step, e.g. ``RUN@560k``) or ``RUN@STEP@rule`` -> (run dir or checkpoint, selector)."""
    from rmtl.run.checkpoint import at_step

    sel = "run"
    parts = text.split("@")
    if not Path(text).exists() and any(p in ("rule", "manager") for p in parts[1:-1]):
        raise RmtlError(f"{text}: @rule / @manager comes last (RUN@STEP@rule, e.g. RUN@560k@rule)")
    head, _, last = text.rpartition("@")
    if head and last in ("rule", "manager"):
        text, sel = head, last
    head, _, last = text.rpartition("@")
    if head and not last[:1].isdigit() and not Path(text).exists():
        raise RmtlError(
            f"{text}: after @ comes rule, manager or a step count (e.g. @560k), not {last!r}"
        )
    return at_step(text), sel


def task_of(cfg) -> tuple:
    """What must match for success rates to be comparable."""
    return (cfg.task, cfg.env.max_episode_steps)


def row_label(cfg, run_dir: Path, selector: str) -> str:
    kind = cfg.selector.kind if selector == "run" else selector
    what = {
        "manager": "learned manager",
        "rule": "rule selector" if cfg.env.phases else "non-hierarchical worker",
    }[kind]
    if cfg.scorer.mode == "single_prompt" and cfg.reward.mode == "vlm":
        what = "single prompt"
    return f"{what} ({cfg.preset}, {run_dir.name}){cfg.reward_tag}"


def compare(
    targets: list[str],
    episodes: int,
    seed: int,
    difficulty: float,
    n_envs: int,
    warn,
    keep_episodes: bool = False,
):
    """Evaluate each target on the same paired seeds; one row per target. ``keep_episodes``
    adds ``episode_success``, the per-episode outcomes in seed order as a string of 0/1."""
    from rmtl.eval.evaluate import evaluate, pick_selector
    from rmtl.run.checkpoint import load_checkpoint_for_eval

    loaded = []
    for t in targets:
        path, sel = parse_target(t)
        if not path.exists():
            raise RmtlError(f"{path}: no such run directory or checkpoint")
        cfg, model, obs_rms, ckpt = load_checkpoint_for_eval(path, warn=warn)
        loaded.append((t, cfg, model, obs_rms, ckpt, pick_selector(cfg, ckpt, sel), sel))
    tasks = {task_of(x[1]) for x in loaded}
    if len(tasks) > 1:
        raise RmtlError(
            "runs of different tasks cannot share paired seeds: "
            + ", ".join(f"{x[0]} {task_of(x[1])}" for x in loaded)
        )
    rows = []
    for t, cfg, model, obs_rms, ckpt, selector, sel in loaded:
        result, _ = evaluate(
            model,
            cfg,
            obs_rms,
            episodes=episodes,
            seed=seed,
            difficulty=difficulty,
            n_envs=n_envs,
            selector=selector,
            progress=True,
        )
        run_dir = ckpt.parent.parent
        task = cfg.task_spec
        rows.append(
            {
                "target": t,
                "task": task.name,
                "outcome_keys": list(task.outcome_keys),
                "phase_names": list(task.phase_names),
                "label": row_label(cfg, run_dir, sel),
                "checkpoint": str(ckpt),
                "preset": cfg.preset,
                "privileged_reward": cfg.privileged,
                "reward_tag": cfg.reward_tag,
                # a non-hierarchical worker (env.phases false): the rule still picks the reward's
                # micro-task, but the policy never sees one -- shares and agreement mean nothing
                "sees_micro_task": bool(cfg.env.phases),
                **result.to_dict(),
            }
        )
        if keep_episodes:
            rows[-1]["episode_success"] = "".join("1" if x else "0" for x in result.episode_success)
        say(f"  {rows[-1]['label']}: success {result.success_rate:.3f}")
    return rows


def _outcome_keys(rows: list[dict]) -> list[str]:
    # rows written before tasks were data are the lift task's
    return list(rows[0].get("outcome_keys", ("reached", "grasped", "lifted")))


def markdown(rows: list[dict]) -> str:
    keys = _outcome_keys(rows)
    lines = [
        "| policy | success (95% CI) | "
        + " | ".join(keys)
        + " | mean steps to success | micro-task shares | agreement with rule |",
        "|---|---|" + "---|" * len(keys) + "---|---|---|",
    ]
    for r in rows:
        lo, hi = r["ci95"]
        names = r.get("phase_names") or [f"phase{i}" for i in range(len(r["phase_share"]))]
        shares = " / ".join(f"{n} {s:.2f}" for n, s in zip(names, r["phase_share"]))
        steps = "—" if r["mean_steps_to_success"] is None else f"{r['mean_steps_to_success']:.1f}"
        agree = "—" if r["agreement"] is None else f"{r['agreement']:.3f}"
        if not r.get("sees_micro_task", True):
            shares = agree = "— (sees no micro-task)"
        lines.append(
            f"| {r['label']} | {r['success_rate']:.3f} [{lo:.3f}, {hi:.3f}] | "
            + "".join(f"{r[k + '_rate']:.3f} | " for k in keys)
            + f"{steps} | {shares} | {agree} |"
        )
    r0 = rows[0]
    lines.append("")
    lines.append(
        f"{r0['episodes']} paired-seed episodes per row (seeds {r0['seed']}.."
        f"{r0['seed'] + r0['episodes'] - 1}, d = {r0['difficulty']}; task "
        f"{r0.get('task', 'fetch_lift')}). Agreement: share of the selector's decisions (greedy) "
        "equal to the task rule's label."
    )
    return "\n".join(lines) + "\n"


def legend_label(r: dict) -> str:
    """The policy's role (rmtl reproduce names them) or its label, its agreement with the rule
    where the policy sees micro-tasks and a learned selector chose them, and the PRIVILEGED mark."""
    if r.get("role"):
        text = f"{r['role']} ({r['preset']}, {Path(r['checkpoint']).parent.parent.name})"
    else:
        text = r["label"].removesuffix(_tag(r))
    ag = r.get("agreement")
    if not r.get("sees_micro_task", True):
        text += "; sees no micro-task"
    elif ag is not None and ag < 1.0:
        text += f"; agreement with the rule {ag:.3f}"
    return text + _tag(r)


def _tag(r: dict) -> str:
    """A row's reward mark (rows written before ``reward_tag`` carry the privileged flag only)."""
    if "reward_tag" in r:
        return r["reward_tag"]
    return " [PRIVILEGED reward]" if r.get("privileged_reward") else ""


def plot(rows: list[dict], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    outcomes = _outcome_keys(rows)
    keys = ("success_rate", *(f"{k}_rate" for k in outcomes))
    x = np.arange(len(keys))
    w = 0.8 / max(len(rows), 1)
    fig, ax = plt.subplots(figsize=(max(6, 2 + 1.6 * len(keys)), 4))
    for i, r in enumerate(rows):
        vals = [r[k] for k in keys]
        bars = ax.bar(x + (i - (len(rows) - 1) / 2) * w, vals, w, label=legend_label(r))
        lo, hi = r["ci95"]
        b = bars[0]
        ax.errorbar(
            b.get_x() + b.get_width() / 2,
            r["success_rate"],
            yerr=[[r["success_rate"] - lo], [hi - r["success_rate"]]],
            color="k",
            capsize=3,
        )
        for bar, v in zip(bars, vals):  # the value on every bar
            ax.text(
                bar.get_x() + bar.get_width() / 2,
                0.02,
                f"{v:.2f}",
                ha="center",
                va="bottom",
                rotation=90,
                fontsize=6,
                color="white",
            )
    ax.set_xticks(x, ["success", *outcomes])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel(f"rate over {rows[0]['episodes']} paired seeds")
    title = "behaviour on paired seeds"
    if any(r["privileged_reward"] for r in rows):
        title += " (PRIVILEGED rewards marked)"
    ax.set_title(title)
    # below the axes: inside, the legend covered groups of bars
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=1, frameon=False)
    fig.tight_layout()
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out


def check_args(args) -> Path:
    """``rmtl compare``'s shared checks (RUNs or ``--sweep``); returns the output folder."""
    if args.episodes < 1:
        raise RmtlError("--episodes must be >= 1")
    if args.n_envs < 1:
        raise RmtlError(f"--n-envs must be at least 1, got {args.n_envs}")
    if not 0.0 <= args.difficulty <= 1.0:
        raise RmtlError(f"--difficulty must be in [0, 1], got {args.difficulty}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise RmtlError(f"--out {out}: exists and is not a folder")
    return out
