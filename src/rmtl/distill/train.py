"""Training the student: standardised prompt cosines, in the teacher's space.

The projection score depends on an image only through its cosines to the prompt embeddings
(baseline, each micro-task's target, the single prompt), so those are what the student must match.
A teacher's signal is a few hundredths around a mean of ~0.3, so each prompt's cosine is
standardised by the teacher's spread over the training frames: the loss is

    mean_j ((s . e_j - t . e_j) / sd_j)^2  +  embed_weight * (1 - s . t)

for student embedding ``s``, teacher embedding ``t`` and prompt embeddings ``e_j`` (all unit).
The second term, the whole teacher embedding, is optional (new prompts would need it; the
surrogate's embedding outside its prompts' span is per-frame noise no student can predict).

Every ``distill.val_every``-th rollout is held out. The state after every epoch (weights, AdamW
moments, the shuffling generator, the history) is written as ``train/state.safetensors`` +
``train/state.json`` (tensors and JSON only, renamed into place): ``--resume`` continues at the
next epoch exactly.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import torch

STATE = "state.safetensors"
STATE_META = "state.json"


def prompt_table(cfg, embedder) -> tuple[list[str], np.ndarray, dict]:
    """Every prompt the config scores with (baseline, targets, single, negative), de-duplicated,
    with the teacher's unit text embeddings ``(R, D)`` and each prompt's role."""
    sc = cfg.scorer
    roles = {sc.baseline_prompt: "baseline"}
    for k, p in enumerate(sc.prompts):
        roles.setdefault(p, f"target{k}")
    roles.setdefault(sc.single_prompt, "single")
    if sc.negative_prompt:
        roles.setdefault(sc.negative_prompt, "negative")
    texts = list(roles)
    E = embedder.embed_text(texts).float().cpu().numpy()
    return texts, E, roles


def lr_at(step: int, total: int, warmup: int, peak: float) -> float:
    if step < warmup:
        return peak * (step + 1) / warmup
    t = (step - warmup) / max(total - warmup, 1)
    return peak * 0.5 * (1.0 + math.cos(math.pi * min(t, 1.0)))


def _save_state(folder: Path, model, opt, gen: torch.Generator, meta: dict) -> None:
    from safetensors.torch import save_file

    folder.mkdir(parents=True, exist_ok=True)
    tensors = {f"model.{k}": v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    osd = opt.state_dict()
    for idx, st in osd["state"].items():
        for name, v in st.items():
            tensors[f"opt.{idx}.{name}"] = torch.as_tensor(v).detach().cpu().contiguous()
    tensors["generator"] = gen.get_state()
    tmp = folder / f".tmp-{STATE}"
    save_file(tensors, str(tmp))
    os.replace(tmp, folder / STATE)
    meta = {**meta, "param_groups": osd["param_groups"]}
    tmpj = folder / f".tmp-{STATE_META}"
    tmpj.write_text(json.dumps(meta))
    os.replace(tmpj, folder / STATE_META)


def _load_state(folder: Path, model, opt, gen: torch.Generator) -> dict | None:
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    if not (folder / STATE).is_file() or not (folder / STATE_META).is_file():
        return None
    try:
        tensors = load_file(str(folder / STATE))
        meta = json.loads((folder / STATE_META).read_text())
    except (SafetensorError, OSError, json.JSONDecodeError):
        return None  # a damaged state: train from the start again (the data is kept)
    if meta.get("epoch_samples") is None:
        return None
    model.load_state_dict(
        {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
    )
    state: dict = {}
    for k, v in tensors.items():
        if k.startswith("opt."):
            _, idx, name = k.split(".", 2)
            state.setdefault(int(idx), {})[name] = v
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})
    gen.set_state(tensors["generator"])
    return meta


def loss_scale(C: np.ndarray, phases: np.ndarray, train: np.ndarray, mode: str) -> np.ndarray:
    """``(M, R)`` per-frame, per-prompt scale of the standardised loss.

    ``prompt``: each prompt's standard deviation over the training frames; ``micro_task``: over
    the training frames of the frame's own active micro-task (a micro-task with fewer than two
    training frames keeps the all-frames value)."""
    sd = C[train].std(0) + 1e-6
    scale = np.broadcast_to(sd, C.shape).astype(np.float32).copy()
    if mode == "micro_task":
        for k in np.unique(phases):
            rows = phases == k
            ref = rows & train
            if ref.sum() > 1:
                scale[rows] = C[ref].std(0) + 1e-6
    elif mode != "prompt":
        raise ValueError(f"distill.standardise: unknown mode {mode!r}")
    return scale


def cosines(s: torch.Tensor, E: torch.Tensor) -> torch.Tensor:
    return s @ E.T


@torch.no_grad()
def embed_all(model, frames: np.ndarray, batch: int = 256) -> np.ndarray:
    was = model.training
    model.eval()
    out = [
        model.embed_uint8(torch.from_numpy(frames[i : i + batch])).cpu().numpy()
        for i in range(0, len(frames), batch)
    ]
    model.train(was)
    return np.concatenate(out) if out else np.zeros((0, model.dim), np.float32)


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else float("nan")


def within_view_corr(a: np.ndarray, b: np.ndarray, views: np.ndarray) -> float:
    """The mean over views of corr(a, b) within each view (views where either is constant are
    left out): what the student follows of its teacher from frame to frame in one camera, with
    the cameras' fixed offsets (which a pooled correlation counts as agreement) taken out."""
    rs = [_corr(a[views == v], b[views == v]) for v in np.unique(views)]
    rs = [r for r in rs if np.isfinite(r)]
    return float(np.mean(rs)) if rs else float("nan")


