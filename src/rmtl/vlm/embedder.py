"""The frozen open_clip embedder: uint8 frames -> l2-normalised image embeddings.

This is the only module that imports open_clip. Weights may be

* a built-in architecture with a pretrained tag (default ``PE-Core-bigG-14-448`` / ``meta``),
  fetched from the model hub on first use and cached by huggingface_hub;
* an ``hf-hub:org/repo`` name;
* a local weights file (``.bin``, ``.pt``, ``.safetensors``) or an open_clip model directory
  (``local-dir:`` layout, or a folder holding one weights file) given as ``pretrained``;
* ``None``: random weights (tests and the offline smoke preset; the reward is then meaningless).

Without network access and without cached/local weights, loading stops at once with a one-line
:class:`~rmtl.errors.WeightsError` saying how to point the config at local weights.

Preprocessing follows the model's own *pretrained* preprocess config (PE-Core: mean = std = 0.5,
bilinear, squash; OpenAI CLIP: its mean/std, bicubic, shortest-side resize + centre crop), applied
in torch to ``(N, H, W, 3)`` uint8 batches on the model's device, never through PIL. Frames
rendered at the model's input size skip the resize entirely.
"""

from __future__ import annotations

import contextlib
import os
import socket
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from rmtl.errors import WeightsError
from rmtl.vlm.protocols import ImageEmbedder

HF_HUB_PREFIX = "hf-hub:"
_WEIGHT_NAMES = ("open_clip_model.safetensors", "open_clip_pytorch_model.bin")


@dataclass(frozen=True)
class Preprocess:
    """The image preprocessing of one model (from its pretrained config)."""

    size: int
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    interpolation: str  # "bilinear" | "bicubic"
    resize_mode: str  # "squash" | "shortest" | "longest"
    fill_color: int = 0


