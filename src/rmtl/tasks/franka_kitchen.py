"""``franka_kitchen``: a task of another robot -- the Franka arm in Gymnasium-Robotics'
``FrankaKitchen-v1`` (9-D joint-velocity actions, 280-step episodes), with the classic four
subtasks as its micro-tasks: open the microwave, move the kettle to the top-left burner, turn on
the light switch, open the slide cabinet.

Everything below is this task's own: its chain and prompts, the rule (the next unfinished
subtask, in chain order), success (the env's own task completions: a subtask is complete once its
joints come within 0.3 of their goal, in the env's norm, and stays complete for the episode;
success is all four), its reverse curriculum (the first subtasks of the chain already done at the
start: three at d = 0, none at d = 1), privileged progress per subtask (the joint distance the env
itself measures, and the end effector's distance to the subtask's handle), its cameras, and the
env class that runs it (:class:`rmtl.tasks.franka_kitchen_env.KitchenTaskEnv`, named by path so
that importing this spec loads no engine).

The task state (78 numbers) is the env's 59-D observation (robot joints, their velocities, the
kitchen's joint positions and velocities, with the env's observation noise), then the subtasks
completed so far (4, 0/1), the end effector's position (3) and the four handles' positions (12).
The scripted expert tracks end-effector waypoints per subtask (:class:`KitchenScript`).
"""

from __future__ import annotations

import numpy as np

from rmtl.tasks import register
from rmtl.tasks.base import (
    Chain,
    MicroTask,
    Privileged,
    Report,
    RuleSpec,
    Scene,
    SceneFacts,
    Starts,
    StepContext,
    Success,
    TaskSpec,
)
from rmtl.tasks.vocab import CameraSpec, CurriculumStage, JointStart

# -- the scene's facts (Gymnasium-Robotics' kitchen_env: OBS_ELEMENT_INDICES / _GOALS) ---------
# qpos indices of each subtask's joints in the simulation, their goal, their distance to it at the
# env's stock start, and the site the robot must reach to work them.
SUBTASKS = ("microwave", "kettle", "light switch", "slide cabinet")
QPOS = {
    "microwave": (22,),
    "kettle": (23, 24, 25, 26, 27, 28, 29),
    "light switch": (17, 18),
    "slide cabinet": (19,),
}
GOALS = {
    "microwave": (-0.75,),
    "kettle": (-0.23, 0.75, 1.62, 0.99, 0.0, 0.0, -0.06),
    "light switch": (-0.69, -0.05),
    "slide cabinet": (0.37,),
}
HANDLES = {
    "microwave": "microhandle_site",
    "kettle": "kettle_site",
    "light switch": "light_site",
    "slide cabinet": "slide_site",
}
END_EFFECTOR = "end_effector"
COMPLETE_DISTANCE = 0.3  # the env's BONUS_THRESH
N_ROBOT_QPOS = 9  # robot joints come first in qpos; the observation's object part starts at 18

# the task state's parts
OBS_DIM = 59
SLICES = {
    "robot_qpos": slice(0, 9),
    "robot_qvel": slice(9, 18),
    "object_qpos": slice(18, 39),
    "object_qvel": slice(39, 59),
    "completed": slice(59, 63),
    "end_effector": slice(63, 66),
    "handles": slice(66, 78),
}
STATE_DIM = 78
REACH_SCALE = 0.8  # metres over which a subtask's reach progress goes from 0 to 1
REACH_WEIGHT = 0.5  # share of a subtask's progress from reaching its handle (the rest: its joints)


# the env's stock start (its init_qpos) at the subtasks' joints; tests check it against the env
STOCK_QPOS = {
    17: 4.62730939e-04,
    18: -2.26906415e-04,
    19: -4.65501369e-04,
    22: 1.08009684e-03,
    23: -2.69397440e-01,
    24: 3.50383255e-01,
    25: 1.61944683e00,
    26: 1.00618764e00,
    27: 4.06395120e-03,
    28: -6.62095997e-03,
    29: -2.68278933e-04,
}
START_DISTANCE = {
    n: float(np.linalg.norm(np.subtract([STOCK_QPOS[i] for i in QPOS[n]], GOALS[n])))
    for n in SUBTASKS
}
OBS_OFFSET = SLICES["object_qpos"].start - N_ROBOT_QPOS  # observation index of qpos index i: i + 9


def element(states: np.ndarray, name: str) -> np.ndarray:
    """``(n, len)`` the joints of subtask ``name`` as the observation has them."""
    cols = [OBS_OFFSET + i for i in QPOS[name]]
    return np.asarray(states)[:, cols]