SIGNAL_SE = 3.0
"""How many standard errors (1/sqrt(frames)) a prompt's within-view correlation must reach for
the student to count as following its teacher on it."""


def signal_check(per_prompt: dict, frames: int) -> dict:
    """Which prompts the student follows its teacher on within a view: the score's contrast
    (target minus baseline cosine) correlates, within a view, above ``SIGNAL_SE`` standard errors
    of zero (``reversed``: below minus that). A student of a teacher without signal (the
    zero-signal surrogate) fails it on every prompt, though its pooled ``corr`` can be as high as
    a real student's (the views' offsets)."""
    threshold = SIGNAL_SE / float(np.sqrt(max(frames, 1)))
    rs = {role: p["within_view_corr"] for role, p in per_prompt.items() if "within_view_corr" in p}
    return {
        "threshold": threshold,
        "within_view_corr": rs,
        "follows": sorted(r for r, x in rs.items() if np.isfinite(x) and x > threshold),
        # it tracks its teacher backwards there: a reward that pushes the wrong way
        "reversed": sorted(r for r, x in rs.items() if np.isfinite(x) and x < -threshold),
    }


def held_out(rollout: np.ndarray, val_every: int) -> np.ndarray:
    """The validation mask: every ``val_every``-th rollout (``val_every - 1``, ``2 val_every - 1``,
    ...), never trained on; the base training, the refresh and ``bench/signal_check.py`` all
    split this way."""
    return (rollout % val_every) == (val_every - 1)


def validation(model, data, val: np.ndarray, E: np.ndarray, mu, sd, names) -> dict:
    """Held-out error: RMSE of the standardised cosines per view and per prompt, the correlation
    of the student's cosines with the teacher's per prompt (pooled over views), and per prompt
    the within-view correlation of the score's contrast (its cosine minus the baseline's), which
    ``signal`` reads: whether the student follows its teacher at all."""
    s = embed_all(model, data.frames[val])
    cs = s @ E.T
    ct = data.embeddings[val] @ E.T
    z = (cs - ct) / sd
    views = data.view[val]
    per_view = {
        names["views"][v]: float(np.sqrt(np.mean(z[views == v] ** 2)))
        for v in range(data.n_views)
        if (views == v).any()
    }
    roles = list(names["roles"])
    base = roles.index("baseline") if "baseline" in roles else None
    per_prompt = {}
    for j, role in enumerate(roles):
        per_prompt[role] = {
            "rmse_std": float(np.sqrt(np.mean(z[:, j] ** 2))),
            "corr": _corr(cs[:, j], ct[:, j]),
        }
        if base is not None and j != base:
            per_prompt[role]["within_view_corr"] = within_view_corr(
                cs[:, j] - cs[:, base], ct[:, j] - ct[:, base], views
            )
    return {
        "frames": int(val.sum()),
        "rmse_std": float(np.sqrt(np.mean(z**2))),
        "per_view_rmse_std": per_view,
        "per_prompt": per_prompt,
        "signal": signal_check(per_prompt, int(val.sum())),
    }


