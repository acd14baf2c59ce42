"""Factories for single and vectorised task envs (the task spec is passed in)."""

from __future__ import annotations

import functools
from collections.abc import Sequence

from rmtl.envs.cameras import CameraSpec


def make_env(
    task,
    cameras: Sequence[CameraSpec | str] = (),
    resolution: int = 224,
    visual_domain: bool = True,
    phases: bool = True,
    difficulty_range: tuple[float, float] = (1.0, 1.0),
    max_episode_steps: int | None = None,
    seed: int | None = None,
    frame_sink=None,
):
    """One env of ``task`` (a :class:`~rmtl.tasks.base.TaskSpec`): an instance of the task's env
    class (``task.env``, a :class:`~rmtl.envs.task_env.TaskEnv`), reset once with ``seed`` if
    given."""
    env_class = task_env_class(task)
    env = env_class(
        task,
        cameras=cameras,
        width=resolution,
        visual_domain=visual_domain,
        phases=phases,
        difficulty_range=difficulty_range,
        max_episode_steps=max_episode_steps,
        frame_sink=frame_sink,
    )
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def task_env_class(task):
    """The class ``task.env`` names; one line if it does not import or is no ``TaskEnv``."""
    from rmtl.envs.task_env import TaskEnv, import_class
    from rmtl.errors import RmtlError

    try:
        cls = import_class(task.env)
    except (ImportError, AttributeError) as exc:
        raise RmtlError(f"task {task.name}: env {task.env!r} does not import: {exc}") from None
    if not (isinstance(cls, type) and issubclass(cls, TaskEnv)):
        raise RmtlError(
            f"task {task.name}: env {task.env!r} is not an rmtl.envs.task_env.TaskEnv subclass"
        )
    return cls


def _env_fn(kwargs: dict, worker: bool):
    if worker:
        # Ctrl-C, `timeout`, Slurm, Kubernetes, systemd and a closed terminal signal the whole
        # process group; the learner handles it (checkpoint, then close the workers). A worker
        # dying on it first would take the episodes in flight, and the checkpoint, with it. A
        # worker whose learner is gone still ends: its pipe breaks (EOFError ends SB3's loop).
        import signal

        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(s, signal.SIG_IGN)
    if callable(kwargs.get("task")):  # a loader of a task the worker must import itself
        kwargs = {**kwargs, "task": kwargs["task"]()}
    # Seeds are applied by VecEnv.seed() at the first reset.
    return make_env(**kwargs)


def uses_subprocesses(kind: str, n_envs: int) -> bool:
    """Whether :func:`make_vec_env` runs the envs in worker processes."""
    return kind == "subproc" or (kind == "auto" and n_envs > 1)


def make_vec_env(
    n_envs: int,
    seed: int,
    kind: str = "auto",
    frame_ring=None,
    **env_kwargs,
):
    """``n_envs`` envs seeded ``seed, seed + 1, ...`` in a SubprocVecEnv whose workers do not
    import torch (:mod:`rmtl.envs.worker`), or a DummyVecEnv.

    Args:
        n_envs: Number of envs.
        seed: Seed of env 0.
        kind: ``auto`` (subprocesses for more than one env), ``subproc`` or ``dummy``.
        frame_ring: A :class:`~rmtl.envs.frames.FrameRing`: env ``i`` renders into its slots
            (``info["rmtl/frame_slot"]``) instead of returning frames in ``info``.
        **env_kwargs: Passed to :func:`make_env` (``task`` among them).
    """
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rmtl.envs.subproc import LeanSubprocVecEnv

    use_subproc = uses_subprocesses(kind, n_envs)

    def kwargs(i: int) -> dict:
        return (
            env_kwargs if frame_ring is None else {**env_kwargs, "frame_sink": frame_ring.writer(i)}
        )

    fns = [functools.partial(_env_fn, kwargs(i), use_subproc) for i in range(n_envs)]
    # Workers without torch (rmtl.envs.worker): SB3's own import it, ~470 MB each.
    venv = LeanSubprocVecEnv(fns) if use_subproc else DummyVecEnv(fns)
    venv.seed(seed)
    return venv
