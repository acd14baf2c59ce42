"""Does a student follow its teacher? The within-view signal check on a distillation data folder.

    python bench/signal_check.py DATA_DIR STUDENT_DIR [STUDENT_DIR ...] [--json OUT]

DATA_DIR is a folder ``rmtl distill`` collected into (its ``data/shard-*.npz`` and
``distill.yaml``; a student folder is one, and so is a distillation stopped once its rollouts
were written). Its held-out rollouts (every ``distill.val_every``-th, never trained on) are
scored by each student with ``rmtl.distill.train.validation``, the function ``rmtl distill``
calls after every epoch: the held-out error, each prompt's pooled correlation with the
teacher's cosines, and the within-view correlation of the score's contrast (prompt cosine minus
baseline cosine) that ``signal`` reads (followed above 3/sqrt(frames), reversed below minus
that). What it is for: checking a student on frames other than its own (another teacher draw,
labels collected again after a folder's data were deleted), and several students on the same
frames side by side. Only the base shards are read (a refresh's policy shards are not).

The teacher labels in DATA_DIR are compared through each student's own prompt embeddings; a
student whose teacher differs from the folder's (``teacher`` in its config.json against the
folder's preset and run seed, printed) is measured against labels it was not distilled from.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def check(data_dir: Path, students: list[Path]) -> dict:
    import numpy as np
    import yaml

    from rmtl.distill.collect import load_dataset
    from rmtl.distill.train import held_out, validation
    from rmtl.vlm.student import load_student

    cfg = yaml.safe_load((data_dir / "distill.yaml").read_text())
    n = len(list((data_dir / "data").glob("shard-*.npz")))
    if n == 0:
        raise SystemExit(f"signal_check: no data/shard-*.npz in {data_dir}")
    data = load_dataset(data_dir, n)
    val = held_out(data.rollout, int(cfg["distill"]["val_every"]))
    out = {
        "data": str(data_dir),
        "preset": cfg.get("preset"),
        "run_seed": cfg.get("run", {}).get("seed"),
        "shards": n,
        "students": {},
    }
    for s in students:
        model, meta = load_student(s)
        model.eval()
        if list(meta["views"]) != list(cfg["render"]["views"]):
            raise SystemExit(
                f"signal_check: {s} was distilled on views {meta['views']}, the data folder "
                f"holds {cfg['render']['views']}"
            )
        E = np.asarray(meta["prompt_embeddings"], np.float32)
        st = meta["training"]["standardisation"]
        names = {"views": meta["views"], "roles": meta["prompt_roles"]}
        v = validation(model, data, val, E, np.asarray(st["mean"]), np.asarray(st["std"]), names)
        v["teacher"] = {k: meta["teacher"].get(k) for k in ("preset", "seed")}
        out["students"][str(s)] = v
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("data", type=Path)
    p.add_argument("students", type=Path, nargs="+")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args()
    import torch

    from rmtl.commands.distill import signal_lines

    torch.set_num_threads(a.threads)
    got = check(a.data, a.students)
    print(
        f"data {got['data']}: preset {got['preset']}, run.seed {got['run_seed']}, {got['shards']} shards"
    )
    for s, v in got["students"].items():
        pooled = " / ".join(f"{r} {p['corr']:.2f}" for r, p in v["per_prompt"].items())
        print(
            f"{s} (teacher {v['teacher']['preset']}, seed {v['teacher']['seed']}): "
            f"{v['frames']} held-out frames, error {v['rmse_std']:.3f}; pooled corr: {pooled}"
        )
        for line in signal_lines(v, "held-out rollouts"):
            print(line)
    if a.json:
        a.json.write_text(json.dumps(got, indent=1))


if __name__ == "__main__":
    main()