def train_student(
    cfg,
    data,
    E: np.ndarray,
    roles: list[str],
    folder: Path,
    progress_bar=True,
    init=None,
    epochs: int | None = None,
    lr: float | None = None,
    state_name: str = "train",
):
    """Train (or resume training) the student on ``data``; returns ``(model, summary)``.

    ``init``: a :class:`~rmtl.vlm.student.StudentEncoder` to fine-tune (the on-policy refresh)
    instead of a fresh one, for ``epochs`` at peak ``lr``, its state in ``folder/state_name``."""
    from tqdm import tqdm

    from rmtl.run.logs import bar_interval
    from rmtl.vlm.student import StudentEncoder

    d = cfg.distill
    n_epochs = int(epochs or d.epochs)
    peak = float(lr or d.lr)
    torch.manual_seed(cfg.run.seed)
    model = StudentEncoder(d.student, d.resolution, E.shape[1])
    if init is not None:
        model.load_state_dict(init.state_dict())
    model.requires_grad_(True)
    opt = torch.optim.AdamW(model.parameters(), lr=peak, weight_decay=d.weight_decay)
    gen = torch.Generator().manual_seed(cfg.run.seed)
    val = held_out(data.rollout, d.val_every)
    train_idx = np.flatnonzero(~val)
    if len(train_idx) == 0 or not val.any():
        from rmtl.errors import RmtlError

        raise RmtlError(
            f"distill.episodes: {d.episodes} rollouts leave no training or no validation rollout "
            f"with distill.val_every={d.val_every}; collect more rollouts"
        )
    C = data.embeddings @ E.T
    mu = C[train_idx].mean(0)
    sd = C[train_idx].std(0) + 1e-6
    # the reported validation error stays on ``sd``; the loss uses distill.standardise's scale
    scale = loss_scale(C, data.phases, ~val, d.standardise)
    Et = torch.from_numpy(E)
    scale_t = torch.from_numpy(scale)
    steps_per_epoch = math.ceil(len(train_idx) / d.batch_size)
    total = steps_per_epoch * n_epochs
    state_dir = folder / state_name
    meta = _load_state(state_dir, model, opt, gen)
    history = meta["history"] if meta else []
    start = int(meta["epoch"]) if meta else 0
    step = start * steps_per_epoch
    names = {"views": list(cfg.render.views), "roles": roles}
    frames_t = torch.from_numpy(data.frames)
    target_t = torch.from_numpy(data.embeddings.astype(np.float32))
    bar = tqdm(
        total=total,
        initial=step,
        desc="distill: train",
        unit="batch",
        disable=not progress_bar,
        mininterval=bar_interval(),
    )
    model.train()
    try:
        for epoch in range(start, n_epochs):
            perm = torch.from_numpy(train_idx)[torch.randperm(len(train_idx), generator=gen)]
            tot, n = 0.0, 0
            for b in range(steps_per_epoch):
                idx = perm[b * d.batch_size : (b + 1) * d.batch_size]
                for g in opt.param_groups:
                    g["lr"] = lr_at(step, total, steps_per_epoch, peak)
                s = model.embed_uint8(frames_t[idx])
                t = target_t[idx]
                z = (cosines(s, Et) - cosines(t, Et)) / scale_t[idx]
                loss = z.pow(2).mean()
                if d.embed_weight:
                    loss = loss + d.embed_weight * (1.0 - (s * t).sum(-1)).mean()
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                opt.step()
                step += 1
                tot += float(loss.detach()) * len(idx)
                n += len(idx)
                bar.update(1)
            v = validation(model, data, val, E, mu, sd, names)
            history.append({"epoch": epoch + 1, "train_loss": tot / max(n, 1), "val": v})
            bar.set_postfix(loss=f"{tot / max(n, 1):.3f}", val=f"{v['rmse_std']:.3f}")
            _save_state(
                state_dir,
                model,
                opt,
                gen,
                {"epoch": epoch + 1, "history": history, "epoch_samples": len(train_idx)},
            )
    finally:
        bar.close()
    model.eval()
    summary = {
        "epochs": n_epochs,
        "lr": peak,
        "train_frames": int(len(train_idx)),
        "val_frames": int(val.sum()),
        "standardisation": {"mean": mu.tolist(), "std": sd.tolist()},
        "history": history,
        "validation": history[-1]["val"] if history else None,
    }
    return model, summary
