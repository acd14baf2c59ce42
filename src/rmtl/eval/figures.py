"""``rmtl figures RUN_OR_SWEEP... --out DIR``: every data figure of the paper, each with its data.

From logs (run directories, found anywhere under the given paths):

* ``success_vs_steps`` -- evaluation success (d = 1) against env steps, one line per group of
  runs (mean over its seeds) with a band (min to max over seeds); groups are a sweep's trial
  groups (``NAME-seedK`` run directories) or else the runs' presets. The paper's subtask vs
  one-task figure is the RMTL group beside the single-prompt group.
* ``rc_progression`` -- the reverse curriculum: env steps spent at each level (bars, per run)
  and the rolling per-level success the curriculum gates on, against env steps; runs without a
  reverse curriculum (the no-curriculum ablation, Stage 2 at the last level's starts) are left out.

From other outputs found under the paths:

* ``behaviour`` -- the four-way behaviour bars of an ``rmtl compare`` folder (``compare.json``).
* ``alpha_timeseries``, ``alpha_state_sweep`` -- the alpha figures of an ``rmtl reward-report``
  folder (``report.json`` + its figures' data).

From a trained policy (the first run with a VLM reward and micro-task prompts, or ``--story``):

* ``per_view_snapshot`` -- one frame of an evaluation rollout, every view with its score under
  the active micro-task's prompt, and their mean (the step's raw reward).
* ``multiview_story`` -- two evaluation rollouts of the policy on paired seeds (one success, one
  failure where the first ``--story-episodes`` have one): the mean over views vs ``wide_view``
  alone, the rescaled VLM reward vs the dense reference, and the raw score.

Every figure is written as ``NAME.png`` and its data (``NAME.csv`` or ``NAME.json``); titles mark
PRIVILEGED rewards; legends sit outside the axes. ``figures.md`` lists what was made from what.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
from pathlib import Path

import numpy as np

from rmtl.errors import RmtlError
from rmtl.eval.plots import legend_outside
from rmtl.run.logs import read_jsonl, say

_SEEDED = re.compile(r"^(?P<group>.+)-seed(?P<seed>\d+)$")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# -- what is under the paths ----------------------------------------------------------------------
def discover(paths: list[Path], depth: int = 4) -> dict[str, list[Path]]:
    """Run directories, ``rmtl compare`` folders and reward-report folders under ``paths``."""
    found: dict[str, list[Path]] = {"runs": [], "compares": [], "reports": []}

    def visit(p: Path, d: int) -> None:
        metrics = (p / "metrics.jsonl").is_file() or (p / "metrics.jsonl.gz").is_file()
        if (p / "config.yaml").is_file() and metrics:
            found["runs"].append(p)
            return
        if (p / "compare.json").is_file():
            found["compares"].append(p)
        if (p / "report.json").is_file() and (p / "alpha_timeseries.png").is_file():
            found["reports"].append(p)
        if d > 0:
            for q in sorted(x for x in p.iterdir() if x.is_dir() and x.name != "checkpoints"):
                visit(q, d - 1)

    for p in paths:
        p = Path(p)
        if not p.is_dir():
            raise RmtlError(f"{p}: no such folder (give run directories, sweeps or outputs)")
        visit(p, depth)
    return found


def run_record(run_dir: Path) -> dict:
    """What the log figures need of one run directory."""
    import yaml

    run_dir = Path(run_dir)
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text()) or {}
    m = _SEEDED.match(run_dir.name)
    seed = int(m["seed"]) if m else int((cfg.get("run") or {}).get("seed", 0))
    group = m["group"] if m else str(cfg.get("preset", run_dir.name))
    stages = (cfg.get("curriculum") or {}).get("stages") or []
    ev = read_jsonl(run_dir / "eval.jsonl")
    offset = worker_steps(cfg)
    return {
        "run": run_dir.name,
        "path": str(run_dir),
        "group": group,
        "seed": seed,
        "preset": cfg.get("preset"),
        "privileged": bool(cfg.get("privileged", False)),
        "n_stages": max(len(stages), 1),
        # no reverse curriculum: an ablation without it, or Stage 2 (at the last stage's starts)
        "has_curriculum": bool((cfg.get("curriculum") or {}).get("enabled", True)) and not offset,
        "eval": ev,
        # a Stage-2 run goes on from its worker's checkpoint: plotted after the worker's steps
        "step_offset": offset,
        "curve": [(r["env_steps"] + offset, r["success_rate"]) for r in ev],
        "curriculum": read_jsonl(run_dir / "curriculum.jsonl"),
        "metrics": read_jsonl(run_dir / "metrics.jsonl"),
        "scorer_mode": (cfg.get("scorer") or {}).get("mode", "micro_task"),
        "reward_mode": (cfg.get("reward") or {}).get("mode", "vlm"),
    }


def worker_steps(cfg: dict) -> int:
    """A Stage-2 run's worker checkpoint's env steps (0 for a Stage-1 run): from the checkpoint's
    ``state.json`` where it is still there, else from its folder name (``step_000280000``)."""
    from rmtl.run import checkpoint as ck

    worker = (cfg.get("stage2") or {}).get("worker")
    if not worker or (cfg.get("selector") or {}).get("kind") != "manager":
        return 0
    if (Path(worker) / "state.json").is_file():
        try:
            return int(ck.read_state(Path(worker))["env_steps"])
        except (ValueError, KeyError, TypeError):
            pass
    return ck.step_of(Path(worker)) or 0


# -- success vs env steps --------------------------------------------------------------------------
def plot_success_curves(records: list[dict], out: Path, title: str) -> Path:
    """Mean over each group's seeds, band min to max (``rmtl sweep --report`` draws the same)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    groups = list(dict.fromkeys(r["group"] for r in records))
    for g in groups:
        rs = [r for r in records if r["group"] == g and r["curve"]]
        if not rs:
            continue
        grid, ys = _aligned([r["curve"] for r in rs])
        label = g + (" (PRIVILEGED)" if any(r["privileged"] for r in rs) else "")
        label += f", {len(rs)} seed{'s' if len(rs) > 1 else ''}"
        # markers on every evaluation: a group with one evaluation is a point, not nothing
        (line,) = ax.plot(grid, ys.mean(0), marker="o", ms=3, label=label)
        if len(rs) > 1:
            ax.fill_between(grid, ys.min(0), ys.max(0), color=line.get_color(), alpha=0.2)
        offsets = sorted({r.get("step_offset", 0) for r in rs if r.get("step_offset")})
        for k, x0 in enumerate(offsets):  # a Stage-2 group branches off its worker here
            ax.axvline(x0, color=line.get_color(), lw=0.8, ls="--")
            ax.annotate(
                f"{g} starts\n(worker at {x0:,})" if k == 0 else "",
                (x0, 0.02),
                xytext=(4, 0),
                textcoords="offset points",
                color=line.get_color(),
                fontsize=7,
                va="bottom",
            )
    ax.set_xlabel("env steps")
    ax.set_ylabel("eval success (d = 1)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title(title + "\n(line: mean over seeds; band: min to max over seeds)", fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        legend_outside(ax, fontsize=8)
    else:
        ax.text(0.5, 0.5, "no evaluations logged", ha="center", transform=ax.transAxes)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out


def _aligned(curves: list[list[tuple[int, float]]]) -> tuple[np.ndarray, np.ndarray]:
    """Curves on one grid: every evaluated step up to the shortest curve's end, interpolated."""
    end = min(c[-1][0] for c in curves)
    grid = np.array(sorted({s for c in curves for s, _ in c if s <= end}), dtype=float)
    ys = np.array([np.interp(grid, [s for s, _ in c], [v for _, v in c]) for c in curves])
    return grid, ys


def success_figure(records: list[dict], out: Path, title: str) -> list[str]:
    rows = []
    for r in records:
        for e in r["eval"]:
            lo, hi = e.get("ci95", (None, None))
            rows.append(
                {
                    "group": r["group"],
                    "run": r["run"],
                    "seed": r["seed"],
                    "privileged": r["privileged"],
                    "env_steps": e["env_steps"],
                    # the x of the figure: a Stage-2 run's steps after its worker's
                    "total_env_steps": e["env_steps"] + r["step_offset"],
                    "success_rate": e["success_rate"],
                    "episodes": e.get("episodes"),
                    "ci_lo": lo,
                    "ci_hi": hi,
                }
            )
    _write_csv(out / "success_vs_steps.csv", rows)
    plot_success_curves(records, out / "success_vs_steps.png", title)
    return ["success_vs_steps.png", "success_vs_steps.csv"]


# -- reverse curriculum ----------------------------------------------------------------------------
def level_spans(rec: dict) -> list[dict]:
    """Per curriculum level: the env step it was entered at and the env steps spent in it."""
    end = rec["metrics"][-1]["env_steps"] if rec["metrics"] else 0
    entered = {0: 0}
    for c in rec["curriculum"]:
        entered.setdefault(int(c["stage"]), int(c["env_steps"]))
    levels = sorted(entered)
    out = []
    for i, lv in enumerate(levels):
        stop = entered[levels[i + 1]] if i + 1 < len(levels) else end
        out.append(
            {"level": lv + 1, "entered_at": entered[lv], "env_steps": max(stop - entered[lv], 0)}
        )
    return out


def _run_label(r: dict) -> str:
    return r.get("label", r["run"]) + (" (PRIVILEGED)" if r["privileged"] else "")


def label_runs(records: list[dict]) -> list[dict]:
    """``label``: the run's folder name, with its parent's where two runs share a name."""
    import os

    for r in records:
        r["label"] = r["run"]
        same = [Path(q["path"]).resolve() for q in records if q["run"] == r["run"]]
        if len(same) > 1:
            rel = Path(r["path"]).resolve().relative_to(os.path.commonpath(same))
            parts = [x for x in rel.parts if x != "trials"]
            r["label"] = "/".join(parts) if parts else r["run"]
    return records


def _clusters(entries: list[dict], span: float, frac: float = 0.06) -> list[tuple[int, int, int]]:
    """(x, first level, last level) of runs of level entries closer than ``frac`` of the x span."""
    out: list[list[int]] = []
    for sp in entries:
        x, lv = int(sp["entered_at"]), int(sp["level"])
        if out and x - out[-1][0] < frac * span:
            out[-1][2] = lv
        else:
            out.append([x, lv, lv])
    return [tuple(c) for c in out]


def rc_figure(records: list[dict], out: Path, title: str) -> list[str]:
    plt = _plt()
    spans, series = [], []
    for r in records:
        for s in level_spans(r):
            spans.append({"group": r["group"], "run": r["run"], "seed": r["seed"], **s})
        for m in r["metrics"]:
            series.append(
                {
                    "group": r["group"],
                    "run": r["run"],
                    "seed": r["seed"],
                    "env_steps": m["env_steps"],
                    "level": m["curriculum_stage"] + 1,
                    "rolling_level_success": m.get("curriculum_rolling_success"),
                }
            )
    _write_csv(out / "rc_levels.csv", spans)
    _write_csv(out / "rc_progression.csv", series)
    n_levels = max((r["n_stages"] for r in records), default=1)
    fig, axes = plt.subplots(2, 1, figsize=(8, 7))
    fig.subplots_adjust(hspace=0.45)
    ax = axes[0]
    w = 0.8 / max(len(records), 1)
    for i, r in enumerate(records):
        sp = {s["level"]: s["env_steps"] for s in level_spans(r)}
        x = np.arange(1, n_levels + 1) + (i - (len(records) - 1) / 2) * w
        ax.bar(x, [sp.get(lv, 0) for lv in range(1, n_levels + 1)], w, label=_run_label(r))
    ax.set_xticks(range(1, n_levels + 1))
    ax.set_xlabel("curriculum level (1: starts nearest the goal)")
    ax.set_ylabel("env steps at the level")
    legend_outside(ax, fontsize=7)
    ax = axes[1]
    span = max((r["metrics"][-1]["env_steps"] for r in records if r["metrics"]), default=1)
    for i, r in enumerate(records):  # the run's colour as above; a mark where it enters a level
        xs = np.array([m["env_steps"] for m in r["metrics"]], dtype=float)
        ys = np.array(
            [
                np.nan
                if m.get("curriculum_rolling_success") is None
                else m["curriculum_rolling_success"]
                for m in r["metrics"]
            ]
        )
        colour = f"C{i % 10}"
        ax.plot(xs, ys, color=colour, lw=1, label=_run_label(r))
        entries = level_spans(r)[1:]
        for sp in entries:
            ax.axvline(sp["entered_at"], color=colour, lw=0.6, ls=":")
        # one label per cluster of entries (levels passed in quick succession), one row per run
        for x0, first, last in _clusters(entries, span):
            ax.annotate(
                f"L{first}" if first == last else f"L{first}–{last}",
                (x0, 1.02),
                xytext=(0, 2 + 9 * i),
                textcoords="offset points",
                color=colour,
                fontsize=7,
                ha="left",
                va="bottom",
                annotation_clip=False,
            )
    legend_outside(ax, fontsize=7)
    ax.set_xlabel("env steps (Lk, dotted: the run enters curriculum level k)")
    ax.set_ylabel("rolling success at the current level")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    fig.savefig(out / "rc_progression.png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return ["rc_progression.png", "rc_progression.csv", "rc_levels.csv"]


# -- compare and reward-report outputs ------------------------------------------------------------
def behaviour_figure(compare_dir: Path, out: Path) -> list[str]:
    from rmtl.eval.compare import plot

    rows = json.loads((Path(compare_dir) / "compare.json").read_text())
    (out / "behaviour.json").write_text(json.dumps(rows, indent=1))
    plot(rows, out / "behaviour.png")
    return ["behaviour.png", "behaviour.json"]


def alpha_figures(report_dir: Path, out: Path) -> list[str]:
    files = []
    for name in ("alpha_timeseries", "alpha_state_sweep"):
        for ext in (".png", ".json"):
            src = Path(report_dir) / f"{name}{ext}"
            if src.is_file():
                shutil.copyfile(src, out / src.name)
                files.append(src.name)
    return files


# -- a trained policy's rollouts --------------------------------------------------------------------
def policy_rollouts(run_dir: Path, episodes: int, seed: int, difficulty: float = 1.0) -> dict:
    """Paired-seed evaluation rollouts of a run's policy (its own selector) through the training
    reward path, every view rendered and scored: per-step series and the frames of each step."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    from rmtl.envs.make import make_env
    from rmtl.eval.evaluate import PairedSeedVecEnv, frozen_normalizer, pick_selector
    from rmtl.rewards.terms import StepBatch, gather_facts
    from rmtl.rewards.vec_reward import VecRewardWrapper
    from rmtl.run.build import (
        env_kwargs,
        make_embedder,
        make_reward_model,
        make_term,
        render_resolution,
    )
    from rmtl.run.checkpoint import load_checkpoint_for_eval, load_obs_rms

    cfg, model, obs_rms, ckpt = load_checkpoint_for_eval(run_dir)
    clip_obs = load_obs_rms(ckpt)[1]
    if cfg.reward.mode != "vlm":
        raise RmtlError(
            f"{run_dir}: the multi-view figures need a VLM-reward run (reward.mode {cfg.reward.mode})"
        )
    embedder = make_embedder(cfg)
    term = make_term(cfg, make_reward_model(cfg, embedder))
    res = render_resolution(cfg, embedder)
    kwargs = env_kwargs(cfg, res, True, (difficulty, difficulty))

    task = cfg.task_spec

    class KeepFrames(VecEnvWrapper):
        """Below the reward wrapper: the frames it is about to score and the raw resulting
        state (above it, VecNormalize normalises even the terminal observation)."""

        frames = state = None

        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, r, d, infos = self.venv.step_wait()
            self.frames = np.array(infos[0]["rmtl/frames"], copy=True)
            self.state = task.state_of(
                infos[0]["terminal_observation"] if d[0] else {k: v[0] for k, v in obs.items()}
            )
            return obs, r, d, infos

    # one stack for all rollouts: episode i resets with seed + i (the paired seeds of rmtl eval)
    base = PairedSeedVecEnv([lambda: make_env(**kwargs)], seed, episodes, difficulty)
    keep = KeepFrames(base)
    selector = pick_selector(cfg, ckpt, "run")
    wrapper = VecRewardWrapper(keep, term, selector, cfg.shaping, cfg.reward.success_bonus)
    venv = frozen_normalizer(wrapper, obs_rms, clip_obs)
    eps = []
    try:
        obs = venv.reset()
        for i in range(episodes):
            ep = {k: [] for k in ("per_view", "raw", "shaped", "phase", "dense", "success")}
            frames = []
            for _ in range(cfg.env.max_episode_steps):
                action, _ = model.predict(obs, deterministic=True)
                obs, _, dones, infos = venv.step(action)
                info = infos[0]
                one = StepBatch(
                    keep.state[None], np.zeros(1, np.int64), None,
                    gather_facts(task.facts, [info]),
                )  # fmt: skip
                ep["per_view"].append(np.asarray(info["rmtl/per_view"], dtype=float).tolist())
                ep["raw"].append(float(info["rmtl/raw_reward"]))
                sh = info.get("rmtl/shaping")
                ep["shaped"].append(None if sh is None else float(sh["shaped"]))
                ep["phase"].append(int(info["rmtl/phase"]))
                ep["dense"].append(-float(task.dense(one)[0]))
                ep["success"].append(bool(info.get("rmtl/success", False)))
                frames.append(keep.frames)
                if dones[0]:
                    break
            ep["seed"], ep["succeeded"] = seed + i, any(ep["success"])
            eps.append((ep, frames))
            if {e["succeeded"] for e, _ in eps} == {True, False}:
                break
    finally:
        venv.close()
    return {
        "cfg": cfg,
        "run": str(run_dir),
        "checkpoint": str(ckpt),
        "views": list(cfg.render.views),
        "phase_names": list(task.phase_names),
        "colours": list(task.colours),
        "dense_text": task.dense_text,
        "episodes": eps,
    }


def _title(cfg, what: str) -> str:
    tag = cfg.reward_tag
    weights = "" if cfg.vlm.is_surrogate else f", weights {cfg.vlm.pretrained}"
    return f"{cfg.preset}{tag}: {what}\n(VLM {cfg.vlm.model}{weights}, α {cfg.scorer.alpha})"


def snapshot_figure(roll: dict, out: Path) -> list[str]:
    """One step of the successful rollout (else the first): its middle step, all views."""
    plt = _plt()
    eps = roll["episodes"]
    ep, frames = next(((e, f) for e, f in eps if e["succeeded"]), eps[0])
    t = len(frames) // 2
    pv = np.asarray(ep["per_view"][t])
    views = roll["views"]
    data = {
        "run": roll["run"],
        "checkpoint": roll["checkpoint"],
        "seed": ep["seed"],
        "step": t + 1,
        "micro_task": roll["phase_names"][ep["phase"][t]],
        "views": views,
        "scores": pv.tolist(),
        "mean": float(pv.mean()),
        "raw_reward": ep["raw"][t],
    }
    (out / "per_view_snapshot.json").write_text(json.dumps(data, indent=1))
    cols = min(len(views), 3)
    rows = int(np.ceil(len(views) / cols))
    # constrained layout keeps each view's title in its own row's space (tight_layout let the
    # second row's titles run into the first row's images)
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.2 * cols, 3.6 * rows), squeeze=False, layout="constrained"
    )
    for k, ax in enumerate(axes.flat):
        ax.axis("off")
        if k < len(views):
            ax.imshow(frames[t][k])
            ax.set_title(f"{views[k]}: {pv[k]:+.4f}", fontsize=9)
    fig.suptitle(
        _title(
            roll["cfg"],
            f"per-view scores, step {t + 1} of seed {ep['seed']} "
            f"(active: {data['micro_task']}); mean {data['mean']:+.4f}",
        ),
        fontsize=9,
    )
    fig.savefig(out / "per_view_snapshot.png", dpi=110)
    plt.close(fig)
    return ["per_view_snapshot.png", "per_view_snapshot.json"]


def _rescale(x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    span = x.max() - x.min() if len(x) else 0.0
    return (x - x.min()) / span if span > 0 else np.zeros_like(x)


def story_figure(roll: dict, out: Path) -> list[str]:
    plt = _plt()
    eps = sorted(roll["episodes"], key=lambda e: not e[0]["succeeded"])[:2]
    views = roll["views"]
    wide = views.index("wide_view") if "wide_view" in views else None
    data = {"run": roll["run"], "checkpoint": roll["checkpoint"], "views": views, "episodes": []}
    fig, axes = plt.subplots(3, len(eps), figsize=(6.5 * len(eps), 8), squeeze=False, sharex="col")
    colours = roll["colours"]
    for j, (ep, _) in enumerate(eps):
        pv = np.asarray(ep["per_view"])
        mean = pv.mean(1)
        t = np.arange(1, len(mean) + 1)
        rec = {
            "seed": ep["seed"],
            "succeeded": ep["succeeded"],
            "phase": ep["phase"],
            "mean_of_views": mean.tolist(),
            "wide_view": None if wide is None else pv[:, wide].tolist(),
            "per_view": pv.tolist(),
            "raw": ep["raw"],
            "dense": ep["dense"],
            "mean_rescaled": _rescale(mean).tolist(),
            "dense_rescaled": _rescale(ep["dense"]).tolist(),
        }
        data["episodes"].append(rec)
        for ax in axes[:, j]:
            for k, p in enumerate(ep["phase"]):
                ax.axvspan(k + 0.5, k + 1.5, color=colours[p % len(colours)], lw=0)
        ax = axes[0, j]
        ax.plot(t, mean, "k", lw=2, label=f"mean of {len(views)} views")
        if wide is not None:
            ax.plot(t, pv[:, wide], "C0", lw=1.2, label="wide_view alone")
        ax.set_ylabel("VLM score")
        ax.set_title(
            f"seed {ep['seed']}: {'success' if ep['succeeded'] else 'failure'}", fontsize=9
        )
        ax = axes[1, j]
        ax.plot(t, rec["mean_rescaled"], "k", lw=2, label="VLM (mean, rescaled)")
        ax.plot(
            t, rec["dense_rescaled"], "C2--", lw=1.3, label=f"dense {roll['dense_text']} (rescaled)"
        )
        ax.set_ylabel("rescaled to [0, 1]")
        ax = axes[2, j]
        for v, name in enumerate(views):
            ax.plot(t, pv[:, v], lw=0.8, alpha=0.8, label=name)
        ax.plot(t, ep["raw"], "k", lw=1.8, label="raw reward (their mean)")
        ax.set_ylabel("raw score per view")
        ax.set_xlabel("env step (background: active micro-task)")
    for i in range(3):
        legend_outside(axes[i, -1], fontsize=7)
    handles = [
        plt.matplotlib.patches.Patch(color=colours[k], label=n)
        for k, n in enumerate(roll["phase_names"])
    ]
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    fig.suptitle(_title(roll["cfg"], "the multi-view story on two evaluation rollouts"), fontsize=9)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(out / "multiview_story.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    (out / "multiview_story.json").write_text(json.dumps(data, indent=1))
    return ["multiview_story.png", "multiview_story.json"]


# -- the command -------------------------------------------------------------------------------------
def _write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        if not rows:
            f.write("")
            return
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and v == v


def _check_rows(path: Path, required: tuple[str, ...]) -> None:
    """Every non-blank line of a JSON-lines log a figure reads is a JSON object with numbers
    under ``required``; else one line naming the file and the line."""
    if not path.is_file():
        return
    for i, raw in enumerate(path.read_bytes().splitlines(), 1):
        if not raw.strip():
            continue
        try:
            row = json.loads(raw.decode("utf-8"))
        except UnicodeDecodeError:
            raise RmtlError(f"{path}:{i}: not UTF-8 text; remove or repair the line") from None
        except ValueError:
            raise RmtlError(f"{path}:{i}: not a JSON object; remove or repair the line") from None
        if not isinstance(row, dict):
            raise RmtlError(f"{path}:{i}: not a JSON object; remove or repair the line")
        bad = [k for k in required if not _number(row.get(k))]
        if bad:
            raise RmtlError(
                f"{path}:{i}: {', '.join(bad)} missing or not a number; remove or repair the line"
            )


def check_inputs(found: dict, story: Path | None) -> None:
    """Everything the figures will read, checked before anything is written: one line naming the
    file (and line) of the first damaged input, and nothing left in ``--out``."""
    import yaml

    for run_dir in found["runs"]:
        p = Path(run_dir) / "config.yaml"
        try:
            cfg = yaml.safe_load(p.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, yaml.YAMLError) as exc:
            why = str(exc).splitlines()[0]
            raise RmtlError(f"{p}: not a readable YAML file ({why})") from None
        if not isinstance(cfg, dict):
            raise RmtlError(f"{p}: the top level must be a mapping")
        _check_rows(Path(run_dir) / "eval.jsonl", ("env_steps", "success_rate"))
        _check_rows(Path(run_dir) / "metrics.jsonl", ("env_steps", "curriculum_stage"))
        _check_rows(Path(run_dir) / "curriculum.jsonl", ("env_steps", "stage"))
    for c in found["compares"][:1]:
        p = Path(c) / "compare.json"
        try:
            rows = json.loads(p.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            raise RmtlError(f"{p}: not readable JSON ({exc})") from None
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise RmtlError(f"{p}: not an rmtl compare table (a list of rows)")
    if story is not None:
        story = Path(story)
        if not (story / "config.yaml").is_file():
            raise RmtlError(f"--story {story}: not a run directory (no config.yaml)")
        cfg = yaml.safe_load((story / "config.yaml").read_text()) or {}
        mode = (cfg.get("reward") or {}).get("mode", "vlm") if isinstance(cfg, dict) else None
        if mode != "vlm":
            raise RmtlError(
                f"--story {story}: a run with reward.mode {mode}; the policy figures show VLM "
                "scores: give a VLM-reward run"
            )
        if not any((story / "checkpoints").glob("step_*")):
            raise RmtlError(f"--story {story}: the run has no checkpoint yet")


def story_run(records: list[dict]) -> Path | None:
    """The run the policy figures use: the first micro-task VLM run with a checkpoint."""
    for r in records:
        vlm = r["reward_mode"] == "vlm" and r["scorer_mode"] == "micro_task"
        if vlm and any((Path(r["path"]) / "checkpoints").glob("step_*")):
            return Path(r["path"])
    return None


def make_figures(
    paths: list[Path], out: Path, story: Path | None = None, story_episodes: int = 10, seed: int = 0
) -> list[str]:
    found = discover(paths)
    if not any(found.values()) and story is None:
        raise RmtlError(
            "found no run directory, rmtl compare folder or reward report under "
            + ", ".join(str(p) for p in paths)
        )
    check_inputs(found, story)
    out.mkdir(parents=True, exist_ok=True)
    records = label_runs([run_record(p) for p in found["runs"]])
    title = "runs: " + ", ".join(dict.fromkeys(r["group"] for r in records))
    if any(r["privileged"] for r in records):
        title += " [PRIVILEGED rewards marked]"
    made: list[tuple[str, str]] = []

    def note(files, source):
        made.extend((f, source) for f in files)

    if records:
        note(success_figure(records, out, title), f"{len(records)} run(s)' eval.jsonl")
    rc = [r for r in records if r["has_curriculum"]]
    if rc:
        skipped = [r["run"] for r in records if not r["has_curriculum"]]
        why = f"; not drawn (no reverse curriculum): {', '.join(skipped)}" if skipped else ""
        rc_title = "curriculum progression: " + ", ".join(dict.fromkeys(r["group"] for r in rc))
        if skipped:
            rc_title += f"\n(not drawn, no reverse curriculum: {', '.join(skipped)})"
        note(rc_figure(rc, out, rc_title), f"curriculum.jsonl and metrics.jsonl{why}")
    for c in found["compares"][:1]:
        note(behaviour_figure(c, out), str(c / "compare.json"))
    for r in found["reports"][:1]:
        note(alpha_figures(r, out), str(r))
    run = story or story_run(records)
    if run is not None:
        say(f"rmtl figures: rolling out {run} for the policy figures")
        roll = policy_rollouts(run, story_episodes, seed)
        note(snapshot_figure(roll, out), f"{run} (evaluation rollouts)")
        note(story_figure(roll, out), f"{run} (evaluation rollouts)")
    lines = ["# Figures", "", "| file | made from |", "|---|---|"]
    lines += [f"| `{f}` | {src} |" for f, src in made]
    missing = []
    if not found["compares"]:
        missing.append("behaviour (give an `rmtl compare` folder)")
    if not found["reports"]:
        missing.append("alpha figures (give an `rmtl reward-report` folder)")
    if run is None:
        missing.append(
            "per-view snapshot and multi-view story (give a VLM-reward run with a checkpoint)"
        )
    if missing:
        lines += ["", "Not made: " + "; ".join(missing) + "."]
    (out / "figures.md").write_text("\n".join(lines) + "\n")
    return [f for f, _ in made]
