"""Stage 2 over training seeds: does the learned manager's *choice* add anything beyond Stage 2's
extra training of the worker?

``rmtl compare --sweep SWEEP_DIR`` takes every finished Stage-2 trial of a sweep (a trial with a
``worker``) and evaluates, on the same paired seeds:

* the learned manager (the trial's run);
* the same fine-tuned worker under the task's rule (``RUN@rule``);
* the Stage-1 worker it started from under the rule (the checkpoint its ``stage2.worker`` names;
  evaluated once however many trials share it).

Per group (the trial's name less its seed) over seeds: each policy's success (mean and a 95% t
interval across training seeds), the manager's choice (manager - the same worker under the rule)
and fine-tuning (the same worker - the Stage-1 worker) as per-seed paired differences with their
t interval, and from the trial's own training log over its last 50k env steps the hazard (later
micro-tasks chosen where the rule says the first; epsilon alone gives epsilon * (K - 1) / K) and
how far fine-tuning moved the worker (mean KL to the Stage-1 worker on the rule's micro-task and
off it). The evaluations are resumable: each policy's file is kept and reused when its episodes,
seed and difficulty match.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import yaml

from rmtl.errors import RmtlError
from rmtl.run.logs import read_jsonl, say
from rmtl.sweep.report import _fmt, by_group, seed_interval
from rmtl.sweep.spec import SPEC_NAME, Trial
from rmtl.sweep.state import trial_status

WINDOW = 50_000  # the training log's last env steps the hazard and drift are averaged over
ROLES = ("manager", "same worker @rule", "Stage-1 worker @rule")


def _say(msg: str) -> None:
    say(f"rmtl compare: {msg}")


def stage2_trials(sweep_dir: Path) -> list[Trial]:
    sweep_dir = Path(sweep_dir)
    if not (sweep_dir / SPEC_NAME).is_file():
        raise RmtlError(f"--sweep {sweep_dir}: not a sweep directory (no {SPEC_NAME})")
    trials = [Trial.model_validate(t) for t in json.loads((sweep_dir / "trials.json").read_text())]
    stage2 = [t for t in trials if t.worker is not None]
    if not stage2:
        raise RmtlError(f"--sweep {sweep_dir}: no Stage-2 trials (none has a worker)")
    return stage2


def _config(run: Path) -> dict:
    """A Stage-2 run's config as written, checked to name its Stage-1 worker."""
    cfg = yaml.safe_load((run / "config.yaml").read_text()) or {}
    if not (cfg.get("stage2") or {}).get("worker"):
        raise RmtlError(f"{run}: not a Stage-2 run (its config names no stage2.worker)")
    return cfg


def training_stats(run: Path, window: int = WINDOW) -> dict:
    """Means over the metrics rows of the last ``window`` env steps: the hazard and the drift."""
    rows = read_jsonl(run / "metrics.jsonl")
    out = {
        k: None
        for k in (
            "manager_later_when_far",
            "worker_kl_to_stage1_on_rule",
            "worker_kl_to_stage1_off_rule",
        )
    }
    if not rows:
        return out
    last = rows[-1]["env_steps"]
    recent = [r for r in rows if r["env_steps"] > last - window]
    for k in out:
        v = [r[k] for r in recent if r.get(k) is not None]
        out[k] = float(np.mean(v)) if v else None
    return out


def _matches(path: Path, episodes: int, seed: int, difficulty: float) -> list[dict] | None:
    try:
        rows = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    ok = all(
        r.get("episodes") == episodes
        and r.get("seed") == seed
        and r.get("difficulty") == difficulty
        for r in rows
    )
    return rows if ok and rows else None


def _write(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(rows, indent=1))
    tmp.replace(path)


def evaluate_sweep(
    sweep_dir: Path,
    out: Path,
    episodes: int,
    seed: int,
    difficulty: float,
    n_envs: int,
    compare=None,
) -> list[dict]:
    """Evaluate every finished Stage-2 trial's three policies (reusing matching files in ``out``);
    one record per trial: its group, seed, rows by role and training statistics."""
    if compare is None:
        from rmtl.eval.compare import compare
    sweep_dir, out = Path(sweep_dir), Path(out)
    records = []
    for t in stage2_trials(sweep_dir):
        run = t.run_dir(sweep_dir)
        status = trial_status(sweep_dir, t)
        if status != "done":
            _say(f"{t.name}: {status}, left out")
            continue
        cfg = _config(run)
        worker = Path(cfg["stage2"]["worker"])  # the checkpoint it started from
        if not worker.exists():
            raise RmtlError(f"{t.name}: its Stage-1 worker {worker} no longer exists")
        key = f"{worker.parent.parent.name}@{worker.name}"
        files = {
            "trial": out / "trials" / f"{t.name}.json",
            "worker": out / "workers" / f"{key}.json",
        }
        targets = {"trial": [str(run), f"{run}@rule"], "worker": [str(worker) + "@rule"]}
        got = {}
        for part in ("trial", "worker"):
            rows = _matches(files[part], episodes, seed, difficulty)
            if rows is None:
                _say(f"{t.name}: evaluating {', '.join(targets[part])} on {episodes} paired seeds")
                rows = compare(
                    targets[part], episodes, seed, difficulty, n_envs, warn=_say, keep_episodes=True
                )
                _write(files[part], rows)
            got[part] = rows
        sel = cfg.get("selector") or {}
        n_phases = len(got["trial"][0]["phase_names"])
        records.append(
            {
                "name": t.name,
                "group": t.group,
                "seed": t.seed,
                "worker": str(worker),
                "privileged": bool(cfg.get("privileged", False)),
                "epsilon_later": float(sel.get("epsilon", 0.0)) * (n_phases - 1) / n_phases,
                "rows": dict(zip(ROLES, [*got["trial"], *got["worker"]])),
                **training_stats(run),
            }
        )
    if not records:
        raise RmtlError(f"--sweep {sweep_dir}: no Stage-2 trial has finished yet")
    return records


