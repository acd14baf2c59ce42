"""The scalar reverse curriculum (docs/method.md, "Reverse curriculum").

Difficulty ``d`` in [0, 1] moves a task's start states from its easiest (0; for the lift task the
gripper just above the cube) to the full random draw (1); each task says what d means and gives
its default stages. The learner owns one :class:`Curriculum` for all parallel envs; the
envs only hold the current stage's ``[d_min, d_max]`` range and are told when it changes (see
``rmtl.train.callbacks.CurriculumCallback``). Gating is a pure function of the outcomes played at
the current stage, so it can be tested against hand-worked sequences.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

from rmtl.tasks.vocab import CurriculumStage  # (re-exported: the old name)


def should_advance(stage: CurriculumStage, outcomes: Sequence[bool], window: int) -> bool:
    """Whether a stage is passed, given the outcomes of the episodes played at it (oldest first).

    Advance when at least ``stage.min_episodes`` episodes were played at this stage and the success
    rate over the last ``window`` of them is at least ``stage.threshold``. An ungated stage
    (``threshold is None``) never advances. With no episodes there is nothing to judge.
    """
    if stage.threshold is None or len(outcomes) == 0:
        return False
    if len(outcomes) < stage.min_episodes:
        return False
    recent = list(outcomes)[-window:]
    return sum(bool(o) for o in recent) / len(recent) >= stage.threshold


class Curriculum:
    """Curriculum state shared by all envs of one learner.

    Args:
        stages: The levels, easiest first.
        window: Rolling window (episodes) for the success rate.
        enabled: If False, training starts and stays at the last stage (the no-curriculum
            ablation: the full random draw from the start).
    """

    def __init__(
        self,
        stages: Sequence[CurriculumStage],
        window: int = 100,
        enabled: bool = True,
    ):
        if not stages:
            raise ValueError("a curriculum needs at least one stage")
        if window < 1:
            raise ValueError("window must be >= 1")
        self.stages = tuple(stages)
        self.window = int(window)
        self.enabled = bool(enabled)
        self.reset()

    def reset(self) -> None:
        self.stage_index = 0 if self.enabled else len(self.stages) - 1
        self._outcomes: deque[bool] = deque(maxlen=max(self.window, self._max_min_episodes()))
        self.episodes_at_stage = 0
        self.episodes_total = 0
        # (stage_index, env_steps_when_entered) for the progression figure.
        self.history: list[tuple[int, int]] = [(self.stage_index, 0)]

    def _max_min_episodes(self) -> int:
        return max(s.min_episodes for s in self.stages)

    @property
    def stage(self) -> CurriculumStage:
        return self.stages[self.stage_index]

    @property
    def d_range(self) -> tuple[float, float]:
        return self.stage.d_min, self.stage.d_max

    @property
    def rolling_success(self) -> float:
        """Success rate over the last ``window`` episodes at the current stage (nan if none)."""
        recent = list(self._outcomes)[-self.window :]
        return sum(recent) / len(recent) if recent else float("nan")

    def record(self, success: bool, episode_stage: int, env_steps: int = 0) -> bool:
        """Record one finished episode; returns True if the stage advanced.

        Episodes that started at an earlier stage (still running when the stage advanced) are
        counted in ``episodes_total`` but not toward the current stage's gate.
        """
        self.episodes_total += 1
        if episode_stage != self.stage_index:
            return False
        self._outcomes.append(bool(success))
        self.episodes_at_stage += 1
        if self.stage_index + 1 < len(self.stages) and should_advance(
            self.stage, list(self._outcomes), self.window
        ):
            self.stage_index += 1
            self._outcomes.clear()
            self.episodes_at_stage = 0
            self.history.append((self.stage_index, int(env_steps)))
            return True
        return False

    def state_dict(self) -> dict:
        """Everything needed to continue exactly where this curriculum is."""
        return {
            "stage_index": self.stage_index,
            "outcomes": list(self._outcomes),
            "episodes_at_stage": self.episodes_at_stage,
            "episodes_total": self.episodes_total,
            "history": [list(h) for h in self.history],
            "enabled": self.enabled,
            "window": self.window,
            "stages": [s.__dict__ for s in self.stages],
        }

    def load_state_dict(self, state: dict) -> None:
        stages = tuple(CurriculumStage(**s) for s in state["stages"])
        if stages != self.stages or state["window"] != self.window:
            raise ValueError(
                "checkpointed curriculum stages/window differ from the configured ones"
            )
        self.enabled = bool(state["enabled"])
        self.stage_index = int(state["stage_index"])
        self._outcomes = deque((bool(o) for o in state["outcomes"]), maxlen=self._outcomes.maxlen)
        self.episodes_at_stage = int(state["episodes_at_stage"])
        self.episodes_total = int(state["episodes_total"])
        self.history = [tuple(h) for h in state["history"]]


def sync_envs(venv, curriculum: Curriculum) -> None:
    """Tell every env (in this process or a subprocess) the learner's current stage.

    Called whenever the stage changes and after a resume; resets after this draw from the new
    range. ``venv`` is any SB3 VecEnv (wrappers forward ``env_method``).
    """
    d_min, d_max = curriculum.d_range
    venv.env_method("set_difficulty_range", d_min, d_max, curriculum.stage_index)
