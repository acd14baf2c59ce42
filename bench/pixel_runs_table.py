"""Learning from pixels, side by side: each Stage-1 run's periodic evaluations (success at d = 1 on
the same 100 paired seeds) beside the teacher-rewarded runs of the same training seeds at the same
env steps, plus where each run spends its steps at its last metrics row.

    python bench/pixel_runs_table.py --runs RUN_S0 RUN_S1 --teacher docs/frontier/trials/default-banded-seed{seed}

Prints one markdown table; the ratio it is judged by is the student runs' success over the
teacher runs' at each shared step (the issue's target: within 5 points of the teacher at the end).
"""

from __future__ import annotations

import argparse
import json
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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", nargs="+", required=True, help="student-rewarded run folders")
    ap.add_argument("--teacher", required=True, help="teacher run folder, {seed} for the seed")
    a = ap.parse_args()
    print(
        "| training seed | env steps | student (pixels) success | teacher (PRIVILEGED) success | student reached / grasped / lifted |"
    )
    print("|---|---|---|---|---|")
    ratios = []
    for run in map(Path, a.runs):
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        seed = int(cfg["run"]["seed"])
        teacher = {
            r["env_steps"]: r for r in rows(Path(a.teacher.format(seed=seed)) / "eval.jsonl")
        }
        shared = None
        for r in rows(run / "eval.jsonl"):
            t = teacher.get(r["env_steps"])
            if t is not None:
                shared = (r["env_steps"], r["success_rate"], t["success_rate"])
            ts = "—" if t is None else f"{t['success_rate']:.2f}"
            print(
                f"| {seed} | {r['env_steps']:,} | {r['success_rate']:.2f} | {ts} | "
                f"{r['reached_rate']:.2f} / {r['grasped_rate']:.2f} / {r['lifted_rate']:.2f} |"
            )
        if shared:
            ratios.append((seed, *shared))
        m = rows(run / "metrics.jsonl")
        if m:
            last = m[-1]
            shares = ", ".join(
                f"{k[6:]} {v:.2f}" for k, v in last.items() if k.startswith("share_")
            )
            print(
                f"| {seed} | last row {last['env_steps']:,} | curriculum stage "
                f"{last['curriculum_stage'] + 1}, rolling success {last['rolling_success_100']:.2f} | | "
                f"micro-task shares {shares} |"
            )

    print()
    for seed, step, st, te in ratios:
        ratio = f"{st / te:.3f}" if te else "—"
        print(
            f"seed {seed}, last shared step {step:,}: student {st:.2f} vs teacher {te:.2f}, "
            f"ratio {ratio}, gap {100 * (te - st):.0f} points"
        )


if __name__ == "__main__":
    main()