def joint_distance(states: np.ndarray) -> np.ndarray:
    """``(n, 4)`` each subtask's joint distance to its goal (the env's completion measure)."""
    return np.stack(
        [np.linalg.norm(element(states, n) - np.asarray(GOALS[n]), axis=1) for n in SUBTASKS],
        axis=1,
    )


def handle_distance(states: np.ndarray) -> np.ndarray:
    """``(n, 4)`` the end effector's distance to each subtask's handle."""
    s = np.asarray(states)
    ee = s[:, SLICES["end_effector"]]
    handles = s[:, SLICES["handles"]].reshape(len(s), len(SUBTASKS), 3)
    return np.linalg.norm(handles - ee[:, None, :], axis=2)


def completed(states: np.ndarray) -> np.ndarray:
    """``(n, 4)`` bool: the subtasks the env has counted complete this episode."""
    return np.asarray(states)[:, SLICES["completed"]] > 0.5


def rule(states: np.ndarray, bins: tuple[float, ...]) -> np.ndarray:
    """The next unfinished subtask in chain order (the last once all are done)."""
    done = completed(states)
    first_open = np.argmin(done, axis=1)  # the first False (0 if none is done)
    return np.where(done.all(axis=1), len(SUBTASKS) - 1, first_open).astype(np.int64)


def check_bins(bins: tuple[float, ...]) -> str | None:
    return None if len(bins) == 0 else "the kitchen's rule has no thresholds (selector.bins: [])"


def outcomes(state: np.ndarray, ctx: StepContext) -> dict:
    done = completed(state[None])[0]
    out: dict[str, bool | float] = {"success": bool(done.all())}
    out.update({n.replace(" ", "_"): bool(d) for n, d in zip(SUBTASKS, done)})
    out["subtasks_completed"] = float(done.sum())
    return out


def progress(batch) -> np.ndarray:
    """``(n, 4)`` privileged progress per subtask: 1 once complete; before, half from the end
    effector's closeness to its handle, half from its joints' way from the start to the env's
    completion distance."""
    s = np.asarray(batch.states)
    start = np.array([START_DISTANCE[n] for n in SUBTASKS])
    joints = np.clip((start - joint_distance(s)) / (start - COMPLETE_DISTANCE), 0.0, 1.0)
    reach = 1.0 - np.clip(handle_distance(s) / REACH_SCALE, 0.0, 1.0)
    p = REACH_WEIGHT * reach + (1.0 - REACH_WEIGHT) * joints
    return np.where(completed(s), 1.0, p)


def dense(batch) -> np.ndarray:
    """The next unfinished subtask's handle distance plus its joint distance."""
    s = np.asarray(batch.states)
    k = rule(s, ())
    rows = np.arange(len(s))
    return handle_distance(s)[rows, k] + joint_distance(s)[rows, k]


def report_features(states: np.ndarray, facts):
    s = np.asarray(states)
    jd, hd = joint_distance(s), handle_distance(s)
    return [(f"{n}: joint distance to goal", jd[:, i]) for i, n in enumerate(SUBTASKS)] + [
        ("end effector to the next subtask's handle (m)", hd[np.arange(len(s)), rule(s, ())])
    ]


def sample_start(rng: np.random.Generator, d: float, scene: SceneFacts) -> JointStart:
    """The first ``n`` subtasks of the chain already done (their joints at the goal), ``n`` from
    3 at d = 0 down to 0 at d = 1; the robot at the env's stock start (``scene``: the kitchen
    reports no facts)."""
    n = min(int(np.floor((1.0 - d) * len(SUBTASKS))), len(SUBTASKS) - 1)
    qpos = tuple((i, float(g)) for name in SUBTASKS[:n] for i, g in zip(QPOS[name], GOALS[name]))
    return JointStart(qpos)


# d ranges that give 3, 2, 1 and 0 subtasks done at the start
STAGES = (
    CurriculumStage(0.0, 0.0, 0.2, 0.5, 50),
    CurriculumStage(0.35, 0.26, 0.49, 0.5, 80),
    CurriculumStage(0.6, 0.51, 0.74, 0.45, 120),
    CurriculumStage(1.0, 0.76, 1.0, None, 0),
)


# -- the scripted expert: end-effector waypoints per subtask, tracked by resolved-rate control ---
# Waypoints are offsets (m) from the subtask's handle where the subtask began, each held for a
# number of steps, with the fingers open (+1) or closing (-1). The microwave's door is followed
# along its arc about the hinge (0.03 m inside the handle's radius: the fingers, not the site).
_MICROWAVE_HINGE = np.array([-1.128, 0.455, 1.792])
_MICROWAVE_HANDLE = np.array([-0.642, 0.493, 1.792])


