"""The env class of ``franka_kitchen``: Gymnasium-Robotics' ``KitchenEnv`` under rmtl's
:class:`~rmtl.envs.task_env.TaskEnv` contract.

A task's engine adapter (named by ``TaskSpec.env``; the task's facts in
:mod:`rmtl.tasks.franka_kitchen` never import it). It wraps the env (it does not copy it):

* the observation: the env's 59-D ``observation`` (with its observation noise), and -- computed
  here from the simulation -- ``completed`` (the subtasks the env has counted complete this
  episode, from its own ``step_task_completions``), ``end_effector`` and ``handles`` (site
  positions). The env's goal dicts are left out (the goals are fixed; a policy needs none);
* start states: a :class:`~rmtl.tasks.vocab.JointStart` sets the chain's first subtasks' joints
  at their goal after the env's own reset; the env's completion check then counts them done;
* the env never terminates an episode itself (rmtl's success streak does, on all four done);
* checkpoints: the simulation state, the env's velocity-control reference (its last observed joint
  positions: the next action is added to them), its observation-noise generator and its
  completion lists, so a restored episode continues bit for bit.

``visual_domain`` turns the scene's shadows and reflections off (appearance only: rendering on a
CPU is 25x faster; the physics is the same).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from rmtl.envs.task_env import TaskEnv, import_class
from rmtl.tasks import franka_kitchen as fk
from rmtl.tasks.vocab import JointStart, StepContext


class KitchenTaskEnv(TaskEnv):
    """``franka_kitchen`` on ``FrankaKitchen-v1`` (see the module docstring)."""

    def _make_base(self, visual_domain: bool, render_mode: str | None):
        KitchenEnv = import_class(self.task.base_env)
        base = KitchenEnv(
            tasks_to_complete=list(fk.SUBTASKS),
            terminate_on_tasks_completed=False,
            remove_task_when_completed=True,
            render_mode=render_mode,
            width=self.width,
            height=self.height,
        )
        if visual_domain:
            # appearance only: four shadow-casting lights and reflective materials cost 880 ms per
            # 64-px view on a CPU renderer (llvmpipe), 35 ms without them
            base.model.light_castshadow[:] = 0
            base.model.mat_reflectance[:] = 0.0
        return base

    def _setup(self) -> None:
        import mujoco

        self._mj = mujoco
        site = mujoco.mjtObj.mjOBJ_SITE
        self._ee_site = mujoco.mj_name2id(self.model, site, fk.END_EFFECTOR)
        self._handle_sites = [
            mujoco.mj_name2id(self.model, site, fk.HANDLES[n]) for n in fk.SUBTASKS
        ]
        self._done = np.zeros(len(fk.SUBTASKS))
        self._last: dict[str, np.ndarray] = {}

    def _base_spaces(self) -> dict[str, gym.Space]:
        box = gym.spaces.Box
        return {
            "observation": box(-np.inf, np.inf, (fk.OBS_DIM,), dtype=np.float64),
            "completed": box(0.0, 1.0, (len(fk.SUBTASKS),), dtype=np.float64),
            "end_effector": box(-np.inf, np.inf, (3,), dtype=np.float64),
            "handles": box(-np.inf, np.inf, (3 * len(fk.SUBTASKS),), dtype=np.float64),
        }

    def _observe(self, base_obs: dict) -> dict[str, np.ndarray]:
        data = self.data
        self._last = {
            "observation": np.array(base_obs["observation"], dtype=np.float64),
            "completed": self._done.copy(),
            "end_effector": data.site_xpos[self._ee_site].copy(),
            "handles": data.site_xpos[self._handle_sites].reshape(-1).copy(),
        }
        return self._base_obs()

    def _base_obs(self) -> dict[str, np.ndarray]:
        # the last observation, never a fresh one: the env's observation draws noise and resets
        # its velocity-control reference
        return {k: v.copy() for k, v in self._last.items()}

    def _mark(self, names) -> None:
        for name in names:
            self._done[fk.SUBTASKS.index(name)] = 1.0

    def _place_start(self, rng: np.random.Generator, d: float) -> None:
        start = self.task.sample_start(rng, d, {})
        if not isinstance(start, JointStart):
            raise TypeError(f"{type(self).__name__} executes a JointStart, got {type(start)}")
        base, data = self._base, self.data
        for i, v in start.qpos:
            data.qpos[i] = v
        data.qvel[:] = 0.0
        self._mj.mj_forward(self.model, data)
        self._done[:] = 0.0
        robot_obs = base.robot_env._get_obs()
        obs = base._get_obs(robot_obs)
        # the env's own completion check, as its step runs it, on the start state
        base.compute_reward(obs["achieved_goal"], base.goal, {})
        for name in base.step_task_completions:
            base.tasks_to_complete.discard(name)
            base.episode_task_completions.append(name)
        self._mark(base.step_task_completions)
        self._observe(obs)

    def _base_step(self, action) -> dict[str, np.ndarray]:
        obs, _, _, _, info = self._base.step(action)
        self._mark(info["step_task_completions"])
        return self._observe(obs)

    def _context(self) -> StepContext:
        return {}  # the kitchen's state says everything its outcomes and progress read

    # -- exact mid-episode checkpointing --------------------------------------------------------
    def _state_spec(self) -> int:
        mj = self._mj
        return int(mj.mjtState.mjSTATE_INTEGRATION) | int(mj.mjtState.mjSTATE_WARMSTART)

    def _scene_state(self) -> dict:
        mj, base = self._mj, self._base
        sim = np.empty(mj.mj_stateSize(self.model, self._state_spec()))
        mj.mj_getState(self.model, self.data, sim, self._state_spec())
        return {
            "sim": sim,
            "control_ref": np.array(base.robot_env._last_robot_qpos, copy=True),
            "noise_rng": base.robot_env.np_random.bit_generator.state,
            "done": self._done.copy(),
            "to_complete": sorted(base.tasks_to_complete),
            "completions": list(base.episode_task_completions),
            "last": {k: v.copy() for k, v in self._last.items()},
        }

    def _restore_scene(self, state: dict) -> None:
        mj, base = self._mj, self._base
        sim = np.asarray(state["sim"])
        mj.mj_setState(self.model, self.data, sim, self._state_spec())
        mj.mj_forward(self.model, self.data)  # derived quantities for rendering
        mj.mj_setState(self.model, self.data, sim, self._state_spec())  # the solver warm start
        base.robot_env._last_robot_qpos = np.array(state["control_ref"], copy=True)
        base.robot_env.np_random.bit_generator.state = state["noise_rng"]
        self._done = np.array(state["done"], dtype=np.float64)
        base.tasks_to_complete = set(state["to_complete"])
        base.episode_task_completions[:] = list(state["completions"])
        self._last = {k: np.array(v, dtype=np.float64) for k, v in state["last"].items()}

    def _gym_renderer(self):
        return getattr(self._base.robot_env, "mujoco_renderer", None)
