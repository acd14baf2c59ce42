"""What every task env does, whatever the robot: the engine contract a task's env class fulfils.

A task names the env class that runs it (``TaskSpec.env``, ``module:Class``; the Fetch tasks'
is :class:`rmtl.envs.fetch.FetchTaskEnv`). Every such class is a :class:`TaskEnv`: this base
does what rmtl's wrappers, curriculum, checkpoints and evaluation rely on, and a subclass says how
its robot and scene do the rest (six hooks: build the simulation, execute a start state, step,
say what a step's outcome may read beyond the task state, save and restore the scene):

* start states at curriculum difficulty ``d`` (drawn from the range the curriculum sets, or
  ``options={"difficulty": d}``), executed by :meth:`_place_start`;
* success: the task's success condition for ``task.success_streak`` consecutive steps; the
  episode then terminates and that step's env reward is +1.0 (the success bonus; every other
  step's env reward is 0 -- the learning reward is added by ``rmtl.rewards.VecRewardWrapper``);
* ``task.horizon``-step episodes (truncation) unless told otherwise;
* the active micro-task as a one-hot ``"phase"`` observation entry (K = the task's micro-tasks);
* every step renders the configured views *inside* ``step``, before any auto-reset, into
  ``info["rmtl/frames"]`` (``(V, H, W, 3)`` uint8) or the shared frame ring, so a terminal step's
  frames show the terminal state;
* :meth:`get_state` / :meth:`set_state`: everything needed to continue an episode exactly (the
  checkpoint's mid-episode state).

The constructor's arguments are the contract :func:`rmtl.envs.make.make_env` calls every task's
env class with.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from rmtl.envs.cameras import (
    CameraSpec,
    MultiViewRenderer,
    _load_triton_before_gl,
    ensure_gl_backend,
)
from rmtl.tasks.vocab import StepContext

SUCCESS_BONUS = 1.0
PHASE_KEY = "phase"  # the active micro-task one-hot rmtl adds to the env's observation


def check_state_size(task, spaces) -> None:
    """The task's ``state_dim`` must be what its ``state_keys`` hold (the manager's input, the
    surrogate and the rule read that state): a mismatch is one line naming both, at the first
    env, not a shape error at Stage 2."""
    from rmtl.errors import RmtlError

    missing = [k for k in task.state_keys if k not in spaces]
    if missing:
        raise RmtlError(
            f"task {task.name}: state_keys {missing} are not in the observation "
            f"(it has {sorted(spaces)})"
        )
    size = int(sum(int(np.prod(spaces[k].shape)) for k in task.state_keys))
    if size != int(task.state_dim):
        raise RmtlError(
            f"task {task.name}: state_dim is {task.state_dim} but its state_keys "
            f"{list(task.state_keys)} hold {size} numbers; set state_dim={size}"
        )


def check_facts(task, ctx, env_class: str) -> None:
    """An env class's step facts must be the names its task's ``scene.facts`` declares (what the
    outcomes, the reward and the report read): a mismatch is one line at the first step."""
    from rmtl.errors import RmtlError

    got, want = tuple(ctx), tuple(task.facts)
    if set(got) != set(want):
        raise RmtlError(
            f"task {task.name}: {env_class} reports the step facts {sorted(got)} but the task's "
            f"scene.facts declares {sorted(want)}; make them the same"
        )


def import_class(path: str):
    """The class named ``module:Class``. gymnasium_robotics prints a Farama notice about Adroit
    reward versions to stderr on import; it concerns no rmtl task, and it would be the first
    line of every run's output."""
    import contextlib
    import importlib
    import io

    module, _, name = path.partition(":")
    with contextlib.redirect_stderr(io.StringIO()):
        return getattr(importlib.import_module(module), name)