def preprocess_frames(frames: torch.Tensor, pp: Preprocess) -> torch.Tensor:
    """uint8 ``(N, H, W, 3)`` -> normalised float ``(N, 3, S, S)``, matching open_clip's PIL path.

    Antialiased torch resizing reproduces PIL's filters to within rounding (tested to 1e-2 per
    pixel, in normalised units, against ``open_clip``'s own transform).
    """
    if frames.dtype != torch.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(
            f"expected uint8 (N, H, W, 3) frames, got {tuple(frames.shape)} {frames.dtype}"
        )
    x = frames.permute(0, 3, 1, 2).float().div_(255.0)
    h, w = x.shape[-2:]
    S = pp.size
    mode = "bicubic" if pp.interpolation == "bicubic" else "bilinear"

    def interp(t, size):
        out = F.interpolate(t, size=size, mode=mode, antialias=True, align_corners=False)
        # PIL keeps uint8 between its passes: round like it does so both paths agree.
        return out.clamp_(0, 1).mul_(255).round_().div_(255)

    def resize(t, size):
        # PIL resamples separably, horizontal pass first, rounding to uint8 after each pass; a
        # single 2-D float pass differs by several levels at edges with the bicubic filter.
        nh, nw = size
        if t.shape[-1] != nw:
            t = interp(t, (t.shape[-2], nw))
        if t.shape[-2] != nh:
            t = interp(t, (nh, nw))
        return t

    if pp.resize_mode == "squash":
        x = resize(x, (S, S))
    elif pp.resize_mode == "shortest":
        # torchvision's Resize(int): the short side becomes S, the long side int(S * long / short).
        if h <= w:
            nh, nw = S, int(S * w / h)
        else:
            nh, nw = int(S * h / w), S
        x = resize(x, (nh, nw))
        top, left = int(round((nh - S) / 2.0)), int(round((nw - S) / 2.0))
        x = x[..., top : top + S, left : left + S]
    elif pp.resize_mode == "longest":
        ratio = max(h / S, w / S)  # open_clip's ResizeKeepRatio(longest=1)
        nh, nw = round(h / ratio), round(w / ratio)
        x = resize(x, (nh, nw))
        pad_h, pad_w = S - nh, S - nw
        x = F.pad(
            x,
            (pad_w // 2, pad_w - pad_w // 2, pad_h // 2, pad_h - pad_h // 2),
            value=pp.fill_color / 255.0,
        )
    else:
        raise ValueError(f"unknown resize_mode {pp.resize_mode!r}")
    mean = torch.tensor(pp.mean, device=x.device).view(1, 3, 1, 1)
    std = torch.tensor(pp.std, device=x.device).view(1, 3, 1, 1)
    return (x - mean) / std


def resolve_device(device: str) -> torch.device:
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise WeightsError(f"vlm.device={device}: CUDA is not available here; use vlm.device=cpu")
    return dev


def resolve_dtype(precision: str, device: torch.device) -> torch.dtype | None:
    """Autocast dtype, or None for plain fp32."""
    if precision == "fp32" or (precision == "auto" and device.type != "cuda"):
        return None
    if precision == "auto":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    if device.type != "cuda":
        if precision == "bf16":
            return torch.bfloat16
        raise WeightsError("vlm.precision=fp16 needs a CUDA device; use fp32 or bf16 on the CPU")
    return {"bf16": torch.bfloat16, "fp16": torch.float16}[precision]


def _hub_reachable(timeout: float = 3.0) -> bool:
    endpoint = os.environ.get("HF_ENDPOINT", "https://huggingface.co")
    host = endpoint.split("://", 1)[-1].split("/", 1)[0].split(":", 1)[0]
    if os.environ.get("HF_HUB_OFFLINE", "0") not in ("0", "", "false", "False"):
        return False
    try:
        with socket.create_connection((host, 443), timeout=timeout):
            return True
    except OSError:
        return False


def _cached_hub_file(repo_id: str) -> str | None:
    try:
        from huggingface_hub import hf_hub_download
    except ImportError:  # pragma: no cover - open_clip depends on it
        return None
    for name in _WEIGHT_NAMES:
        with contextlib.suppress(Exception):
            return hf_hub_download(repo_id=repo_id, filename=name, local_files_only=True)
    return None


def _find_weights_in_dir(path: Path) -> Path | None:
    for name in (*_WEIGHT_NAMES, "open_clip_pytorch_model.pt"):
        if (path / name).is_file():
            return path / name
    files = [p for p in path.iterdir() if p.suffix in (".bin", ".pt", ".pth", ".safetensors")]
    return files[0] if len(files) == 1 else None


def _how_to_fix(model: str) -> str:
    # an hf-hub: name is already org/repo; a built-in PE-Core name lives under timm/
    repo = model[len(HF_HUB_PREFIX) :] if model.startswith(HF_HUB_PREFIX) else f"timm/{model}"
    return (
        f"download the weights where there is internet (e.g. hf download "
        f"{repo}) and set vlm.pretrained=/path/to/weights "
        "(a file or folder), or copy the huggingface cache here and set HF_HUB_CACHE"
    )


def load_open_clip(
    model_name: str,
    pretrained: str | None,
    device: torch.device,
    image_size: int | None = None,
):
    """Build an open_clip model + tokenizer + :class:`Preprocess`, frozen and in eval mode.

    Raises:
        WeightsError: unknown model, missing local file, or weights that cannot be fetched.
    """
    import open_clip
    from open_clip.pretrained import get_pretrained_cfg, list_pretrained_tags_by_model

    is_hub = model_name.startswith(HF_HUB_PREFIX)
    if not is_hub and model_name not in open_clip.list_models():
        raise WeightsError(
            f"vlm.model: unknown open_clip model '{model_name}'; try one of "
            "PE-Core-T-16-384, PE-Core-S-16-384, PE-Core-B-16, PE-Core-L-14-336, "
            "PE-Core-bigG-14-448, ViT-B-32 (open_clip.list_models() has them all), or hf-hub:org/repo"
        )
    # The preprocess config of the model's pretrained weights, even when loading a local file or
    # random weights: a PE-Core model must always see PE-Core preprocessing.
    tag_cfg: dict = {}
    if not is_hub:
        tags = list_pretrained_tags_by_model(model_name)
        tag = pretrained if pretrained in tags else (tags[0] if tags else None)
        tag_cfg = get_pretrained_cfg(model_name, tag) if tag else {}
    force_pp = {
        k: tag_cfg[k] for k in ("mean", "std", "interpolation", "resize_mode") if k in tag_cfg
    }

    load_arg: str | None = pretrained
    if is_hub:
        repo = model_name[len(HF_HUB_PREFIX) :]
        if _cached_hub_file(repo) is None and not _hub_reachable():
            raise WeightsError(
                f"cannot fetch VLM '{model_name}': the model hub is unreachable and it is not "
                f"cached; {_how_to_fix(model_name)}"
            )
        load_arg = None
    elif pretrained is not None:
        p = Path(pretrained).expanduser()
        if pretrained in list_pretrained_tags_by_model(model_name):
            # hf_hub is "org/repo/" (default file name) or "org/repo/file".
            hub = tag_cfg.get("hf_hub") or ""
            repo = "/".join(hub.split("/")[:2])
            cached = _cached_hub_file(repo) if repo else None
            if cached:
                load_arg = cached
            elif not _hub_reachable():
                raise WeightsError(
                    f"cannot fetch VLM weights {model_name} (pretrained='{pretrained}'): the model "
                    f"hub is unreachable and they are not cached; {_how_to_fix(model_name)}"
                )
        elif p.is_dir():
            found = _find_weights_in_dir(p)
            if found is None:
                raise WeightsError(
                    f"vlm.pretrained: no open_clip weights file found in folder {p} "
                    f"(looked for {', '.join(_WEIGHT_NAMES)} or a single .bin/.pt/.safetensors)"
                )
            load_arg = str(found)
        elif p.is_file():
            load_arg = str(p)
        else:
            tags = list_pretrained_tags_by_model(model_name)
            raise WeightsError(
                f"vlm.pretrained: '{pretrained}' is neither a file, a folder, nor a tag of "
                f"{model_name} (tags: {', '.join(tags) or 'none'})"
            )
    kwargs = {}
    if image_size is not None:
        kwargs["force_image_size"] = image_size
    try:
        model = open_clip.create_model(
            model_name,
            pretrained=load_arg,
            device=device,
            force_preprocess_cfg=force_pp or None,
            **kwargs,
        )
    except WeightsError:
        raise
    except Exception as exc:  # noqa: BLE001 - open_clip raises many kinds; all mean "no weights"
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise WeightsError(
            f"could not load VLM {model_name} (pretrained={pretrained!r}): {reason[:300]}; "
            f"{_how_to_fix(model_name)}"
        ) from exc
    model.eval().requires_grad_(False)
    tokenizer = open_clip.get_tokenizer(model_name)
    cfg = model.visual.preprocess_cfg
    size = cfg["size"]
    size = size[0] if isinstance(size, (tuple, list)) else size
    pp = Preprocess(
        size=int(size),
        mean=tuple(cfg["mean"]),
        std=tuple(cfg["std"]),
        interpolation=cfg.get("interpolation", "bicubic"),
        resize_mode=cfg.get("resize_mode", "shortest"),
        fill_color=int(cfg.get("fill_color", 0)),
    )
    return model, tokenizer, pp


class OpenClipEmbedder(ImageEmbedder):
    """Frozen image/text encoder with torch-side preprocessing.

    Args:
        model_name: open_clip architecture or ``hf-hub:`` name.
        pretrained: Tag, local path, or None (random weights).
        device: ``auto``, ``cpu``, ``cuda``, ``cuda:N``.
        precision: ``auto``, ``fp32``, ``bf16``, ``fp16``.
        image_size: Override the model's input size.
    """

    def __init__(
        self,
        model_name: str = "PE-Core-bigG-14-448",
        pretrained: str | None = "meta",
        device: str = "auto",
        precision: str = "auto",
        image_size: int | None = None,
    ):
        self.model_name = model_name
        self.pretrained = pretrained
        self.device = resolve_device(device)
        self.autocast_dtype = resolve_dtype(precision, self.device)
        self.model, self.tokenizer, self.preprocess = load_open_clip(
            model_name, pretrained, self.device, image_size
        )

    @property
    def input_size(self) -> int:
        return self.preprocess.size

    @property
    def random_weights(self) -> bool:
        return self.pretrained is None

    def _to_device(self, t: torch.Tensor) -> torch.Tensor:
        """uint8 frames to the model's device; to a GPU through one reused pinned buffer
        (uint8 -> pinned -> device, asynchronous), never as floats."""
        if t.device == self.device:
            return t
        if self.device.type != "cuda" or t.device.type != "cpu":
            return t.to(self.device)
        n = t.numel()
        buf = getattr(self, "_pinned", None)
        if buf is None or buf.numel() < n:
            buf = self._pinned = torch.empty(n, dtype=torch.uint8, pin_memory=True)
            self._copied = None
        if self._copied is not None:
            self._copied.synchronize()  # the previous batch has left the buffer
        staged = buf[:n].view(t.shape)
        staged.copy_(t)
        out = staged.to(self.device, non_blocking=True)
        self._copied = torch.cuda.Event()
        self._copied.record()
        return out

    def _autocast(self):
        if self.autocast_dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(device_type=self.device.type, dtype=self.autocast_dtype)

    @torch.no_grad()
    def embed_text(self, prompts: list[str]) -> torch.Tensor:
        """``(P, D)`` float32 l2-normalised text embeddings."""
        tokens = self.tokenizer(prompts).to(self.device)
        with self._autocast():
            e = self.model.encode_text(tokens)
        return F.normalize(e.float(), dim=-1)

    @torch.no_grad()
    def embed_images(self, frames: np.ndarray | torch.Tensor) -> torch.Tensor:
        """uint8 ``(N, H, W, 3)`` -> ``(N, D)`` float32 l2-normalised image embeddings."""
        t = self._to_device(torch.as_tensor(frames))
        x = preprocess_frames(t, self.preprocess)  # resize + normalise on the model's device
        with self._autocast():
            e = self.model.encode_image(x)
        return F.normalize(e.float(), dim=-1)
