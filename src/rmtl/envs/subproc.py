"""The learner's side of rmtl's env workers: SB3's ``SubprocVecEnv`` whose worker processes run
:func:`rmtl.envs.worker.worker`, which imports neither torch nor SB3 (see that module)."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable

from stable_baselines3.common.vec_env import SubprocVecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from rmtl.envs.worker import PickledFactory, class_path, worker


class LeanSubprocVecEnv(SubprocVecEnv):
    """SB3's ``SubprocVecEnv`` (its pipes, commands and auto-reset) with torch-free workers."""

    def __init__(self, env_fns: list[Callable], start_method: str = "forkserver"):
        self.waiting = False
        self.closed = False
        ctx = mp.get_context(start_method)
        pipes = [ctx.Pipe() for _ in env_fns]
        self.remotes = tuple(p[0] for p in pipes)
        self.work_remotes = tuple(p[1] for p in pipes)
        self.processes = []
        for work_remote, remote, fn in zip(self.work_remotes, self.remotes, env_fns):
            args = (work_remote, remote, PickledFactory(fn))
            # daemon: a crashed learner does not leave its workers behind
            process = ctx.Process(target=worker, args=args, daemon=True)
            process.start()
            self.processes.append(process)
            work_remote.close()
        self.remotes[0].send(("get_spaces", None))
        observation_space, action_space = self.remotes[0].recv()
        VecEnv.__init__(self, len(env_fns), observation_space, action_space)

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        # by the class's name: a class object sent would be imported (with SB3) by the worker
        target = self._get_target_remotes(indices)
        for remote in target:
            remote.send(("is_wrapped", class_path(wrapper_class)))
        return [remote.recv() for remote in target]
