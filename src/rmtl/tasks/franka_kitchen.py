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
There is no scripted expert: the reward report needs a policy's rollouts here (not built yet).
"""

from __future__ import annotations

import numpy as np

from rmtl.errors import RmtlError
from rmtl.tasks import register
from rmtl.tasks.base import MicroTask, StepContext, TaskSpec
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


def report_features(states: np.ndarray, rest_height: float):
    s = np.asarray(states)
    jd, hd = joint_distance(s), handle_distance(s)
    return [(f"{n}: joint distance to goal", jd[:, i]) for i, n in enumerate(SUBTASKS)] + [
        ("end effector to the next subtask's handle (m)", hd[np.arange(len(s)), rule(s, ())])
    ]


def sample_start(rng: np.random.Generator, d: float, rest_height: float) -> JointStart:
    """The first ``n`` subtasks of the chain already done (their joints at the goal), ``n`` from
    3 at d = 0 down to 0 at d = 1; the robot at the env's stock start."""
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


def make_expert(kind: str = "expert"):
    raise RmtlError(
        "task franka_kitchen has no scripted expert (joint-velocity control of four "
        "articulated subtasks); its reward report needs a trained policy's rollouts"
    )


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
        base_env="gymnasium_robotics.envs.franka_kitchen.kitchen_env:KitchenEnv",
        env="rmtl.tasks.franka_kitchen_env:KitchenTaskEnv",
        state_keys=("observation", "completed", "end_effector", "handles"),
        state_dim=STATE_DIM,
        obs_slices=SLICES,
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
        single_prompt="a robot arm that has opened the microwave, moved the kettle, turned on "
        "the light and opened the cabinet",
        rule=rule,
        rule_bins=(),
        rule_text="the next unfinished subtask in chain order",
        check_bins=check_bins,
        outcomes=outcomes,
        outcome_keys=("microwave", "kettle", "light_switch", "slide_cabinet"),
        success_text="all four subtasks completed in the episode (the env's own completions)",
        success_streak=1,
        horizon=280,
        sample_start=sample_start,
        curriculum=STAGES,
        progress=progress,
        oracle_bands=((-1.0, -0.75), (-0.75, -0.5), (-0.5, -0.25), (-0.25, 0.0)),
        dense=dense,
        dense_text="−(handle + joint distance of the next subtask)",
        report_features=report_features,
        make_expert=make_expert,
        failure_kinds=(),
        cameras=CAMERAS,
        lookat=LOOKAT,
        default_views=tuple(CAMERAS),
    )
)
