"""The MuJoCo Fetch env the Fetch tasks run on (``TaskSpec.env`` of lift, pick-and-place, push).

:class:`FetchTaskEnv` is a :class:`~rmtl.envs.task_env.TaskEnv` (the curriculum, success streak,
phase one-hot, frames and exact checkpointing every task env shares) that wraps a
gymnasium-robotics MuJoCo Fetch env (it does not copy it) and executes what a
:class:`~rmtl.tasks.base.TaskSpec` (passed in; this module imports nothing above
:mod:`rmtl.envs` but the task vocabulary) says of a Fetch scene:

* start states: the task's sampler gives the object's rest position, the goal, the gripper's start
  and the finger opening at curriculum difficulty d; the gripper is driven there physically
  through the mocap weld while the object is parked out of reach, then the object is put down;
* the step context of the task's outcomes: the object's rest height, whether both fingers touch
  it (contacts), where it started;
* the RMTL visual domain (docs/method.md, "Environment") compiled into the model.
"""

from __future__ import annotations

import numpy as np

from rmtl.envs.task_env import (  # noqa: F401 - PHASE_KEY, SUCCESS_BONUS: their old home
    PHASE_KEY,
    SUCCESS_BONUS,
    TaskEnv,
    check_state_size,
    import_class,
)
from rmtl.tasks.vocab import StepContext

# Where the object waits while the gripper is being placed: far outside the arm's reach.
_PARK = np.array([3.0, 3.0, 0.5, 1.0, 0.0, 0.0, 0.0])
_PLACE_STEPS = 12  # env steps (x n_substeps sim steps) for the mocap to settle the arm


def _make_base_env(task, visual_domain: bool, width: int, height: int, render_mode: str | None):
    """The task's gymnasium-robotics env, optionally compiled with the RMTL visual domain."""
    BaseEnv = import_class(task.base_env)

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


class FetchTaskEnv(TaskEnv):
    """A task on Fetch: the :class:`~rmtl.envs.task_env.TaskEnv` contract (its arguments, its
    observation, info and checkpoint state) over a gymnasium-robotics Fetch env.

    ``visual_domain``: compile the model with the RMTL appearance and the task's edits.
    """

    def _make_base(self, visual_domain: bool, render_mode: str | None):
        return _make_base_env(self.task, visual_domain, self.width, self.height, render_mode)

    def _setup(self) -> None:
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
        self._object_start = np.zeros(3)

    @property
    def rest_height(self) -> float:
        """The cube's resting height on the table (the scene's ``rest_height`` fact)."""
        return float(self._base.height_offset)

    def _place_start(self, rng: np.random.Generator, d: float) -> None:
        start = self.task.sample_start(rng, d, {"rest_height": self.rest_height})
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

    def _base_step(self, action) -> dict[str, np.ndarray]:
        return self._base.step(action)[0]

    def _context(self) -> StepContext:
        return {
            "rest_height": self.rest_height,
            "grasped": self._grasped(),
            "object_start": self._object_start.copy(),
        }

    # -- exact mid-episode checkpointing --------------------------------------------------------
    def _state_spec(self) -> int:
        mj = self._mj
        return int(mj.mjtState.mjSTATE_INTEGRATION) | int(mj.mjtState.mjSTATE_WARMSTART)

    def _scene_state(self) -> dict:
        mj = self._mj
        sim = np.empty(mj.mj_stateSize(self.model, self._state_spec()))
        mj.mj_getState(self.model, self.data, sim, self._state_spec())
        return {
            "sim": sim,
            "goal": np.array(self._base.goal, copy=True),
            "object_start": self._object_start.copy(),
            # After mj_step, MuJoCo's kinematics (site positions, velocities) are those computed
            # at the start of the last substep; the observation the policy saw was built from
            # them (get_state keeps it) ...
            # ... and the next step's mocap update starts from those body poses
            # (gymnasium-robotics' reset_mocap2body_xpos reads data.xpos / data.xquat)
            "xpos": self.data.xpos.copy(),
            "xquat": self.data.xquat.copy(),
        }

    def _restore_scene(self, state: dict) -> None:
        mj = self._mj
        sim = np.asarray(state["sim"])
        mj.mj_setState(self.model, self.data, sim, self._state_spec())
        mj.mj_forward(self.model, self.data)  # derived quantities for render/contacts
        # mj_forward rewrote the solver warm start; put it back so the next step is bit-identical
        mj.mj_setState(self.model, self.data, sim, self._state_spec())
        self.data.xpos[:] = state["xpos"]
        self.data.xquat[:] = state["xquat"]
        self._base.goal = np.array(state["goal"], copy=True)
        # checkpoints written before tasks were data have no object_start (no lift fact reads it)
        self._object_start = np.asarray(state.get("object_start", np.zeros(3)), dtype=np.float64)
