"""The signals that stop a whole job, turned into an exception the code already cleans up after.

`timeout`, Slurm at a time limit, Kubernetes, systemd and a closed terminal send SIGTERM or SIGHUP
to every process of the job, where Ctrl-C sends SIGINT. Python's default action for SIGTERM and
SIGHUP kills the process at once: no ``finally``, no checkpoint, and child processes (env workers,
which ignore these signals so that the learner can save first) are left behind. Inside
:func:`signals_interrupt` all three raise :class:`SignalInterrupt`, a ``KeyboardInterrupt``, so
every ``except KeyboardInterrupt`` / ``finally`` that handles Ctrl-C handles them too.
"""

from __future__ import annotations

import contextlib
import signal
import threading

JOB_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class SignalInterrupt(KeyboardInterrupt):
    """A job signal, raised where the code was; ``str()`` is one line for the user."""


@contextlib.contextmanager
def handlers(handler, signals=JOB_SIGNALS):
    """Within the block, ``handler`` takes ``signals``; the previous handlers come back after it.
    Outside the main thread (a Ray worker thread, a notebook executor) handlers cannot be set:
    the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def signals_interrupt(what: str, exc_type: type[SignalInterrupt] = SignalInterrupt):
    """Within the block, SIGINT/SIGTERM/SIGHUP raise ``exc_type("WHAT: SIGNAME received")``."""

    def stop(signum, frame):
        raise exc_type(f"{what}: {signal.Signals(signum).name} received")

    return handlers(stop)


def signals_as_ctrl_c():
    """Within the block, SIGTERM and SIGHUP do what SIGINT (Ctrl-C) does at that moment: for a
    driver whose Ctrl-C path already stops its work cleanly (Ray Tune installs its own SIGINT
    handler during ``fit``: stop the trials, let them save), the job's other signals take it too.
    Installed after ``ray.init``, whose own SIGTERM handler would exit without that path."""

    def forward(signum, frame):
        h = signal.getsignal(signal.SIGINT)
        if callable(h):
            h(signal.SIGINT, frame)
        else:
            raise SignalInterrupt(f"{signal.Signals(signum).name} received")

    return handlers(forward, (signal.SIGTERM, signal.SIGHUP))


@contextlib.contextmanager
def job_signals_blocked():
    """Start child processes inside this block with SIGTERM and SIGHUP blocked (a signal mask is
    inherited across fork and exec): a local Ray cluster's own processes (GCS, raylet) then
    outlive a signal to the whole job long enough for the driver to stop its trials and let them
    save. ``unblock_job_signals`` undoes it in the processes that must take the signals."""
    mask = {signal.SIGTERM, signal.SIGHUP}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, mask)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def unblock_job_signals() -> None:
    """Take SIGINT/SIGTERM/SIGHUP again in a process started with them blocked."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, set(JOB_SIGNALS))
