"""The sweep's results: one table per group (preset + overrides) over its seeds, and the
success-vs-env-steps figure.

Two intervals for final success, because they answer different questions:

* **across seeds** -- a t interval on the per-seed success rates (mean +- t(0.975, n-1) s / sqrt(n)):
  how much the *training outcome* varies from seed to seed. With 2 seeds t = 12.71, so it is wide;
  that is what two seeds can say.
* **across episodes** -- the Wilson interval of all evaluation episodes of all seeds pooled: how
  precisely those particular policies were measured. It ignores seed-to-seed variation.

Groups whose reward reads simulator state are marked PRIVILEGED in the table and the figure.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import yaml

from rmtl.errors import RmtlError
from rmtl.eval.evaluate import wilson_interval
from rmtl.run.logs import (
    PARKED_SHARE,
    PARKED_STEPS,
    PARKED_SUCCESS,
    parked_stretch,
    read_jsonl,
)
from rmtl.sweep.spec import Trial
from rmtl.sweep.state import read_state, trial_status

# t(0.975, df) for df = 1..30 (two-sided 95%); beyond, the anchor at or below df (t falls with
# df, so the interval is never narrower than the exact one).
_T975 = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
]  # fmt: skip


def t975(df: int) -> float:
    """The 0.975 quantile of Student's t with ``df`` degrees of freedom."""
    if df < 1:
        raise ValueError("t quantile needs df >= 1")
    if df <= 30:
        return _T975[df - 1]
    t = _T975[-1]
    for d, td in ((40, 2.021), (60, 2.000), (120, 1.980)):
        if df < d:
            return t
        t = td
    return t


def seed_interval(
    values: list[float], bounds: tuple[float, float] = (0.0, 1.0)
) -> tuple[float, float, float]:
    """Mean and 95% t interval of per-seed values, clipped to ``bounds`` (rates: [0, 1]; a
    difference of rates: [-1, 1]); NaN bounds for one seed."""
    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        return (math.nan, math.nan, math.nan)
    m = float(x.mean())
    if len(x) < 2:
        return (m, math.nan, math.nan)
    half = t975(len(x) - 1) * float(x.std(ddof=1)) / math.sqrt(len(x))
    return (m, max(bounds[0], m - half), min(bounds[1], m + half))


def pooled_interval(successes: list[int], episodes: list[int]) -> tuple[float, float, float]:
    """Pooled success rate and its 95% Wilson interval over all episodes of all seeds."""
    k, n = int(sum(successes)), int(sum(episodes))
    if n == 0:
        return (math.nan, math.nan, math.nan)
    lo, hi = wilson_interval(k, n)
    return (k / n, lo, hi)


def _preset_privileged(t: Trial) -> bool:
    from rmtl.config.load import load_config

    try:
        return bool(load_config(t.preset, t.overrides).privileged)
    except RmtlError:  # a preset changed or gone since the sweep began: unknown, not fatal
        return False


def collect(sweep_dir: Path) -> list[dict]:
    """One record per trial: status, final eval, curve, steps to the last stage, wall time, and
    the parked stretch its metrics end in (:func:`~rmtl.run.logs.parked_stretch`, or None)."""
    sweep_dir = Path(sweep_dir)
    trials = [Trial.model_validate(t) for t in json.loads((sweep_dir / "trials.json").read_text())]
    out = []
    for t in trials:
        run = t.run_dir(sweep_dir)
        rec: dict = {"name": t.name, "group": t.group, "seed": t.seed, "preset": t.preset}
        rec["status"] = trial_status(sweep_dir, t)
        started = (run / "config.yaml").is_file()
        if started:
            cfg = yaml.safe_load((run / "config.yaml").read_text()) or {}
        else:  # not started yet: what its preset says (a Stage-2 trial's reward is its worker's)
            cfg = {"privileged": _preset_privileged(t)}
        rec["privileged"] = bool(cfg.get("privileged", False))
        n_stages = len((cfg.get("curriculum") or {}).get("stages") or [None])
        cur = read_jsonl(run / "curriculum.jsonl")
        reached = [c["env_steps"] for c in cur if c.get("stage") == n_stages - 1]
        metrics = read_jsonl(run / "metrics.jsonl")
        # a run that starts in the last stage (Stage 2 over a finished worker) never advances to it
        starts_last = bool(metrics) and metrics[0].get("curriculum_stage") == n_stages - 1
        rec["steps_to_last_stage"] = (
            None
            if not started
            else 0
            if n_stages == 1 or (starts_last and not reached)
            else (reached[0] if reached else None)
        )
        rec["curve"] = [(r["env_steps"], r["success_rate"]) for r in read_jsonl(run / "eval.jsonl")]
        final = run / "final_eval.json"
        if final.is_file():
            e = json.loads(final.read_text())
            rec["success_rate"] = float(e["success_rate"])
            rec["episodes"] = int(e["episodes"])
            rec["successes"] = int(round(e["success_rate"] * e["episodes"]))
        rec["env_steps"] = int(metrics[-1]["env_steps"]) if metrics else 0
        rec["parked"] = parked_stretch(metrics)
        attempts = read_state(sweep_dir, t.name).get("attempts", [])
        rec["wall_s"] = round(sum(a.get("train_s", 0) + a.get("eval_s", 0) for a in attempts), 1)
        rec["attempts"] = len(attempts)
        out.append(rec)
    return out


