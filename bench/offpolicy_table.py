"""Workers side by side: env steps to a success level, wall per 100k env steps and VLM images to
success, per run, for groups of runs of one task (e.g. PPO and SAC on the same seeds).

    python bench/offpolicy_table.py \
        --group "PPO=docs/frontier/trials/oracle-seed0,docs/frontier/trials/oracle-seed1" \
        --group "SAC=docs/workers/lift-sac-oracle-seed0,docs/workers/lift-sac-oracle-seed1"

Steps to X% = the first periodic evaluation (d = 1, the run's paired seeds) at or above X; None
if never. VLM images to 90% = that step count times the views a VLM would score per env step (the
run's render.views; six for the Fetch presets): what a GPU user pays for, whether or not the run
itself scored with a VLM (an oracle run scores none). Prints one markdown table and the ratio it is
judged by: the first group's median steps to 90% over each other group's.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import yaml


def rows(path: Path) -> list[dict]:
    out = []
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                continue
    return out


def first_at(evals: list[dict], level: float) -> int | None:
    for r in evals:
        if r.get("success_rate") is not None and r["success_rate"] >= level:
            return int(r["env_steps"])
    return None


def summarize(run: Path) -> dict:
    evals = rows(run / "eval.jsonl")
    metrics = rows(run / "metrics.jsonl")
    cfg = (
        yaml.safe_load((run / "config.yaml").read_text()) if (run / "config.yaml").is_file() else {}
    )
    views = len((cfg.get("render") or {}).get("views") or []) or 6
    algo = (cfg.get("worker") or {}).get("algo", "ppo")
    wall = None
    if metrics and metrics[-1].get("time_s"):
        wall = metrics[-1]["time_s"] / metrics[-1]["env_steps"] * 100_000
    out = {
        "run": str(run),
        "algo": algo,
        "seed": (cfg.get("run") or {}).get("seed"),
        "evals": len(evals),
        "last_step": evals[-1]["env_steps"] if evals else None,
        "last": evals[-1]["success_rate"] if evals else None,
        "best": max((r["success_rate"] for r in evals), default=None),
        "wall_per_100k_s": wall,
        "views": views,
    }
    for level in (0.5, 0.9, 0.95):
        out[f"to_{int(level * 100)}"] = first_at(evals, level)
    out["images_to_90"] = out["to_90"] * views if out["to_90"] is not None else None
    return out


def _k(v):
    return "never" if v is None else f"{v / 1000:.0f}k"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--group", action="append", required=True, help="NAME=RUN,RUN,...")
    args = ap.parse_args(argv)
    groups = []
    for g in args.group:
        name, _, runs = g.partition("=")
        groups.append((name, [summarize(Path(r)) for r in runs.split(",") if r]))
    print(
        "| group | seed | algo | to 50% | to 90% | to 95% | best | last (step) | wall / 100k steps | VLM images to 90% |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, runs in groups:
        for r in runs:
            wall = "—" if r["wall_per_100k_s"] is None else f"{r['wall_per_100k_s']:.0f} s"
            imgs = "never" if r["images_to_90"] is None else f"{r['images_to_90']:,}"
            print(
                f"| {name} | {r['seed']} | {r['algo']} | {_k(r['to_50'])} | {_k(r['to_90'])} | "
                f"{_k(r['to_95'])} | {r['best']:.2f} | {r['last']:.2f} ({_k(r['last_step'])}) | "
                f"{wall} | {imgs} |"
            )
    base_name, base = groups[0]
    big = float("inf")
    med = {n: statistics.median([r["to_90"] or big for r in rs]) for n, rs in groups}
    for name, _ in groups[1:]:
        ratio = med[base_name] / med[name] if med[name] not in (0, big) else float("nan")
        print(
            f"\nratio (median env steps to 90%, {base_name} / {name}): {ratio:.2f}"
            + (
                ""
                if big not in (med[base_name], med[name])
                else " (a run that never got there counts as infinite)"
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