def _door_arc(angle: float) -> tuple[float, float, float]:
    rel = (_MICROWAVE_HANDLE - _MICROWAVE_HINGE)[:2]
    radius, phi = float(np.linalg.norm(rel)) - 0.03, float(np.arctan2(rel[1], rel[0]))
    p = _MICROWAVE_HINGE + np.array([radius * np.cos(phi + angle), radius * np.sin(phi + angle), 0])
    return tuple(p - _MICROWAVE_HANDLE)


SCRIPTS: dict[str, tuple[tuple[tuple[float, float, float], int, float], ...]] = {
    "microwave": (
        ((0.0, -0.12, 0.0), 15, 1.0),
        ((0.0, 0.0, 0.0), 10, 1.0),
        ((0.0, 0.0, 0.0), 6, -1.0),
        *((_door_arc(a), 8, -1.0) for a in np.linspace(-0.15, -0.9, 6)),
        ((-0.1, -0.45, 0.1), 10, 1.0),  # let go, back off
    ),
    "kettle": (
        ((0.0, -0.15, 0.1), 15, 1.0),
        ((0.0, -0.15, -0.05), 12, 1.0),
        ((0.0, 0.1, -0.05), 15, 1.0),
        ((0.0, 0.3, -0.05), 15, 1.0),  # pushed forward onto the back burner
        ((0.0, 0.0, 0.15), 10, 1.0),
    ),
    "light switch": (
        ((0.12, -0.1, 0.02), 15, 1.0),
        ((0.12, 0.07, 0.02), 10, 1.0),
        ((-0.2, 0.07, 0.02), 15, 1.0),
        ((-0.6, 0.07, 0.02), 20, 1.0),
        ((0.0, -0.15, 0.0), 10, 1.0),
    ),
    "slide cabinet": (
        ((-0.1, -0.1, 0.0), 15, 1.0),
        ((-0.08, 0.02, 0.0), 10, 1.0),
        ((0.25, 0.02, 0.0), 20, 1.0),
    ),
}
# failed variants for the reward report: stall short of every handle; do the first two and idle
FAILURES = {"stall": {"reach_only": True}, "half": {"stop_after": 2}}


class KitchenScript:
    """The scripted expert: the next unfinished subtask's waypoints (retried from its first if
    the script ends before the env counts it complete), tracked by damped least squares on the
    end-effector Jacobian of the observed joint angles (its own copy of the scene's model), a
    null-space pull towards the start posture, joint velocities as the action."""

    GAIN, SPEED, POSTURE, DAMPING = 8.0, 1.0, 0.1, 0.05

    def __init__(self, reach_only: bool = False, stop_after: int | None = None):
        self.reach_only, self.stop_after = reach_only, stop_after
        self.phase = 0
        self._model = None
        self.reset()

    def reset(self) -> None:
        self.phase = 0
        self._task = None
        self._step = 0
        self._origin = None
        self._posture = None

    def _load(self):
        import os

        import mujoco
        from gymnasium_robotics.envs.franka_kitchen import kitchen_env

        path = os.path.join(
            os.path.dirname(kitchen_env.__file__),
            "../assets/kitchen_franka/kitchen_assets/kitchen_env_model.xml",
        )
        self._mj = mujoco
        self._model = mujoco.MjModel.from_xml_path(path)
        self._data = mujoco.MjData(self._model)
        self._ee = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_SITE, END_EFFECTOR)

    def _waypoint(self, obs) -> tuple[np.ndarray, float]:
        done = np.asarray(obs["completed"]) > 0.5
        n_done = int(done.sum())
        if done.all() or (self.stop_after is not None and n_done >= self.stop_after):
            return np.asarray(obs["end_effector"], dtype=np.float64), 1.0  # hold still
        k = int(np.argmin(done))
        if self._task != k:
            self._task, self._step = k, 0
            handles = np.asarray(obs["handles"], dtype=np.float64).reshape(len(SUBTASKS), 3)
            self._origin = handles[k].copy()
        script = SCRIPTS[SUBTASKS[k]][:1] if self.reach_only else SCRIPTS[SUBTASKS[k]]
        total = sum(n for _, n, _ in script)
        t = self._step % total  # retried from its first waypoint when it ends
        self._step += 1
        for i, (offset, n, grip) in enumerate(script):
            if t < n:
                self.phase = 10 * k + i
                return self._origin + np.asarray(offset), grip
            t -= n
        raise AssertionError("unreachable")

    def __call__(self, obs) -> np.ndarray:
        if self._model is None:
            self._load()
        mj, m, d = self._mj, self._model, self._data
        q = np.asarray(obs["observation"], dtype=np.float64)[:N_ROBOT_QPOS]
        if self._posture is None:
            self._posture = q[:7].copy()
        target, grip = self._waypoint(obs)
        d.qpos[:N_ROBOT_QPOS] = q
        mj.mj_kinematics(m, d)
        mj.mj_comPos(m, d)
        jp = np.zeros((3, m.nv))
        mj.mj_jacSite(m, d, jp, None, self._ee)
        J = jp[:, :7]
        v = self.GAIN * (target - d.site_xpos[self._ee])
        speed = float(np.linalg.norm(v))
        if speed > self.SPEED:
            v *= self.SPEED / speed
        qd = J.T @ np.linalg.solve(J @ J.T + self.DAMPING**2 * np.eye(3), v)
        null = np.eye(7) - np.linalg.pinv(J) @ J
        qd += self.POSTURE * null @ (self._posture - q[:7])
        action = np.empty(9)
        action[:7] = qd / 2.0  # the env scales actions by 2 rad/s
        action[7:] = grip
        return np.clip(action, -1.0, 1.0)