def by_group(records: list[dict]) -> dict[str, list[dict]]:
    """Records by their ``group`` (a sweep entry over its seeds), in first-seen order."""
    groups: dict[str, list[dict]] = {}
    for r in records:
        groups.setdefault(r["group"], []).append(r)
    return groups


def summarise(records: list[dict]) -> list[dict]:
    """Per group: final success over seeds (two intervals), steps to the last stage, wall."""
    table = []
    for g, rs in by_group(records).items():
        done = [r for r in rs if "success_rate" in r]
        m, lo, hi = seed_interval([r["success_rate"] for r in done])
        pm, plo, phi = pooled_interval(
            [r["successes"] for r in done], [r["episodes"] for r in done]
        )
        steps = [r["steps_to_last_stage"] for r in rs if r["steps_to_last_stage"] is not None]
        table.append(
            {
                "group": g,
                "privileged": any(r["privileged"] for r in rs),
                "seeds": len(rs),
                "seeds_done": len(done),
                "per_seed": [round(r["success_rate"], 4) for r in done],
                "success_mean": m,
                "success_ci_seeds": [lo, hi],
                "success_pooled": pm,
                "success_ci_episodes": [plo, phi],
                "episodes": sum(r["episodes"] for r in done),
                "steps_to_last_stage": float(np.mean(steps)) if steps else None,
                "reached_last_stage": f"{len(steps)}/{len(rs)}",
                # trials whose run ends parked in one micro-task, and where
                "parked": [r["parked"]["micro_task"] for r in rs if r.get("parked")],
                # per *finished* trial: an unfinished one's partial wall would pull it down
                "wall_s_mean": float(np.mean([r["wall_s"] for r in done])) if done else None,
                "wall_s_total": float(sum(r["wall_s"] for r in rs)),
            }
        )
    return table


def _fmt(x, spec=".3f") -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def markdown(table: list[dict], sweep_wall_s: float | None) -> str:
    lines = [
        "| group | seeds | success (mean over seeds) | 95% CI across seeds | 95% CI across "
        "episodes (pooled) | per seed | steps to last stage (mean; reached) | ends parked | "
        "wall per finished trial |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        name = r["group"] + (" (PRIVILEGED)" if r["privileged"] else "")
        lo, hi = r["success_ci_seeds"]
        plo, phi = r["success_ci_episodes"]
        steps = r["steps_to_last_stage"]
        wall = "—" if r["wall_s_mean"] is None else f"{r['wall_s_mean']:.0f} s"
        tasks = r.get("parked") or []
        where = f" ({', '.join(dict.fromkeys(tasks))})" if tasks else ""  # each micro-task once
        parked = f"{len(tasks)}/{r['seeds']}{where}"
        lines.append(
            f"| {name} | {r['seeds_done']}/{r['seeds']} | {_fmt(r['success_mean'])} | "
            f"[{_fmt(lo)}, {_fmt(hi)}] | {_fmt(r['success_pooled'])} [{_fmt(plo)}, {_fmt(phi)}] "
            f"({r['episodes']} ep.) | {', '.join(f'{v:.3f}' for v in r['per_seed']) or '—'} | "
            f"{_fmt(steps, ',.0f')} ({r['reached_last_stage']}) | {parked} | {wall} |"
        )
    text = "\n".join(lines) + "\n"
    text += (
        f"\nEnds parked: the trials whose last {PARKED_STEPS:,} env steps spent at least "
        f"{PARKED_SHARE:.0%} of the steps in one micro-task (named) with a rolling success of "
        f"at most {PARKED_SUCCESS:.2f} -- a reward that pays that micro-task without progress.\n"
    )
    if any(r["privileged"] for r in table):
        text += (
            "\nPRIVILEGED groups read simulator state (oracle reward or surrogate VLM): they "
            "measure the machinery, not a VLM method.\n"
        )
    if sweep_wall_s is not None:
        total = sum(r["wall_s_total"] for r in table)
        text += (
            f"\nSweep wall time {sweep_wall_s:.0f} s (all sessions); the trials' own wall times "
            f"add up to {total:.0f} s.\n"
        )
    return text


def plot(records: list[dict], table: list[dict], out: Path, title: str) -> Path:
    """Success vs env steps per group (``rmtl figures`` draws the same figure)."""
    from rmtl.eval.figures import plot_success_curves

    return plot_success_curves(records, out, title)


def write_report(sweep_dir: Path) -> dict:
    """Write report.json, report.md and success_vs_steps.png into the sweep directory."""
    sweep_dir = Path(sweep_dir)
    records = collect(sweep_dir)
    table = summarise(records)
    sessions = read_jsonl(sweep_dir / "sessions.jsonl")
    wall = sum(s.get("wall_s", 0.0) for s in sessions) if sessions else None
    md = markdown(table, wall)
    title = f"sweep {sweep_dir.name}"
    (sweep_dir / "report.md").write_text(f"# {title}\n\n{md}")
    (sweep_dir / "report.json").write_text(
        json.dumps({"groups": table, "trials": records, "sweep_wall_s": wall}, indent=1)
    )
    png = plot(records, table, sweep_dir / "success_vs_steps.png", title)
    return {
        "md": sweep_dir / "report.md",
        "json": sweep_dir / "report.json",
        "png": png,
        "markdown_text": md,
    }
