"""The learnability table from ``bench/learnability.sh``'s run folder (PRIVILEGED surrogate).

python bench/learnability_table.py runs/learnability
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

SETTINGS = ("easy", "default", "hard", "zero_signal")
SHAPINGS = ("calibrated", "banded", "literal")


def rows(p: Path) -> list[dict]:
    return [json.loads(x) for x in p.read_text().splitlines() if x.strip()] if p.exists() else []


def keep(out: Path, dst: Path) -> None:
    import shutil

    for cell in sorted(out.iterdir()):
        if not cell.is_dir():
            continue
        target = dst / cell.name
        target.mkdir(parents=True, exist_ok=True)
        for name in (
            "final_eval.json",
            "eval.jsonl",
            "curriculum.jsonl",
            "config.yaml",
            "report.json",
            "report.md",
        ):
            if (cell / name).exists():
                shutil.copy2(cell / name, target / name)
        m = rows(cell / "metrics.jsonl")
        if m:
            (target / "metrics_last.json").write_text(json.dumps(m[-1]) + "\n")


def main() -> None:
    args = sys.argv[1:]
    dst = None
    if "--keep" in args:
        i = args.index("--keep")
        dst = Path(args[i + 1])
        del args[i : i + 2]
    out = Path(args[0] if args else "runs/learnability")
    if dst is not None:
        keep(out, dst)
    print("PRIVILEGED surrogate VLM: the machinery's learnability, not a VLM method's result")
    print(
        "| setting | VOC (raw, 95% CI) | shaping | success @ d=1 (200 paired seeds, 95% CI) "
        "| steps to last stage | env steps | wall s |"
    )
    print("|---|---|---|---|---|---|---|")
    for s in SETTINGS:
        rep = out / f"voc-{s}" / "report.json"
        voc = "—"
        if rep.exists():
            v = json.loads(rep.read_text())["variants"]["base"]["voc"]["overall"]
            voc = f"{v['mean']:.2f} [{v['lo']:.2f}, {v['hi']:.2f}]"
        for m in SHAPINGS:
            run = out / f"{s}-{m}"
            fe = run / "final_eval.json"
            if not fe.exists():
                continue
            e = json.loads(fe.read_text())
            lo, hi = e["ci95"]
            cur = rows(run / "curriculum.jsonl")
            n_stages = 5
            last = [c["env_steps"] for c in cur if c["stage"] == n_stages - 1]
            met = rows(run / "metrics.jsonl") or rows(run / "metrics_last.json")
            print(
                f"| {s} | {voc} | {m} | {e['success_rate']:.3f} [{lo:.3f}, {hi:.3f}] | "
                f"{last[0] if last else 'not reached'} | {met[-1]['env_steps'] if met else '—'} | "
                f"{met[-1]['time_s'] if met else '—'} |"
            )


if __name__ == "__main__":
    main()