def make_expert(kind: str = "expert") -> KitchenScript:
    """``expert`` or one of :data:`FAILURES`."""
    if kind == "expert":
        return KitchenScript()
    if kind not in FAILURES:
        raise ValueError(f"unknown script {kind!r}; expected expert or one of {sorted(FAILURES)}")
    return KitchenScript(**FAILURES[kind])


LOOKAT = (-0.35, 0.5, 2.15)
CAMERAS = {
    c.name: c
    for c in (
        CameraSpec("wide_view", 90.0, -30.0, 2.3, LOOKAT),
        CameraSpec("front", 90.0, -10.0, 1.7, LOOKAT),
        CameraSpec("left", 125.0, -25.0, 1.8, LOOKAT),
        CameraSpec("right", 55.0, -25.0, 1.8, LOOKAT),
        CameraSpec("top", 90.0, -65.0, 1.9, LOOKAT),
        CameraSpec("close_up", 100.0, -20.0, 1.2, (-0.45, 0.5, 2.05)),
    )
}

TASK = register(
    TaskSpec(
        name="franka_kitchen",
        title="Franka kitchen: microwave, kettle, light switch, slide cabinet (FrankaKitchen-v1)",
        scene=Scene(
            base_env="gymnasium_robotics.envs.franka_kitchen.kitchen_env:KitchenEnv",
            env="rmtl.tasks.franka_kitchen_env:KitchenTaskEnv",
            state_keys=("observation", "completed", "end_effector", "handles"),
            state_dim=STATE_DIM,
            obs_slices=SLICES,
            cameras=CAMERAS,
            lookat=LOOKAT,
            default_views=tuple(CAMERAS),
        ),
        chain=Chain(
            micro_tasks=(
                MicroTask(
                    "microwave",
                    "a robot arm pulling the microwave door open",
                    "open the microwave door",
                ),
                MicroTask(
                    "kettle",
                    "a robot arm moving the kettle onto the back left burner",
                    "move the kettle to the top-left burner",
                ),
                MicroTask(
                    "light",
                    "a robot arm sliding the light switch on",
                    "turn on the light switch",
                ),
                MicroTask(
                    "slide",
                    "a robot arm sliding the wall cabinet door open",
                    "open the slide cabinet",
                ),
            ),
            baseline_prompt="a robot arm in a kitchen",
            single_prompt="a robot arm that has opened the microwave, moved the kettle, turned "
            "on the light and opened the cabinet",
        ),
        rule=RuleSpec(
            select=rule,
            bins=(),
            text="the next unfinished subtask in chain order",
            check_bins=check_bins,
        ),
        success=Success(
            outcomes=outcomes,
            outcome_keys=("microwave", "kettle", "light_switch", "slide_cabinet"),
            text="all four subtasks completed in the episode (the env's own completions)",
            streak=1,
            horizon=280,
        ),
        starts=Starts(sample=sample_start, curriculum=STAGES),
        privileged=Privileged(
            progress=progress,
            oracle_bands=((-1.0, -0.75), (-0.75, -0.5), (-0.5, -0.25), (-0.25, 0.0)),
            dense=dense,
            make_expert=make_expert,
            failure_kinds=tuple(FAILURES),
        ),
        report=Report(
            features=report_features,
            dense_text="−(handle + joint distance of the next subtask)",
        ),
    )
)
