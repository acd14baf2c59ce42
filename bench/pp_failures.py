"""How a pick-and-place run's episodes fail: knocked off the table, moved without a grasp (and in
which micro-task the cube first moved), carried but not placed (paired seeds, the run's selector,
d = 1 unless told). Several runs side by side on the same seeds.

    .venv/bin/python bench/pp_failures.py RUN_DIR [RUN_DIR ...] [--episodes 200] [--seed 0]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from rmtl.eval.evaluate import evaluate
from rmtl.run.checkpoint import load_checkpoint_for_eval
from rmtl.tasks import get_task

FLOOR = -0.2  # cube this far below its resting height: off the table
MOVED = 0.005  # a step that changes the cube-goal distance by more: the cube moved


def breakdown(run: Path, episodes: int, seed: int, difficulty: float) -> dict:
    cfg, model, obs_rms, _ = load_checkpoint_for_eval(run, warn=print)
    if cfg.task != "fetch_pick_place":
        raise SystemExit(f"{run}: a {cfg.task} run; this reads fetch_pick_place's outcomes")
    names = [m.name for m in get_task(cfg.task).micro_tasks]
    steps: dict[int, list[tuple]] = {}

    def on_step(ep, info):
        steps.setdefault(ep, []).append(
            (
                info["rmtl/goal_distance"],
                info["rmtl/phase"],
                info["rmtl/lift_height"],
                bool(info["rmtl/grasped"]),
                info["rmtl/distance"],
            )
        )

    res, _ = evaluate(model, cfg, obs_rms, episodes, seed, difficulty, on_step=on_step)
    succ = np.array(res.episode_success)
    out = {"episodes": len(succ), "successes": int(succ.sum()), "floor": 0, "moved_ungrasped": 0}
    out.update({"first_move_in": dict.fromkeys(names, 0), "first_move_grip_cm": []})
    out.update({"carried": 0, "carried_nearest": {"<5 cm": 0, "5-10 cm": 0, ">=10 cm": 0}})
    for ep, ok in zip(sorted(steps), succ):
        if ok:
            continue
        g, ph, lift, grasped, dist = (np.asarray(x) for x in zip(*steps[ep]))
        if lift[-1] < FLOOR:
            out["floor"] += 1
        if grasped.any() and lift.max() >= 0.02:
            out["carried"] += 1
            near = g.min()
            key = "<5 cm" if near < 0.05 else ("5-10 cm" if near < 0.10 else ">=10 cm")
            out["carried_nearest"][key] += 1
            continue
        moves = np.flatnonzero(np.abs(np.diff(g)) > MOVED)
        if len(moves):
            t = moves[0] + 1
            out["moved_ungrasped"] += 1
            out["first_move_in"][names[ph[t]]] += 1
            out["first_move_grip_cm"].append(100 * dist[t - 1])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--difficulty", type=float, default=1.0)
    a = ap.parse_args()
    for run in a.runs:
        b = breakdown(Path(run), a.episodes, a.seed, a.difficulty)
        fails = b["episodes"] - b["successes"]
        grip = b.pop("first_move_grip_cm")
        med = f"{np.median(grip):.1f} cm" if grip else "—"
        print(f"{run}: {b['successes']}/{b['episodes']} successes, {fails} failures")
        print(f"  cube knocked off the table: {b['floor']}")
        print(
            f"  never carried, cube moved: {b['moved_ungrasped']}; first moved in "
            f"{b['first_move_in']}; grip-cube distance just before (median): {med}"
        )
        print(f"  carried (grasped, lifted 2 cm) but not placed: {b['carried']}; nearest the goal")
        print(f"    {b['carried_nearest']}")


if __name__ == "__main__":
    main()
