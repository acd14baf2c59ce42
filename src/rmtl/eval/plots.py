"""Plots of a run directory: eval success vs env steps, curriculum progression, rolling success."""

from __future__ import annotations

from pathlib import Path

from rmtl.run.logs import read_jsonl


def legend_outside(ax, *args, x: float = 1.01, **kw):
    """The legend to the right of the axes (never over the data); save with
    ``bbox_inches="tight"`` so it stays in the image."""
    kw.setdefault("fontsize", 8)
    return ax.legend(*args, loc="upper left", bbox_to_anchor=(x, 1.0), frameon=False, **kw)


def _or_nan(x) -> float:
    return float("nan") if x is None else float(x)


def plot_training(run_dir: Path, title: str = "", tag: str = "", levels: int = 1) -> Path:
    """Write ``success_curve.png``: eval success (with 95% CI) and training success/stage
    (``tag``: the reward's mark after the title, ``Config.reward_tag``; ``levels``: the run's
    curriculum levels, the stage axis's range)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    ev = read_jsonl(run_dir / "eval.jsonl")
    mt = read_jsonl(run_dir / "metrics.jsonl")
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax = axes[0]
    if ev:
        x = [r["env_steps"] for r in ev]
        y = [r["success_rate"] for r in ev]
        lo = [r["ci95"][0] for r in ev]
        hi = [r["ci95"][1] for r in ev]
        ax.fill_between(x, lo, hi, alpha=0.25, color="C0")
        ax.plot(
            x,
            y,
            "o-",
            color="C0",
            label=f"eval success, d={ev[-1]['difficulty']} ({ev[-1]['episodes']} ep)",
        )
    else:
        ax.text(0.5, 0.5, "no evaluation yet", ha="center", transform=ax.transAxes)
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("success rate")
    if ev:
        legend_outside(ax)
    ax.grid(alpha=0.3)
    ax = axes[1]
    if mt:
        x = [r["env_steps"] for r in mt]
        ax.plot(
            x,
            [_or_nan(r.get("rolling_success_100")) for r in mt],
            color="C1",
            label="training success (last 100 episodes)",
        )
        ax2 = ax.twinx()
        ax2.step(
            x,
            [r["curriculum_stage"] + 1 for r in mt],
            where="post",
            color="C2",
            label="curriculum stage",
        )
        ax2.set_ylabel("curriculum stage", color="C2")
        top = max((r["curriculum_stage"] for r in mt), default=0) + 1
        ax2.set_ylim(0.5, max(top, levels) + 0.5)
        ax2.yaxis.get_major_locator().set_params(integer=True)
    ax.set_ylim(-0.02, 1.02)
    ax.set_ylabel("success rate")
    ax.set_xlabel("env steps")
    lines = ax.get_legend_handles_labels()
    if mt:
        more = ax2.get_legend_handles_labels()
        lines = (lines[0] + more[0], lines[1] + more[1])
    legend_outside(ax, *lines, x=1.12)  # right of the stage axis
    ax.grid(alpha=0.3)
    fig.suptitle(f"{title}{tag}", fontsize=10)
    fig.tight_layout()
    out = run_dir / "success_curve.png"
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out
