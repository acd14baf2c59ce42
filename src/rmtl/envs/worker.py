"""Env worker processes that do not import torch.

Stable-Baselines3's ``SubprocVecEnv`` starts each worker on its own ``_worker`` function, and
unpickling that function imports ``stable_baselines3``, which imports torch: about 470 MB of
private memory per worker on this package's CPU build (torch 2.14), before the env exists. A
16-env training run carried 16 such copies (7.5 GB) for envs that never touch a tensor.

:class:`rmtl.envs.subproc.LeanSubprocVecEnv` is SB3's ``SubprocVecEnv`` (same pipes, same
commands, same auto-reset and ``terminal_observation``) whose workers run :func:`worker` from this
module, which imports only the standard library, numpy and cloudpickle; the env factory it
unpickles brings in the task's own modules. Nor does such a worker load triton before its first
GL context: only a process that will import torch needs that order
(``rmtl.envs.cameras._load_triton_before_gl``).

This module must not import torch or stable_baselines3 (the learner's side, which does, is
:mod:`rmtl.envs.subproc`). A task env that imports torch still works, but brings torch (and
triton) back into every worker (``tests/envs/test_worker.py`` checks rmtl's tasks through the
workers' memory maps).
"""

from __future__ import annotations

from collections.abc import Callable


class PickledFactory:
    """An env factory pickled with cloudpickle (closures and partials of local functions survive
    the trip; the standard pickle would refuse them)."""

    def __init__(self, fn: Callable):
        self.fn = fn

    def __getstate__(self):
        import cloudpickle

        return cloudpickle.dumps(self.fn)

    def __setstate__(self, state):
        import cloudpickle

        self.fn = cloudpickle.loads(state)


def class_path(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _is_wrapped(env, wrapper: str) -> bool:
    """Whether a layer of ``env`` is an instance of the class named ``wrapper`` (``module:name``):
    compared by name, so that asking about SB3's ``Monitor`` does not import SB3 (and torch). As
    SB3's ``is_wrapped``, only the wrappers are looked at, not the env they wrap."""
    import gymnasium as gym

    while isinstance(env, gym.Wrapper):
        if any(class_path(c) == wrapper for c in type(env).__mro__):
            return True
        env = env.env
    return False


def worker(remote, parent_remote, factory: PickledFactory) -> None:  # noqa: C901
    """SB3's worker protocol for one gymnasium env: ``step`` (with auto-reset), ``reset``,
    ``render``, ``close``, ``get_spaces``, ``env_method``, ``get_attr``, ``has_attr``, ``set_attr``
    and ``is_wrapped`` (this one given the wrapper's ``module:name``). The env must follow the
    gymnasium API (rmtl's task envs do; SB3's patch for old ``gym`` envs is not applied)."""
    from rmtl.envs import cameras

    cameras.TORCH_FREE_PROCESS = True  # no triton before GL here (cameras._load_triton_before_gl)
    parent_remote.close()
    env = factory.fn()
    reset_info: dict | None = {}
    while True:
        try:
            cmd, data = remote.recv()
            if cmd == "step":
                observation, reward, terminated, truncated, info = env.step(data)
                done = terminated or truncated
                info["TimeLimit.truncated"] = truncated and not terminated
                if done:
                    info["terminal_observation"] = observation
                    observation, reset_info = env.reset()
                remote.send((observation, reward, done, info, reset_info))
            elif cmd == "reset":
                options = {"options": data[1]} if data[1] else {}
                observation, reset_info = env.reset(seed=data[0], **options)
                remote.send((observation, reset_info))
            elif cmd == "render":
                remote.send(env.render())
            elif cmd == "close":
                env.close()
                remote.close()
                break
            elif cmd == "get_spaces":
                remote.send((env.observation_space, env.action_space))
            elif cmd == "env_method":
                method = env.get_wrapper_attr(data[0])
                remote.send(method(*data[1], **data[2]))
            elif cmd == "get_attr":
                remote.send(env.get_wrapper_attr(data))
            elif cmd == "has_attr":
                try:
                    env.get_wrapper_attr(data)
                    remote.send(True)
                except AttributeError:
                    remote.send(False)
            elif cmd == "set_attr":
                setattr(env, data[0], data[1])
                remote.send(None)
            elif cmd == "is_wrapped":
                remote.send(_is_wrapped(env, data))
            else:
                raise NotImplementedError(f"`{cmd}` is not implemented in the worker")
        except (EOFError, KeyboardInterrupt):
            break
