"""A distilled student image encoder: pixels -> embeddings in a teacher VLM's space.

``rmtl distill`` (:mod:`rmtl.distill`) trains one. A student is a real open_clip image tower
(random init, e.g. ``PE-Core-T-16-384`` at 64 px) plus a linear head into the teacher's embedding
dimension, trained so that its embedding of a rendered view has the teacher's cosines to the
teacher's prompt embeddings. The projection scorer depends on an image only through those cosines
(:mod:`rmtl.vlm.scorer`), so the student scores the teacher's prompts through the same
:class:`~rmtl.vlm.scorer.ProjectionScorer`: the text side stays the teacher's, stored in the
folder.

A student folder holds:

* ``model.safetensors`` -- the encoder and head weights (tensors only: nothing is unpickled);
* ``config.json`` -- ``format``, architecture, resolution and preprocessing, embedding
  dimension, the teacher (model, weights, whether it is PRIVILEGED), task, views, every prompt
  with its teacher embedding, data counts, per-view validation error, and the SHA-256 of the
  weights file (checked at every load: a damaged or truncated file is one line, never garbage).

Any preset loads it with ``vlm.pretrained=DIR``: the config reads the architecture from the folder
(:func:`student_facts`) and :func:`rmtl.run.build.make_embedder` builds a :class:`StudentEmbedder`.
At run time the student reads pixels only; a student of the PRIVILEGED surrogate is labelled
DISTILLED from a PRIVILEGED teacher -- what it knows came from simulator state.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from rmtl.errors import WeightsError
from rmtl.vlm.protocols import ImageEmbedder
from rmtl.vlm.student_folder import (
    CONFIG_NAME,
    FORMAT,
    WEIGHTS_NAME,
    file_sha256,
    read_student_config,
)


# -- the network ----------------------------------------------------------------------------------
def check_architecture(name: str) -> None:
    import open_clip

    if name not in open_clip.list_models():
        raise WeightsError(
            f"distill.student: unknown open_clip architecture '{name}'; try PE-Core-T-16-384, "
            "PE-Core-S-16-384 or MobileCLIP2-S0 (open_clip.list_models() has them all)"
        )


def _preprocess_of(name: str, resolution: int):
    """The architecture's pretrained preprocessing (mean/std), at the student's resolution."""
    from open_clip.pretrained import get_pretrained_cfg, list_pretrained_tags_by_model

    from rmtl.vlm.embedder import Preprocess

    tags = list_pretrained_tags_by_model(name)
    cfg = get_pretrained_cfg(name, tags[0]) if tags else {}
    return Preprocess(
        size=int(resolution),
        mean=tuple(cfg.get("mean", (0.5, 0.5, 0.5))),
        std=tuple(cfg.get("std", (0.5, 0.5, 0.5))),
        interpolation="bilinear",
        resize_mode="squash",
    )


class StudentEncoder(torch.nn.Module):
    """An open_clip image tower (random init) + a linear head into the teacher's dimension.

    Args:
        architecture: open_clip model name; only its image tower is built and kept.
        resolution: Input size in pixels (the tower's positional embeddings are sized to it).
        dim: The teacher's embedding dimension.
    """

    def __init__(self, architecture: str, resolution: int, dim: int):
        super().__init__()
        import logging

        import open_clip

        check_architecture(architecture)
        # open_clip warns that no pretrained weights are loaded: that is the point here.
        log = logging.getLogger()
        level = log.level
        log.setLevel(logging.ERROR)
        try:
            clip = open_clip.create_model(
                architecture, pretrained=None, force_image_size=int(resolution)
            )
        finally:
            log.setLevel(level)
        self.visual = clip.visual
        del clip  # the text tower stays the teacher's
        with torch.no_grad():
            probe = self.visual(torch.zeros(1, 3, resolution, resolution))
        self.head = torch.nn.Linear(probe.shape[-1], int(dim))
        self.architecture = architecture
        self.resolution = int(resolution)
        self.dim = int(dim)
        self.preprocess = _preprocess_of(architecture, resolution)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Preprocessed ``(N, 3, S, S)`` -> ``(N, dim)`` l2-normalised embeddings."""
        return F.normalize(self.head(self.visual(x)).float(), dim=-1)

    def embed_uint8(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 ``(N, H, W, 3)`` frames -> ``(N, dim)`` normalised embeddings (with grad)."""
        from rmtl.vlm.embedder import preprocess_frames

        return self(preprocess_frames(frames, self.preprocess))


def count_flops(model: StudentEncoder) -> int:
    """Forward FLOPs of one image through the student (torch's counter, multiply-add = 2)."""
    from torch.utils.flop_counter import FlopCounterMode

    x = torch.zeros(1, 3, model.resolution, model.resolution)
    was = model.training
    model.eval()
    # not under no_grad: the counter's module tracker hooks the outputs' autograd graph
    with FlopCounterMode(display=False) as fc:
        model(x)
    model.train(was)
    return int(fc.get_total_flops())


# -- the folder -----------------------------------------------------------------------------------
def save_student(folder, model: StudentEncoder, meta: dict) -> Path:
    """Write ``model.safetensors`` then ``config.json`` into ``folder``, each to a temporary name
    renamed into place; ``meta`` is completed with the format, architecture, sizes and the
    weights' checksum. A write killed half-way leaves weights that fail the checksum of the
    config beside them (or no config): one line at load, never a half-read model."""
    from safetensors.torch import save_file

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    tmp = folder / f".tmp-{WEIGHTS_NAME}"
    save_file(state, str(tmp))
    digest = file_sha256(tmp)
    os.replace(tmp, folder / WEIGHTS_NAME)
    meta = {
        "format": FORMAT,  # first: is_student_dir reads only the file's head
        **{k: v for k, v in meta.items() if k != "format"},
        "architecture": model.architecture,
        "resolution": model.resolution,
        "dim": model.dim,
        "preprocess": {"mean": list(model.preprocess.mean), "std": list(model.preprocess.std)},
        "sha256": digest,
    }
    tmpj = folder / f".tmp-{CONFIG_NAME}"
    tmpj.write_text(json.dumps(meta, indent=1) + "\n")
    os.replace(tmpj, folder / CONFIG_NAME)
    return folder


def load_student(folder, device: torch.device | str = "cpu") -> tuple[StudentEncoder, dict]:
    """The student and its config, its weights verified against the stored checksum."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    folder = Path(folder).expanduser()
    meta = read_student_config(folder)
    wpath = folder / WEIGHTS_NAME
    if not wpath.is_file():
        raise WeightsError(f"vlm.pretrained: {wpath} is missing; distill the student again")
    if file_sha256(wpath) != meta.get("sha256"):
        raise WeightsError(
            f"vlm.pretrained: {wpath} does not match its checksum in config.json (damaged or "
            "truncated); copy the folder again or distill anew"
        )
    model = StudentEncoder(meta["architecture"], int(meta["resolution"]), int(meta["dim"]))
    try:
        state = load_file(str(wpath))
    except (SafetensorError, OSError) as exc:
        raise WeightsError(f"vlm.pretrained: {wpath} cannot be read ({exc})") from None
    model.load_state_dict(state, strict=True)
    model.to(device).eval().requires_grad_(False)
    return model, meta


def teacher_label(meta: dict) -> str:
    t = meta.get("teacher", {})
    if t.get("privileged"):
        return f"DISTILLED from a PRIVILEGED teacher ({t.get('model')}: reads simulator state)"
    return f"DISTILLED from {t.get('model')} ({t.get('pretrained')})"


class StudentEmbedder(ImageEmbedder):
    """Embedder interface (``embed_text``, ``embed_images``, ``device``, ``input_size``) over a
    student folder. Text embeddings are the teacher's, looked up by prompt; a prompt the folder
    does not hold is a one-line error naming it.

    Args:
        folder: The student folder.
        device: ``auto``, ``cpu``, ``cuda``, ...
        precision: As :class:`~rmtl.vlm.embedder.OpenClipEmbedder`.
    """

    random_weights = False
    needs_frames = True
    distilled = True

    def __init__(self, folder, device: str = "auto", precision: str = "auto"):
        from rmtl.vlm.embedder import resolve_device, resolve_dtype

        self.folder = Path(folder).expanduser()
        self.device = resolve_device(device)
        self.autocast_dtype = resolve_dtype(precision, self.device)
        self.model, self.meta = load_student(self.folder, self.device)
        self.model_name = self.meta["architecture"]
        self.pretrained = str(self.folder)
        self.privileged = bool(self.meta["teacher"].get("privileged", False))
        self.label = teacher_label(self.meta)
        emb = np.asarray(self.meta["prompt_embeddings"], dtype=np.float32)
        self._text = dict(zip(self.meta["prompts"], emb))

    @property
    def input_size(self) -> int:
        return int(self.meta["resolution"])

    @torch.no_grad()
    def embed_text(self, prompts: list[str]) -> torch.Tensor:
        missing = [p for p in prompts if p not in self._text]
        if missing:
            raise WeightsError(
                f"vlm.pretrained: the student {self.folder} holds no teacher embedding of "
                f"prompt(s) {missing}; distill it with these prompts (its own: "
                f"{list(self._text)})"
            )
        return torch.tensor(np.stack([self._text[p] for p in prompts]), device=self.device)

    @torch.no_grad()
    def embed_images(self, frames: np.ndarray | torch.Tensor) -> torch.Tensor:
        import contextlib

        t = torch.as_tensor(frames).to(self.device)
        ctx = (
            torch.autocast(device_type=self.device.type, dtype=self.autocast_dtype)
            if self.autocast_dtype is not None
            else contextlib.nullcontext()
        )
        with ctx:
            e = self.model.embed_uint8(t)  # normalised in float32 inside
        return e.float()
