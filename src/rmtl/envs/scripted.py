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
    grasp, lift)."""

    def __init__(self):
        self.reset()

    def reset(self):
        self.phase = 0
        self._closed_steps = 0

    def __call__(self, obs: dict) -> np.ndarray:
        s = obs["observation"]
        obj = s[OBJECT_POS]
        grip = obj - s[OBJECT_REL_POS]
        a = np.zeros(4)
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
        return np.clip(a, -1.0, 1.0)