def _mean_of(rs: list[dict], key: str) -> float | None:
    v = [r[key] for r in rs if r.get(key) is not None]
    return float(np.mean(v)) if v else None


def summarise(records: list[dict]) -> list[dict]:
    """Per group over seeds: each role's success, the choice and fine-tuning differences."""
    table = []
    for g, rs in by_group(records).items():
        rs = sorted(rs, key=lambda r: r["seed"])
        rate = {role: [r["rows"][role]["success_rate"] for r in rs] for role in ROLES}
        choice = [m - w for m, w in zip(rate["manager"], rate["same worker @rule"])]
        tune = [w - s for w, s in zip(rate["same worker @rule"], rate["Stage-1 worker @rule"])]

        table.append(
            {
                "group": g,
                "privileged": any(r["privileged"] for r in rs),
                "seeds": [r["seed"] for r in rs],
                "episodes": rs[0]["rows"]["manager"]["episodes"],
                "success": {role: seed_interval(v) for role, v in rate.items()},
                "per_seed": rate,
                "choice": seed_interval(choice, (-1.0, 1.0)),
                "choice_per_seed": choice,
                "finetune": seed_interval(tune, (-1.0, 1.0)),
                "finetune_per_seed": tune,
                "agreement": float(np.mean([r["rows"]["manager"]["agreement"] for r in rs])),
                "later_when_far": _mean_of(rs, "manager_later_when_far"),
                "epsilon_later": rs[0]["epsilon_later"],
                "kl_on_rule": _mean_of(rs, "worker_kl_to_stage1_on_rule"),
                "kl_off_rule": _mean_of(rs, "worker_kl_to_stage1_off_rule"),
            }
        )
    return table


def _ci(t: tuple[float, float, float], pct: bool = False) -> str:
    m, lo, hi = t
    if pct:
        m, lo, hi = (100 * x for x in (m, lo, hi))
        spec = "+.1f"
    else:
        spec = ".3f"
    if math.isnan(lo):
        return _fmt(m, spec)
    return f"{_fmt(m, spec)} [{_fmt(lo, spec)}, {_fmt(hi, spec)}]"


def markdown(table: list[dict]) -> str:
    lines = [
        "| group | seeds | manager | same worker under the rule | Stage-1 worker under the rule "
        "| choice: manager − same worker (points) | fine-tuning: same − Stage-1 (points) "
        "| later micro-task when far, last 50k (epsilon alone) | worker KL to Stage-1 on / off "
        "the rule's micro-task | greedy agreement |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        name = r["group"] + (" (PRIVILEGED)" if r["privileged"] else "")
        s = r["success"]
        lwf = "—" if r["later_when_far"] is None else f"{100 * r['later_when_far']:.1f}%"
        kl = f"{_fmt(r['kl_on_rule'], '.4f')} / {_fmt(r['kl_off_rule'], '.4f')}"
        lines.append(
            f"| {name} | {len(r['seeds'])} | {_ci(s['manager'])} | {_ci(s['same worker @rule'])} "
            f"| {_ci(s['Stage-1 worker @rule'])} | {_ci(r['choice'], True)} "
            f"| {_ci(r['finetune'], True)} | {lwf} ({100 * r['epsilon_later']:.1f}%) | {kl} "
            f"| {r['agreement']:.3f} |"
        )
    lines.append("")
    lines.append(
        f"Success on {table[0]['episodes']} paired seeds per policy and training seed; mean over "
        "training seeds with a 95% t interval across them (none for one seed). Differences are "
        "paired per training seed (the same seeds, the same Stage-1 worker)."
    )
    lines.append("")
    lines.append("| group | per training seed: manager / same worker / Stage-1 worker |")
    lines.append("|---|---|")
    for r in table:
        per = r["per_seed"]
        cells = ", ".join(
            f"seed {sd}: {a:.3f} / {b:.3f} / {c:.3f}"
            for sd, a, b, c in zip(r["seeds"], *(per[role] for role in ROLES))
        )
        lines.append(f"| {r['group']} | {cells} |")
    text = "\n".join(lines) + "\n"
    if any(r["privileged"] for r in table):
        text += (
            "\nPRIVILEGED groups read simulator state (oracle reward or surrogate VLM): they "
            "measure the machinery, not a VLM method.\n"
        )
    return text


def compare_sweep(
    sweep_dir: Path, out: Path, episodes: int, seed: int, difficulty: float, n_envs: int
) -> str:
    records = evaluate_sweep(sweep_dir, out, episodes, seed, difficulty, n_envs)
    table = summarise(records)
    md = markdown(table)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "stage2_seeds.md").write_text(f"# Stage 2 over seeds: {Path(sweep_dir).name}\n\n{md}")
    slim = [{k: v for k, v in r.items() if k != "rows"} for r in records]
    (out / "stage2_seeds.json").write_text(json.dumps({"groups": table, "trials": slim}, indent=1))
    return md
