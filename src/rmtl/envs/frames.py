"""Frames without pickles: one shared-memory ring of uint8 frames for a whole vec env.

With a :class:`~stable_baselines3.common.vec_env.SubprocVecEnv`, every object in ``info`` is
pickled through the worker's pipe and unpickled in the learner: at paper settings (16 envs x 6
views x 448 px) that is 57.8 MB per vec-step, copied twice. A :class:`FrameRing` is one
shared-memory array ``(slots, n_envs, V, H, W, 3)``; env ``i`` renders straight into
``ring[slot, i]`` (:class:`RingWriter`, handed to the env worker) and puts only the slot index in
``info["rmtl/frame_slot"]``. A step's frames for all envs are then ``ring[slot]`` -- one
contiguous view in the learner, no copy, ready for the VLM.

Slots are used in order, one per env step (every env of a vec env steps together, so all envs
name the same slot). The reader must be done with a slot before the workers come round to it
again: :class:`~rmtl.rewards.vec_reward.VecRewardWrapper` holds at most ``slots - 2`` steps in
flight (its overlapped scorer's depth), and a synchronous reader is done within the step.
Terminal frames stay the terminal step's: the env renders inside ``step``, before the vec env's
auto-reset, and a reset renders nothing.

The array lives in a file under ``/dev/shm`` (POSIX shared memory; the system temp folder where
there is none), made by the learner; each env maps it when it is built, and the learner then
removes the file (:meth:`FrameRing.seal`): the memory lives exactly as long as the processes that
map it, even when a run is killed.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


def _shm_dir() -> str | None:
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


@dataclass
class RingWriter:
    """Env ``index``'s side of a :class:`FrameRing` (picklable: it maps the file on first use)."""

    path: str
    shape: tuple[int, ...]  # (slots, n_envs, V, H, W, 3)
    index: int
    step: int = 0
    _array: np.ndarray | None = field(default=None, repr=False, compare=False)

    def __getstate__(self):
        d = dict(self.__dict__)
        d["_array"] = None
        return d

    @property
    def slots(self) -> int:
        return int(self.shape[0])

    def open(self) -> None:
        """Map the ring (the env does it when it is built, so the learner can then unlink the
        file: :meth:`FrameRing.seal`)."""
        if self._array is None:
            self._array = np.memmap(self.path, dtype=np.uint8, mode="r+", shape=self.shape)

    def next_view(self) -> tuple[int, np.ndarray]:
        """The slot of this env's next step and its ``(V, H, W, 3)`` view to render into."""
        self.open()
        slot = self.step % self.slots
        self.step += 1
        return slot, self._array[slot, self.index]


class FrameRing:
    """The learner's side: creates the shared array, hands out writers, reads steps.

    Args:
        n_envs: Envs of the vec env.
        views: Views per env.
        height: Frame height.
        width: Frame width.
        slots: Steps the ring holds (at least 2).
    """

    def __init__(self, n_envs: int, views: int, height: int, width: int, slots: int = 4):
        if slots < 2:
            raise ValueError("a frame ring needs at least 2 slots")
        self.shape = (int(slots), int(n_envs), int(views), int(height), int(width), 3)
        fd, path = tempfile.mkstemp(prefix=f"rmtl-frames-{uuid.uuid4().hex[:8]}-", dir=_shm_dir())
        os.close(fd)
        self.path = path
        self.array = np.memmap(path, dtype=np.uint8, mode="w+", shape=self.shape)
        self._closed = False

    @property
    def slots(self) -> int:
        return self.shape[0]

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape))

    def writer(self, index: int) -> RingWriter:
        return RingWriter(self.path, self.shape, int(index))

    def read(self, slots) -> np.ndarray:
        """Frames ``(n_envs, V, H, W, 3)`` of one step, given each env's slot: a view of the ring
        when all envs name one slot (they do: they step together), else a copy."""
        slots = np.asarray(slots, dtype=np.int64)
        if (slots == slots[0]).all():
            return self.array[int(slots[0])]
        return self.array[slots, np.arange(len(slots))]

    def seal(self) -> None:
        """Remove the file once every env has mapped it: the mappings stay valid, and a run that
        is killed (SIGKILL, OOM) leaves nothing in ``/dev/shm``."""
        Path(self.path).unlink(missing_ok=True)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.array = None
        Path(self.path).unlink(missing_ok=True)

    def __del__(self):
        with contextlib.suppress(Exception):  # interpreter shutdown
            self.close()
