"""``rmtl render``: the task's views of one reset, or an animation of one episode."""

from __future__ import annotations

import numpy as np


def label_views(frames: np.ndarray, names: list[str], title: str | None = None) -> np.ndarray:
    """Tile ``(V, H, W, 3)`` frames in a row with the camera names drawn on them."""
    from PIL import Image, ImageDraw

    tiles = []
    for f, name in zip(frames, names):
        im = Image.fromarray(f)
        d = ImageDraw.Draw(im)
        d.rectangle([0, 0, 8 + 7 * len(name), 14], fill=(0, 0, 0))
        d.text((4, 2), name, fill=(255, 255, 255))
        tiles.append(np.asarray(im))
    row = np.concatenate(tiles, axis=1)
    if title:
        im = Image.new("RGB", (row.shape[1], 18), (30, 30, 30))
        ImageDraw.Draw(im).text((4, 3), title, fill=(255, 255, 255))
        row = np.concatenate([np.asarray(im), row], axis=0)
    return row
