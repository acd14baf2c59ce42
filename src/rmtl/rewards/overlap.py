"""Overlapped scoring as its own object: the background scorer thread, the steps in flight, the
order they finish in, and the final rewards handed out once (``vlm.overlap: true``).

:class:`~rmtl.rewards.vec_reward.VecRewardWrapper` gathers a step, hands it here and returns
placeholder rewards; :class:`OverlappedScorer` scores it on one background thread and *finishes*
steps (the wrapper's shaping, ``info`` and listeners: ``finish(step, raw, extras)``) strictly in
step order -- the synchronous path's order -- holding at most ``depth`` steps in flight.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor

import numpy as np


class OverlappedScorer:
    """Scores steps on a background thread and finishes them in step order.

    Args:
        score: ``score(batch) -> (raw, extras)``, run on the scorer thread.
        finish: ``finish(step, raw, extras) -> rewards``, run on the caller's thread, once per
            step, in step order.
        depth: Steps in flight at most.
    """

    def __init__(self, score: Callable, finish: Callable, depth: int = 2):
        self._score = score
        self._finish = finish
        self.depth = max(1, int(depth))
        self._pool: ThreadPoolExecutor | None = ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="rmtl-scorer"
        )
        self._pending: deque = deque()  # steps submitted, not yet finished (oldest first)
        self._finals: dict[int, np.ndarray] = {}  # step id -> final rewards, handed out once
        self.wait_seconds = 0.0  # caller time spent waiting for scores
        self.deferred_steps = 0  # steps returned while their score was still running

    def submit(self, step) -> None:
        """Start scoring ``step`` (it has ``step_id`` and ``batch``); finish what is scored
        already and never hold more than ``depth`` steps."""
        step.future = self._pool.submit(self._score, step.batch)
        self._pending.append(step)
        while self._pending and (len(self._pending) > self.depth or self._pending[0].future.done()):
            self._finish_oldest()
        if self._pending and self._pending[-1] is step:
            self.deferred_steps += 1  # returned before its score was in: the overlap at work

    def _finish_oldest(self) -> None:
        step = self._pending.popleft()
        t0 = time.perf_counter()
        try:
            raw, extras = step.future.result()
        except Exception as exc:  # noqa: BLE001 - whatever the model raised, on its own thread
            from rmtl.errors import ScorerError

            why = " ".join(str(exc).split())[:200] or type(exc).__name__
            raise ScorerError(
                f"the background VLM scorer failed ({type(exc).__name__}: {why})"
            ) from exc
        self.wait_seconds += time.perf_counter() - t0
        self._finals[step.step_id] = self._finish(step, raw, extras)

    def drain(self) -> None:
        """Finish every step in flight, in step order."""
        while self._pending:
            self._finish_oldest()

    def final_rewards(self, step_ids: Iterable[int]) -> np.ndarray:
        """The final ``(len(step_ids), n_envs)`` rewards of finished steps (each is handed out
        once, and older ones are dropped: an interrupted rollout's)."""
        self.drain()
        out = np.stack([self._finals.pop(int(s)) for s in step_ids])
        self._finals.clear()
        return out

    def close(self) -> None:
        """Stop the thread; what is in flight is dropped (closing: no checkpoint follows)."""
        if self._pool is not None:
            self._pending.clear()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
