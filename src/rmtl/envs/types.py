"""The data an env exchanges with a task spec: now :mod:`rmtl.tasks.vocab` (the task vocabulary
lives with the tasks). This alias keeps old imports working, and the env workers of runs started
before the move, which unpickle these types by this module's name."""

from rmtl.tasks.vocab import StartState, StepContext, VisualEdits

__all__ = ["StartState", "StepContext", "VisualEdits"]