class TaskEnv(gym.Env):
    """A task's env: curriculum starts, success streak, a phase one-hot and multi-view frames.

    Args:
        task: The :class:`~rmtl.tasks.base.TaskSpec` (start states, success, outcomes, cameras).
        cameras: Views rendered into ``info["rmtl/frames"]`` every step; empty for no rendering
            (state-only rewards and evaluation); names are looked up in the task's bank.
        width: Per-view render width.
        height: Per-view render height.
        visual_domain: Apply the task's appearance edits (the subclass says which).
        phases: Add the ``"phase"`` one-hot observation entry (False: plain PPO baseline).
        difficulty_range: Initial ``[d_min, d_max]`` the start difficulty is drawn from.
        max_episode_steps: Truncation horizon (None: the task's).
        render_mode: gymnasium render mode of the underlying env (``"rgb_array"`` for the plain
            rendering path used by ``bench/render.py``).
        fast_render: Render ``cameras`` every step with :class:`MultiViewRenderer` (False: only
            :meth:`render_views_plain`, for comparisons).
        frame_sink: A :class:`~rmtl.envs.frames.RingWriter`: render each step's frames into the
            shared frame ring and put only ``info["rmtl/frame_slot"]`` in ``info`` (no pickled
            frames through a worker pipe); None: the frames go in ``info["rmtl/frames"]``.

    A subclass implements :meth:`_make_base`, :meth:`_place_start`, :meth:`_base_step`,
    :meth:`_context`, :meth:`_scene_state` and :meth:`_restore_scene`, and may override
    :meth:`_setup`, :meth:`_base_obs` and :meth:`_base_spaces`. :meth:`_place_start` hands the
    task's start sampler the built scene's facts (:data:`~rmtl.tasks.vocab.SceneFacts`).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        task,
        cameras: Sequence[CameraSpec | str] = (),
        width: int = 224,
        height: int | None = None,
        visual_domain: bool = True,
        phases: bool = True,
        difficulty_range: tuple[float, float] = (1.0, 1.0),
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        fast_render: bool = True,
        frame_sink=None,
    ):
        ensure_gl_backend()
        if render_mode is not None:
            _load_triton_before_gl()  # gymnasium's viewer makes a GL context too
        self.task = task
        self._facts_unchecked = True
        self.n_phases = int(task.n_phases)
        self.cameras = [task.cameras[c] if isinstance(c, str) else c for c in cameras]
        self.width = int(width)
        self.height = int(height or width)
        self.phases = phases
        self.max_episode_steps = int(max_episode_steps or task.horizon)
        self.render_mode = render_mode
        self._base = self._make_base(visual_domain, render_mode)
        # the underlying env holds the simulation; model/data are its (visual) ones
        self.model, self.data = self._base.model, self._base.data
        self.action_space = self._base.action_space
        spaces = self._base_spaces()
        if phases:
            spaces[PHASE_KEY] = gym.spaces.Box(0.0, 1.0, (self.n_phases,), dtype=np.float64)
        self.observation_space = gym.spaces.Dict(spaces)
        check_state_size(task, spaces)
        self._phase = 0
        self.set_difficulty_range(*difficulty_range)
        self.curriculum_stage = 0
        self._renderer: MultiViewRenderer | None = None
        if self.cameras and fast_render:
            self._renderer = MultiViewRenderer(
                self.model, self.data, self.cameras, self.width, self.height
            )
        self._setup()
        self._steps = 0
        self._streak = 0
        self._difficulty = 0.0
        self.render_seconds = 0.0
        self.frame_sink = frame_sink if self.cameras else None
        if self.frame_sink is not None:
            self.frame_sink.open()  # mapped now: the learner unlinks the ring once all envs are built

    # -- what a subclass says ------------------------------------------------------------------
    def _make_base(self, visual_domain: bool, render_mode: str | None):
        """The underlying simulation env (``.model``, ``.data``, ``.action_space``, ``reset``)."""
        raise NotImplementedError

    def _setup(self) -> None:
        """Look-ups of the built simulation (ids, names); called once, after rendering is set up."""

    def _base_spaces(self) -> dict[str, gym.Space]:
        """The observation entries of the underlying env (rmtl adds ``"phase"``)."""
        return dict(self._base.observation_space.spaces)

    def _base_obs(self) -> dict[str, np.ndarray]:
        """The observation of the current state (after a reset or a restore)."""
        return self._base._get_obs()

    def _place_start(self, rng: np.random.Generator, d: float) -> None:
        """Execute the task's start state at difficulty ``d`` after the underlying reset."""
        raise NotImplementedError

    def _base_step(self, action) -> dict[str, np.ndarray]:
        """Step the simulation; the resulting observation."""
        raise NotImplementedError

    def _context(self) -> StepContext:
        """The facts of this step beyond its task state: exactly the names of the task's
        ``scene.facts`` (an empty mapping where it declares none)."""
        raise NotImplementedError

    def _scene_state(self) -> dict:
        """The simulation's part of :meth:`get_state`."""
        raise NotImplementedError

    def _restore_scene(self, state: dict) -> None:
        """Restore :meth:`_scene_state`."""
        raise NotImplementedError

    # -- configuration from outside (selector, curriculum) ------------------------------------
    def set_phase(self, phase: int) -> None:
        """Set the active micro-task shown in the ``"phase"`` observation entry."""
        if not 0 <= int(phase) < self.n_phases:
            raise ValueError(f"phase must be in [0, {self.n_phases}), got {phase}")
        self._phase = int(phase)

    def set_difficulty_range(self, d_min: float, d_max: float, stage: int | None = None) -> None:
        """Set the range the next resets draw ``d`` from (the learner's current curriculum stage)."""
        if not 0.0 <= d_min <= d_max <= 1.0:
            raise ValueError(
                f"difficulty range must satisfy 0 <= d_min <= d_max <= 1: {d_min, d_max}"
            )
        self.difficulty_range = (float(d_min), float(d_max))
        if stage is not None:
            self.curriculum_stage = int(stage)

    # -- gym API --------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._base.reset(seed=seed)
        rng = self.np_random
        options = options or {}
        if "difficulty" in options:
            d = float(options["difficulty"])
        else:
            d = float(rng.uniform(*self.difficulty_range))
        self._difficulty = d
        self._place_start(rng, d)
        self._steps = 0
        self._streak = 0
        obs = self._obs()
        info = {"rmtl/difficulty": d, "rmtl/curriculum_stage": self.curriculum_stage}
        return obs, info

    def _obs(self, obs: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        obs = self._base_obs() if obs is None else obs
        if self.phases:
            onehot = np.zeros(self.n_phases)
            onehot[self._phase] = 1.0
            obs[PHASE_KEY] = onehot
        return obs

    def step(self, action):
        obs = self._base_step(action)
        self._steps += 1
        ctx = self._context()
        if self._facts_unchecked:
            check_facts(self.task, ctx, type(self).__name__)
            self._facts_unchecked = False
        out = self.task.outcomes(self.task.state_of(obs), ctx)
        self._streak = self._streak + 1 if out["success"] else 0
        success = self._streak >= self.task.success_streak
        reward = SUCCESS_BONUS if success else 0.0
        terminated = success
        truncated = self._steps >= self.max_episode_steps
        obs = self._obs(obs)  # the base step's observation: nothing has moved since
        # the task's declared facts (the reward gathers them for state-based rewards), then its
        # outcomes (which may repeat a fact: the Fetch tasks' "grasped")
        info = {"is_success": success, "rmtl/success": success}
        info.update({f"rmtl/{k}": v for k, v in ctx.items()})
        info.update({f"rmtl/{k}": v for k, v in out.items() if k != "success"})
        info.update(
            {
                "rmtl/difficulty": self._difficulty,
                "rmtl/curriculum_stage": self.curriculum_stage,
                "rmtl/phase": self._phase,
            }
        )
        if self._renderer is not None:
            # Inside step, before any auto-reset: these frames show this step's resulting state.
            t0 = time.perf_counter()
            if self.frame_sink is not None:
                slot, view = self.frame_sink.next_view()
                self._renderer.render(out=view)
                info["rmtl/frame_slot"] = slot
            else:
                info["rmtl/frames"] = self._renderer.render()
            # cumulative, read by the metrics callback (not in info: info must stay deterministic)
            self.render_seconds += time.perf_counter() - t0
        return obs, reward, terminated, truncated, info

    # -- exact mid-episode checkpointing --------------------------------------------------------
    def get_state(self) -> dict:
        """Everything needed to continue the current episode exactly (simulation, counters, RNG)."""
        return {
            **self._scene_state(),
            "steps": self._steps,
            "streak": self._streak,
            "difficulty": self._difficulty,
            "phase": self._phase,
            "curriculum_stage": self.curriculum_stage,
            "difficulty_range": self.difficulty_range,
            "rng": self.np_random.bit_generator.state,
            # the observation the policy saw (a fresh one from the restored simulation may differ:
            # MuJoCo's derived quantities after mj_step are those of the last substep's start)
            "obs": self._obs(),
        }

    def set_state(self, state: dict) -> dict[str, np.ndarray]:
        """Restore :meth:`get_state`; returns the observation of the restored state."""
        self._restore_scene(state)
        self._steps, self._streak = int(state["steps"]), int(state["streak"])
        self._difficulty, self._phase = float(state["difficulty"]), int(state["phase"])
        self.set_difficulty_range(*state["difficulty_range"], stage=state["curriculum_stage"])
        self.np_random.bit_generator.state = state["rng"]
        return {k: np.array(v, copy=True) for k, v in state["obs"].items()}

    # -- rendering ------------------------------------------------------------------------------
    def _gym_renderer(self):
        """gymnasium's MujocoRenderer of the underlying env (None if it has none)."""
        return getattr(self._base, "mujoco_renderer", None)

    def render_views(self) -> np.ndarray:
        """Frames of the current state from every configured camera (fast path)."""
        if self._renderer is None:
            raise RuntimeError("no cameras configured")
        return self._renderer.render()

    def render_views_plain(self) -> np.ndarray:
        """The plain path: gymnasium's ``env.render()`` once per camera (needs
        ``render_mode="rgb_array"``). Slow; kept as the reference for tests and ``bench/render.py``."""
        from rmtl.envs.cameras import apply_camera

        if self.render_mode != "rgb_array":
            raise RuntimeError("render_views_plain needs render_mode='rgb_array'")
        viewer = self._gym_renderer()._get_viewer("rgb_array")
        out = []
        for spec in self.cameras:
            apply_camera(viewer.cam, spec)
            out.append(self._base.render())
        return np.stack(out)

    def render(self):
        """gymnasium's render of the underlying env (default camera)."""
        return self._base.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        # gymnasium's offscreen viewer frees its GL context on close but leaves its MjrContext to
        # the garbage collector, whose mjr_freeContext then runs in whatever context is current
        # -- another env's -- and deletes that env's framebuffer (its frames silently stop
        # updating). Free it properly, with its own context current.
        renderer = self._gym_renderer()
        for viewer in list(getattr(renderer, "_viewers", {}).values()):
            con = getattr(viewer, "con", None)
            if con is not None:
                viewer.make_context_current()
                con.free()
        self._base.close()
        super().close()
