"""A hand-written pick controller: approach, align, grasp, lift (for demos, tests and analysis).

It reads the privileged state and is deliberately simple; its phases are known at every step,
which makes it the reference trajectory for reward-quality measurements.
"""

from __future__ import annotations

import numpy as np

from rmtl.phases.rule import FINGERS, OBJECT_POS, OBJECT_REL_POS

HOVER = 0.05  # approach target above the cube centre
GAIN = 10.0  # action = GAIN * position error, clipped to [-1, 1] (action 1 = 5 cm)


class ScriptedPicker:
    """Stateful scripted policy; ``phase`` tells which stage it is in (0..3 = approach, align,
    grasp, lift).

    Args:
        offset: Aim the align/grasp stages this far (metres, world frame) from the cube centre: a
            picker that closes its fingers beside the cube (a failed episode for the reward report).
        drop_after: Open the fingers after this many lift steps (a picker that drops the cube).
    """

    def __init__(self, offset=(0.0, 0.0, 0.0), drop_after: int | None = None):
        self.offset = np.asarray(offset, dtype=np.float64)
        self.drop_after = drop_after
        self.reset()

    def reset(self):
        self.phase = 0
        self._closed_steps = 0
        self._lift_steps = 0

    def __call__(self, obs: dict) -> np.ndarray:
        s = obs["observation"]
        obj = s[OBJECT_POS]
        grip = obj - s[OBJECT_REL_POS]
        a = np.zeros(4)
        obj = obj + self.offset
        if self.phase == 0:
            err = obj + [0, 0, HOVER] - grip
            a[:3] = GAIN * err
            a[3] = 1.0
            if np.linalg.norm(err) < 0.01:
                self.phase = 1
        if self.phase == 1:
            err = obj - grip
            a[:3] = GAIN * err
            a[3] = 1.0
            if np.linalg.norm(err) < 0.008:
                self.phase = 2
        if self.phase == 2:
            a[:3] = GAIN * (obj - grip)
            a[3] = -1.0
            self._closed_steps += 1
            if self._closed_steps >= 3 or s[FINGERS].sum() < 0.052:
                self.phase = 3
        if self.phase == 3:
            a[:3] = [0.0, 0.0, 0.6]
            a[:2] = GAIN * (obj - grip)[:2]
            a[3] = -1.0
            self._lift_steps += 1
            if self.drop_after is not None and self._lift_steps > self.drop_after:
                a[:2] = 0.0
                a[3] = 1.0  # let go
        return np.clip(a, -1.0, 1.0)


# Perturbed pickers for failed episodes (reward report): miss the cube beside it, or drop it.
FAILURES = {
    "miss": {"offset": (0.0, 0.045, 0.0)},
    "drop": {"drop_after": 0},
}


def make_picker(kind: str = "expert") -> ScriptedPicker:
    """``expert`` or one of :data:`FAILURES`."""
    if kind == "expert":
        return ScriptedPicker()
    if kind not in FAILURES:
        raise ValueError(f"unknown picker {kind!r}; expected expert or one of {sorted(FAILURES)}")
    return ScriptedPicker(**FAILURES[kind])
