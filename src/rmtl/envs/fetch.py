"""The MuJoCo Fetch env every task runs on: a task spec's start states, success and outcomes.

:class:`FetchTaskEnv` wraps a gymnasium-robotics MuJoCo Fetch env (it does not copy it) and
executes what a :class:`~rmtl.tasks.base.TaskSpec` (passed in; this module imports nothing above
:mod:`rmtl.envs`) says:

* start states: the task's sampler gives the object's rest position, the goal, the gripper's start
  and the finger opening at curriculum difficulty d; the gripper is driven there physically
  through the mocap weld while the object is parked out of reach, then the object is put down;
* success: the task's success condition for ``task.success_streak`` consecutive steps; the
  episode then terminates and that step's reward is +1.0 (the success bonus; every other step's
  env reward is 0 -- the learning reward is added by ``rmtl.rewards.VecRewardWrapper``);
* ``task.horizon``-step episodes (truncation) unless told otherwise;
* the active micro-task as a one-hot ``"phase"`` observation entry (K = the task's micro-tasks);
* every step renders the configured views *inside* ``step``, before any auto-reset, into
  ``info["rmtl/frames"]`` (``(V, H, W, 3)`` uint8), so a terminal step's frames show the terminal
  state.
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

# Where the object waits while the gripper is being placed: far outside the arm's reach.
_PARK = np.array([3.0, 3.0, 0.5, 1.0, 0.0, 0.0, 0.0])
_PLACE_STEPS = 12  # env steps (x n_substeps sim steps) for the mocap to settle the arm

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


def _import_base_env(path: str):
    """The class named ``module:Class``. gymnasium_robotics prints a Farama notice about Adroit
    reward versions to stderr on import; it does not concern Fetch, and it would be the first
    line of every run's output."""
    import contextlib
    import importlib
    import io

    module, _, name = path.partition(":")
    with contextlib.redirect_stderr(io.StringIO()):
        return getattr(importlib.import_module(module), name)


def _make_base_env(task, visual_domain: bool, width: int, height: int, render_mode: str | None):
    """The task's gymnasium-robotics env, optionally compiled with the RMTL visual domain."""
    BaseEnv = _import_base_env(task.base_env)

    from rmtl.envs.visual import compile_visual_model

    class _Base(BaseEnv):
        def _initialize_simulation(self):
            super()._initialize_simulation()
            if not visual_domain:
                return
            # Swap in the same model compiled with appearance edits; carry the settled state over.
            import mujoco

            model = compile_visual_model(self.fullpath, task.visual)
            assert (model.nq, model.nv, model.nbody) == (
                self.model.nq,
                self.model.nv,
                self.model.nbody,
            ), "visual domain changed the model's physics layout"
            # _env_setup edited the stock model (mocap weld reset): carry that over too.
            model.eq_data[:] = self.model.eq_data
            model.vis.global_.offwidth = self.width
            model.vis.global_.offheight = self.height
            data = mujoco.MjData(model)
            spec = mujoco.mjtState.mjSTATE_INTEGRATION
            state = np.empty(mujoco.mj_stateSize(self.model, spec))
            mujoco.mj_getState(self.model, self.data, state, spec)
            mujoco.mj_setState(model, data, state, spec)
            mujoco.mj_forward(model, data)
            self.model, self.data = model, data

        def generate_mujoco_observations(self):
            """gymnasium-robotics' Fetch observation, the same floats, without its per-call name
            lookups: it resolves every site and all 15 robot joints by name on each call (3/4
            of the observation's cost) and keeps only the two finger joints. Checked against
            the stock method in tests/envs/test_fetch_lift.py."""
            if getattr(self, "_obs_ids_of", None) is not self.model:
                self._cache_obs_ids()
            model, data, utils = self.model, self.data, self._utils
            grip, obj = self._obs_sites
            dt = self.n_substeps * model.opt.timestep
            grip_pos = data.site_xpos[grip]
            grip_velp = utils.get_site_jacp(model, data, grip) @ data.qvel * dt
            gripper_state = data.qpos[self._finger_qpos].copy()
            gripper_vel = data.qvel[self._finger_dof] * dt
            object_pos = data.site_xpos[obj]
            object_rot = self._rotations.mat2euler(data.site_xmat[obj].reshape(3, 3))
            object_velp = utils.get_site_jacp(model, data, obj) @ data.qvel * dt
            object_velr = utils.get_site_jacr(model, data, obj) @ data.qvel * dt
            object_rel_pos = object_pos - grip_pos
            object_velp -= grip_velp
            return (
                grip_pos,
                object_pos,
                object_rel_pos,
                gripper_state,
                object_rot,
                object_velp,
                object_velr,
                grip_velp,
                gripper_vel,
            )

        def _cache_obs_ids(self):
            import mujoco
            from gymnasium_robotics.utils import rotations

            if not self.has_object:
                raise NotImplementedError("rmtl's Fetch tasks all have an object")
            m, site = self.model, mujoco.mjtObj.mjOBJ_SITE
            self._obs_sites = tuple(
                mujoco.mj_name2id(m, site, n) for n in ("robot0:grip", "object0")
            )
            # the stock observation's gripper state: the last two robot joints, one dof each
            robot = [n for n in self._model_names.joint_names if n.startswith("robot")][-2:]
            ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot]
            assert all(
                m.jnt_type[i] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
                for i in ids
            )
            self._finger_qpos = np.array([m.jnt_qposadr[i] for i in ids])
            self._finger_dof = np.array([m.jnt_dofadr[i] for i in ids])
            self._rotations = rotations
            self._obs_ids_of = m

    return _Base(render_mode=render_mode, width=width, height=height)


