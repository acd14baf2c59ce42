"""Student against teacher, from the reports ``bench/distill.sh`` writes: one markdown table.

    python bench/distill_table.py OUT_DIR

Rows: VOC per micro-task and overall (raw score, the reward report's 95% BCa intervals) of the
teacher, the teacher without its per-frame noise, and the student; the student / teacher ratio
(the target is >= 0.9); the same for the wide_view-only and single-prompt variants; per-view VOC;
ranking success > failure and forward > reversed (shaped returns).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROLES = ("teacher", "teacher-noise-free", "student")


def fmt(v: dict | None) -> str:
    if not v or v.get("mean") is None:
        return "—"
    lo, hi = v.get("lo"), v.get("hi")
    iv = f" [{lo:.2f}, {hi:.2f}]" if lo is not None and hi is not None else ""
    return f"{v['mean']:.2f}{iv}"


def main(argv=None) -> str:
    out = Path((argv or sys.argv[1:])[0])
    reps = {r: json.loads((out / r / "report.json").read_text()) for r in ROLES}
    base = reps["teacher"]["variants"]["base"]
    names = list(base["voc"])
    lines = [
        f"Episodes: {reps['teacher']['episodes']} (seed {reps['teacher']['seed']}, d = "
        f"{reps['teacher']['difficulty']}); student: {reps['student']['label']}",
        "",
        "| variant | VLM | " + " | ".join(f"VOC {n}" for n in names) + " | success > failure | "
        "forward > reversed |",
        "|---|---|" + "---|" * (len(names) + 2),
    ]
    for var in ("base", "wide_view", "single_prompt"):
        for role in ROLES:
            v = reps[role]["variants"].get(var)
            if v is None:
                continue
            cells = [fmt(v["voc"].get(n)) for n in names]
            lines.append(
                f"| {var} | {role} | "
                + " | ".join(cells)
                + f" | {fmt(v.get('pairwise_success_vs_failure'))} | "
                f"{fmt(v.get('pairwise_forward_vs_reversed'))} |"
            )
        t = reps["teacher"]["variants"].get(var)
        s = reps["student"]["variants"].get(var)
        if t and s:
            ratio = []
            for n in names:
                a, b = s["voc"].get(n, {}).get("mean"), t["voc"].get(n, {}).get("mean")
                ratio.append(f"{a / b:.2f}" if a is not None and b else "—")
            lines.append(f"| {var} | student / teacher | " + " | ".join(ratio) + " | | |")
    views = list(reps["teacher"]["views"]["per_view_voc"])
    lines += ["", "| per-view VOC | " + " | ".join(views) + " |", "|---|" + "---|" * len(views)]
    for role in ROLES:
        pv = reps[role]["views"]["per_view_voc"]
        lines.append(f"| {role} | " + " | ".join(fmt(pv.get(v)) for v in views) + " |")
    names_mt = [n for n in names if n != "overall"]
    if all("per_view_voc_by_micro_task" in reps[r]["views"] for r in ROLES):
        lines += ["", "| per-view VOC by micro-task | VLM | " + " | ".join(views) + " |"]
        lines += ["|---|---|" + "---|" * len(views)]
        for m in names_mt:
            for role in ROLES:
                by = reps[role]["views"]["per_view_voc_by_micro_task"]
                lines.append(
                    f"| {m} | {role} | " + " | ".join(fmt(by[v].get(m)) for v in views) + " |"
                )
    text = "\n".join(lines)
    print(text)
    cost = out / "cost.json"
    if cost.is_file():
        c = json.loads(cost.read_text())
        print(
            f"\ncost: {c['gflop_per_image']['student']:.3f} vs {c['gflop_per_image']['teacher']:.0f} "
            f"GFLOP per image ({c['flop_ratio_per_image']:,.0f}x); student "
            f"{c['cpu_img_per_s_1_thread']:.0f} img/s on one CPU thread"
        )
        if "whole_run" in c:
            print(
                f"a {c['whole_run']['steps']:,}-step run: ratio paper / student "
                f"{c['whole_run']['ratio_paper_over_student']:,.0f}x"
            )
    return text


if __name__ == "__main__":
    main()
