"""Recorded episodes for ``rmtl reward-report --recorded DIR``: the format, its reader and writer.

A folder holds one episode per ``NAME.npz`` (or per ``NAME.mp4`` / ``NAME.VIEW.mp4`` videos with
an optional ``NAME.json`` beside them). Fields (``docs/recorded_episodes.md``):

``frames``      ``(T, V, H, W, 3)`` or ``(T, H, W, 3)`` uint8: frame ``t`` shows the state after
                step ``t`` (npz only; videos hold the frames instead)
``views``       ``(V,)`` view names (default ``view0``, ``view1``, ...)
``micro_task``  ``(T,)`` int: the micro-task each frame is scored under (optional with one
                prompt)
``progress``    ``(T,)`` or ``(T, K)`` in [0, 1] (optional: time ``t / T`` on successful
                episodes, OpenGVL's convention)
``success``     bool: successful episodes are the VOC's; failed ones the success/failure pairs
``start``       int: episodes sharing it started from the same state (pairs success with
                failure; default: the i-th successful with the i-th failed, in name order)
``kind``        ``expert`` / ``failed`` / ``reversed`` (rmtl's own writer; default from
                ``success``, and reversed episodes are made from the successful ones)
``dense``, ``feature.<label>``   ``(T,)`` optional per-step references for the figures

:func:`write_episode` writes rmtl's simulated episodes in this format
(``rmtl reward-report --save-episodes DIR``), so the round trip is tested. This module is the
format only; :func:`rmtl.eval.report.recorded_episodes` turns a folder into the report's episodes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rmtl.errors import RmtlError

__all__ = ["load_recorded", "write_episode"]

KINDS = ("expert", "failed", "reversed")


def write_episode(
    path,
    frames: np.ndarray,
    *,
    micro_task=None,
    progress=None,
    success: bool | None = None,
    views=None,
    start: int | None = None,
    kind: str | None = None,
    dense=None,
    features: dict | None = None,
) -> Path:
    """Write one episode as ``path`` (``.npz``, compressed). Returns the path written."""
    path = Path(path).with_suffix(".npz")
    data: dict = {"frames": np.asarray(frames, dtype=np.uint8)}
    for key, v in (("micro_task", micro_task), ("progress", progress), ("dense", dense)):
        if v is not None:
            data[key] = np.asarray(v)
    if views is not None:
        data["views"] = np.asarray(list(views))
    if success is not None:
        data["success"] = np.asarray(bool(success))
    if start is not None:
        data["start"] = np.asarray(int(start))
    if kind is not None:
        data["kind"] = np.asarray(kind)
    for label, v in (features or {}).items():
        data[f"feature.{label}"] = np.asarray(v, dtype=np.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **data)
    return path


def _read_video(path: Path) -> np.ndarray:
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401  (the decoder imageio needs for MP4)
    except ImportError:
        raise RmtlError(
            f"{path}: reading MP4 needs imageio-ffmpeg (pip install 'rmtl[video]')"
        ) from None
    try:
        reader = imageio.get_reader(str(path), format="ffmpeg")
        frames = np.stack([np.asarray(f)[..., :3] for f in reader])
        reader.close()
    except Exception as exc:  # noqa: BLE001 - whatever the decoder says, one line
        why = " ".join(str(exc).split())[:160]
        raise RmtlError(
            f"{path}: the video does not decode ({type(exc).__name__}: {why})"
        ) from None
    return frames.astype(np.uint8)


def _episode_names(folder: Path) -> list[str]:
    names = {p.stem for p in folder.glob("*.npz")}
    names |= {p.name.split(".")[0] for p in folder.glob("*.mp4")}
    return sorted(names)


def _read_one(folder: Path, name: str) -> dict:
    npz = folder / f"{name}.npz"
    meta: dict = {}
    if npz.exists():
        try:
            with np.load(npz, allow_pickle=False) as z:
                meta = {k: z[k] for k in z.files}
        except Exception as exc:  # noqa: BLE001
            raise RmtlError(f"{npz}: not a readable .npz ({type(exc).__name__}: {exc})") from None
    side = folder / f"{name}.json"
    if side.exists():
        try:
            meta.update({k: np.asarray(v) for k, v in json.loads(side.read_text()).items()})
        except (OSError, ValueError) as exc:
            raise RmtlError(f"{side}: not readable JSON ({exc})") from None
    if "frames" not in meta:
        videos = sorted(folder.glob(f"{name}.mp4")) + sorted(folder.glob(f"{name}.*.mp4"))
        if not videos:
            raise RmtlError(f"{npz}: no frames (an .npz needs a 'frames' array)")
        per_view = [_read_video(v) for v in videos]
        shapes = {f.shape for f in per_view}
        if len(shapes) > 1:
            raise RmtlError(
                f"episode {name}: its views have different sizes or lengths {sorted(shapes)}"
            )
        meta["frames"] = np.stack(per_view, axis=1)
        names = [v.name[len(name) + 1 : -4] or "view0" for v in videos]
        meta.setdefault("views", np.asarray(names))
    return meta


def _check(name: str, meta: dict, K: int) -> dict:
    f = np.asarray(meta["frames"])
    if f.ndim == 4:
        f = f[:, None]
    if f.ndim != 5 or f.shape[-1] != 3 or f.dtype != np.uint8 or len(f) == 0:
        raise RmtlError(
            f"episode {name}: frames must be (T, V, H, W, 3) or (T, H, W, 3) uint8, got "
            f"{tuple(np.shape(meta['frames']))} {np.asarray(meta['frames']).dtype}"
        )
    T, V = f.shape[:2]
    views = [str(v) for v in np.asarray(meta.get("views", [f"view{v}" for v in range(V)]))]
    if len(views) != V:
        raise RmtlError(f"episode {name}: {len(views)} view names for {V} views")
    out = {"name": name, "frames": f, "views": views, "T": T}
    if "micro_task" in meta:
        m = np.asarray(meta["micro_task"]).astype(np.int64).reshape(-1)
        if len(m) != T:
            raise RmtlError(f"episode {name}: {len(m)} micro_task labels for {T} frames")
        if m.min() < 0 or m.max() >= K:
            raise RmtlError(f"episode {name}: micro_task labels outside [0, {K})")
        out["micro_task"] = m
    if "progress" in meta:
        p = np.asarray(meta["progress"], dtype=np.float64)
        if p.ndim == 1:
            p = np.repeat(p[:, None], K, axis=1)
        if p.shape != (T, K):
            raise RmtlError(f"episode {name}: progress {p.shape}, expected ({T},) or ({T}, {K})")
        out["progress"] = p
    for key in ("dense",):
        if key in meta:
            v = np.asarray(meta[key], dtype=np.float64).reshape(-1)
            if len(v) != T:
                raise RmtlError(f"episode {name}: {len(v)} {key} values for {T} frames")
            out[key] = v
    out["features"] = {
        k[len("feature.") :]: np.asarray(v, dtype=np.float64)
        for k, v in meta.items()
        if k.startswith("feature.")
    }
    kind = str(meta["kind"]) if "kind" in meta else None
    if kind is not None and kind not in KINDS:
        raise RmtlError(f"episode {name}: kind {kind!r}, expected one of {KINDS}")
    success = bool(meta["success"]) if "success" in meta else None
    if kind is None:
        if success is None:
            raise RmtlError(f"episode {name}: say whether it succeeded (success: true/false)")
        kind = "expert" if success else "failed"
    out["kind"] = kind
    out["success"] = success if success is not None else kind == "expert"
    out["start"] = int(meta["start"]) if "start" in meta else None
    return out


def load_recorded(folder, K: int) -> list[dict]:
    """Read and check every episode of ``folder`` (one-line :class:`RmtlError` on bad input)."""
    folder = Path(folder).expanduser()
    if not folder.is_dir():
        raise RmtlError(f"--recorded {folder}: not a folder")
    names = _episode_names(folder)
    if not names:
        raise RmtlError(f"--recorded {folder}: no episodes (NAME.npz or NAME.mp4 files)")
    eps = [_check(n, _read_one(folder, n), K) for n in names]
    views = {tuple(e["views"]) for e in eps}
    if len(views) > 1:
        raise RmtlError(f"--recorded {folder}: the episodes have different views {sorted(views)}")
    sizes = {e["frames"].shape[2:] for e in eps}
    if len(sizes) > 1:
        raise RmtlError(f"--recorded {folder}: frames of different sizes {sorted(sizes)}")
    if not any(e["kind"] == "expert" for e in eps):
        raise RmtlError(f"--recorded {folder}: no successful episode (the VOC needs some)")
    return eps