class FetchTaskEnv(gym.Env):
    """A task on Fetch with curriculum starts, a phase one-hot and multi-view frames.

    Args:
        task: The :class:`~rmtl.tasks.base.TaskSpec` (start states, success, outcomes, cameras).
        cameras: Views rendered into ``info["rmtl/frames"]`` every step; empty for no rendering
            (state-only rewards and evaluation); names are looked up in the task's bank.
        width: Per-view render width.
        height: Per-view render height.
        visual_domain: Apply the RMTL appearance (docs/method.md, "Environment") and the task's
            edits.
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
        self.n_phases = int(task.n_phases)
        self.cameras = [task.cameras[c] if isinstance(c, str) else c for c in cameras]
        self.width = int(width)
        self.height = int(height or width)
        self.phases = phases
        self.max_episode_steps = int(max_episode_steps or task.horizon)
        self.render_mode = render_mode
        self._base = _make_base_env(task, visual_domain, self.width, self.height, render_mode)
        # the gymnasium-robotics env holds the simulation; model/data are its (visual) ones
        self.model, self.data = self._base.model, self._base.data
        self.action_space = self._base.action_space
        spaces = dict(self._base.observation_space.spaces)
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
        self._mj = self._base._mujoco
        self._utils = self._base._utils
        self._obj_joint = "object0:joint"
        self._finger_joints = ("robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint")
        self._finger_geoms = {
            self._mj.mj_name2id(self.model, self._mj.mjtObj.mjOBJ_GEOM, n)
            for n in ("robot0:l_gripper_finger_link", "robot0:r_gripper_finger_link")
        }
        self._object_geom = self._mj.mj_name2id(self.model, self._mj.mjtObj.mjOBJ_GEOM, "object0")
        self._mocap_body = self._mj.mj_name2id(
            self.model, self._mj.mjtObj.mjOBJ_BODY, "robot0:gripper_link"
        )
        self._steps = 0
        self._streak = 0
        self._difficulty = 0.0
        self._object_start = np.zeros(3)
        self.render_seconds = 0.0
        self.frame_sink = frame_sink if self.cameras else None
        if self.frame_sink is not None:
            self.frame_sink.open()  # mapped now: the learner unlinks the ring once all envs are built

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

    @property
    def rest_height(self) -> float:
        return float(self._base.height_offset)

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

    def _place_start(self, rng: np.random.Generator, d: float) -> None:
        start = self.task.sample_start(rng, d, self.rest_height)
        self._place(start)

    def _place(self, start) -> None:
        """Execute a :class:`~rmtl.tasks.base.StartState`: drive the gripper to its start with
        the object parked out of reach, then put the object down at rest."""
        u, model, data, mj = self._base, self.model, self.data, self._mj
        obj_pos, target, fingers = np.asarray(start.object_pos), start.gripper, start.fingers

        # Park the cube out of reach, drive the gripper there through the mocap weld.
        self._utils.set_joint_qpos(model, data, self._obj_joint, _PARK)
        self._utils.set_joint_qvel(model, data, self._obj_joint, np.zeros(6))
        mj.mj_forward(model, data)
        grip_site = self._utils.get_site_xpos(model, data, "robot0:grip")
        offset = grip_site - data.xpos[self._mocap_body]
        self._utils.reset_mocap2body_xpos(model, data)
        data.mocap_pos[0] = target - offset
        for f in self._finger_joints:
            self._utils.set_joint_qpos(model, data, f, fingers)
        data.ctrl[:] = fingers
        for _ in range(_PLACE_STEPS):
            mj.mj_step(model, data, nstep=u.n_substeps)
            self._utils.set_joint_qpos(model, data, self._obj_joint, _PARK)
            self._utils.set_joint_qvel(model, data, self._obj_joint, np.zeros(6))
        # Put the cube down at rest and stop everything moving.
        self._utils.set_joint_qpos(
            model, data, self._obj_joint, np.concatenate([obj_pos, [1.0, 0.0, 0.0, 0.0]])
        )
        data.qvel[:] = 0.0
        if model.na:
            data.act[:] = 0.0
        self._utils.reset_mocap2body_xpos(model, data)
        mj.mj_forward(model, data)
        u.goal = np.array(start.goal, dtype=np.float64, copy=True)
        self._start_gripper_target = target
        self._object_start = np.array(obj_pos, dtype=np.float64, copy=True)

    def _obs(self, obs: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
        obs = self._base._get_obs() if obs is None else obs
        if self.phases:
            onehot = np.zeros(self.n_phases)
            onehot[self._phase] = 1.0
            obs[PHASE_KEY] = onehot
        return obs

    def _grasped(self) -> bool:
        """Both fingers in contact with the cube."""
        touching = set()
        data = self.data
        for i in range(data.ncon):
            c = data.contact[i]
            pair = {int(c.geom1), int(c.geom2)}
            if self._object_geom in pair:
                touching |= pair & self._finger_geoms
        return touching == self._finger_geoms

    def step(self, action):
        obs, _, _, _, base_info = self._base.step(action)
        self._steps += 1
        ctx = StepContext(self.rest_height, self._grasped(), self._object_start)
        out = self.task.outcomes(self.task.state_of(obs), ctx)
        self._streak = self._streak + 1 if out["success"] else 0
        success = self._streak >= self.task.success_streak
        reward = SUCCESS_BONUS if success else 0.0
        terminated = success
        truncated = self._steps >= self.max_episode_steps
        obs = self._obs(obs)  # the base step's observation: nothing has moved since
        # the fingers' contact with the object is the env's to report, for every task (the
        # reward wrapper passes it to state-based rewards); a task's outcomes may add to it
        info = {"is_success": success, "rmtl/success": success, "rmtl/grasped": ctx.grasped}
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
    def _state_spec(self) -> int:
        mj = self._mj
        return int(mj.mjtState.mjSTATE_INTEGRATION) | int(mj.mjtState.mjSTATE_WARMSTART)

    def get_state(self) -> dict:
        """Everything needed to continue the current episode exactly (simulation, counters, RNG)."""
        mj = self._mj
        sim = np.empty(mj.mj_stateSize(self.model, self._state_spec()))
        mj.mj_getState(self.model, self.data, sim, self._state_spec())
        return {
            "sim": sim,
            "goal": np.array(self._base.goal, copy=True),
            "steps": self._steps,
            "streak": self._streak,
            "difficulty": self._difficulty,
            "object_start": self._object_start.copy(),
            "phase": self._phase,
            "curriculum_stage": self.curriculum_stage,
            "difficulty_range": self.difficulty_range,
            "rng": self.np_random.bit_generator.state,
            # After mj_step, MuJoCo's kinematics (site positions, velocities) are those computed
            # at the start of the last substep; the observation the policy saw was built from
            # them. A fresh mj_forward after restoring would give a slightly different one.
            "obs": self._obs(),
            # ... and the next step's mocap update starts from those body poses
            # (gymnasium-robotics' reset_mocap2body_xpos reads data.xpos / data.xquat)
            "xpos": self.data.xpos.copy(),
            "xquat": self.data.xquat.copy(),
        }

    def set_state(self, state: dict) -> dict[str, np.ndarray]:
        """Restore :meth:`get_state`; returns the observation of the restored state."""
        mj = self._mj
        sim = np.asarray(state["sim"])
        mj.mj_setState(self.model, self.data, sim, self._state_spec())
        mj.mj_forward(self.model, self.data)  # derived quantities for render/contacts
        # mj_forward rewrote the solver warm start; put it back so the next step is bit-identical
        mj.mj_setState(self.model, self.data, sim, self._state_spec())
        self.data.xpos[:] = state["xpos"]
        self.data.xquat[:] = state["xquat"]
        self._base.goal = np.array(state["goal"], copy=True)
        self._steps, self._streak = int(state["steps"]), int(state["streak"])
        self._difficulty, self._phase = float(state["difficulty"]), int(state["phase"])
        # checkpoints written before tasks were data have no object_start (no lift fact reads it)
        self._object_start = np.asarray(state.get("object_start", np.zeros(3)), dtype=np.float64)
        self.set_difficulty_range(*state["difficulty_range"], stage=state["curriculum_stage"])
        self.np_random.bit_generator.state = state["rng"]
        return {k: np.array(v, copy=True) for k, v in state["obs"].items()}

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
        viewer = self._base.mujoco_renderer._get_viewer("rgb_array")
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
        renderer = getattr(self._base, "mujoco_renderer", None)
        for viewer in list(getattr(renderer, "_viewers", {}).values()):
            con = getattr(viewer, "con", None)
            if con is not None:
                viewer.make_context_current()
                con.free()
        self._base.close()
        super().close()
