"""Facts of the Fetch table scene shared by the Fetch tasks: the observation layout, the
workspace box, start-state geometry, the camera bank, progress pieces and the scripted picker.

Every Fetch task of gymnasium-robotics observes the same 25-D state (gripper position, object
position, object - gripper, finger joints, object rotation, object linear velocity *relative to
the gripper* and angular velocity, gripper velocity, finger velocities: gymnasium-robotics'
``_get_obs`` subtracts the gripper's velocity from the object's); tasks with a goal append
``desired_goal`` (3) to it.
"""

from __future__ import annotations

import numpy as np

from rmtl.tasks.base import MicroTask, Scene
from rmtl.tasks.vocab import CameraSpec, CurriculumStage, VisualEdits

# -- the task state --------------------------------------------------------------------------
FETCH_SLICES = {
    "grip_pos": slice(0, 3),
    "object_pos": slice(3, 6),
    "object_rel_pos": slice(6, 9),  # object - gripper
    "fingers": slice(9, 11),
    "object_rot": slice(11, 14),
    "object_velp": slice(14, 17),  # relative to the gripper (upstream subtracts grip_velp)
    "object_velr": slice(17, 20),
    "grip_velp": slice(20, 23),
    "finger_vel": slice(23, 25),
}
FETCH_STATE_DIM = 25
# observation + desired_goal
GOAL_SLICES = {**FETCH_SLICES, "goal": slice(25, 28)}
GOAL_STATE_DIM = 28

# The object's resting height (centre) on the Fetch table (gymnasium-robotics' height_offset);
# state-only functions (the rule) need it; the env reports the exact value (tests compare).
REST_HEIGHT = 0.4247

# -- the workspace ---------------------------------------------------------------------------
# The workspace box (x, y, z), metres.
WORKSPACE_LOW = np.array([1.00, 0.35, 0.43])
WORKSPACE_HIGH = np.array([1.60, 1.15, 0.90])
# The arm misses gripper targets beyond x ~= 1.55 by 2.5-3.6 cm, so random gripper draws are clipped.
REACH_X_MAX = 1.55
# Table top: centre (1.3, 0.75), half sizes (0.25, 0.35).
TABLE_LOW = np.array([1.05, 0.40])
TABLE_HIGH = np.array([1.55, 1.10])
TABLE_MARGIN = 0.05
FINGER_OPEN = 0.05  # finger joint range is [0, 0.05] each
# d = 0 start of the pick tasks: 5 cm above the cube centre (at 4 cm the fingertips start 4 mm
# inside the cube).
ABOVE_CUBE = 0.05
# Keep-out around the cube for interpolated starts: within this horizontal radius the gripper never
# starts lower than ABOVE_CUBE over the cube centre. Open fingers reach ~7 cm to each side of the grip
# site and the cube's half-diagonal is 3.5 cm; at 6 cm a start 3 cm above the table clipped the cube.
CUBE_KEEPOUT_XY = 0.12


def object_region() -> tuple[np.ndarray, np.ndarray]:
    """Where the cube may start (x, y): the workspace box within the table top, less a margin."""
    low = np.maximum(WORKSPACE_LOW[:2], TABLE_LOW + TABLE_MARGIN)
    high = np.minimum(WORKSPACE_HIGH[:2], TABLE_HIGH - TABLE_MARGIN)
    return low, high


def gripper_region() -> tuple[np.ndarray, np.ndarray]:
    """Where a random gripper start may be (x, y, z): the workspace box clipped to the arm's reach."""
    high = WORKSPACE_HIGH.copy()
    high[0] = min(high[0], REACH_X_MAX)
    return WORKSPACE_LOW.copy(), high


def interpolate_start(
    above_cube: np.ndarray,
    random_draw: np.ndarray,
    d: float,
    object_pos: np.ndarray,
    keepout_xy: float = CUBE_KEEPOUT_XY,
    min_above: float = ABOVE_CUBE,
) -> np.ndarray:
    """The gripper start for difficulty ``d``, kept out of the cube.

    Linear interpolation between the easy start and the random draw; if the result lies over the
    cube (within ``keepout_xy``) it is raised to at least ``min_above`` above the cube centre so
    placing the gripper never touches the cube.
    """
    p = (1.0 - d) * above_cube + d * random_draw
    if np.linalg.norm(p[:2] - object_pos[:2]) < keepout_xy:
        p[2] = max(p[2], object_pos[2] + min_above)
    return p


# -- cameras ---------------------------------------------------------------------------------
LOOKAT = (1.3, 0.75, 0.42)
# The paper's six free cameras, in the paper's order.
FETCH_CAMERAS: dict[str, CameraSpec] = {
    c.name: c
    for c in (
        CameraSpec("wide_view", 132.0, -14.0, 1.5, LOOKAT),
        CameraSpec("front", 180.0, -20.0, 1.1, LOOKAT),
        CameraSpec("front_side", 45.0, -30.0, 1.2, LOOKAT),
        CameraSpec("isometric", 225.0, -35.0, 1.1, LOOKAT),
        CameraSpec("side", 90.0, -15.0, 1.2, LOOKAT),
        CameraSpec("close_up", 135.0, -25.0, 0.8, LOOKAT),
    )
}
PAPER_VIEWS = tuple(FETCH_CAMERAS)
# The spec fields every Fetch task shares: TaskSpec(..., **FETCH_SCENE).
FETCH_ENV = "rmtl.envs.fetch:FetchTaskEnv"
PICK_AND_PLACE_ENV = "gymnasium_robotics.envs.fetch.pick_and_place:MujocoFetchPickAndPlaceEnv"


FETCH_FACTS = ("rest_height", "grasped", "object_start")
"""What the Fetch env class reports each step beyond the task state: the cube's resting height
(its centre on the table), both finger pads in contact with the cube, where it started."""


def fetch_scene(
    base_env: str = PICK_AND_PLACE_ENV,
    goal: bool = False,
    visual: VisualEdits | None = None,
    default_views: tuple[str, ...] = PAPER_VIEWS,
) -> Scene:
    """The :class:`~rmtl.tasks.base.Scene` of a Fetch task, stating only what differs: its
    gymnasium-robotics env (default: pick-and-place's), whether the task state appends the goal
    (``desired_goal``: 28-D instead of 25-D), appearance edits, default views. The env class,
    the observation layout, the camera bank and where it looks are the Fetch scene's."""
    return Scene(
        base_env=base_env,
        env=FETCH_ENV,
        state_keys=("observation", "desired_goal") if goal else ("observation",),
        state_dim=GOAL_STATE_DIM if goal else FETCH_STATE_DIM,
        obs_slices=GOAL_SLICES if goal else FETCH_SLICES,
        cameras=FETCH_CAMERAS,
        lookat=LOOKAT,
        default_views=default_views,
        visual=visual or VisualEdits(),
        facts=FETCH_FACTS,
    )


# The paper's pick micro-tasks and prompts (the lift task's chain; pick-and-place adds transport).
PICK_MICRO_TASKS = (
    MicroTask(
        "approach",
        "a two-finger robot gripper with open jaws centered above a red cube",
        "bring the open gripper above the cube",
    ),
    MicroTask(
        "align",
        "a robot gripper pinching a red cube between two fingers",
        "lower it around the cube, fingers open",
    ),
    MicroTask(
        "grasp",
        "a robot gripper lifting a red cube between its fingers",
        "close the fingers on the cube and lift it",
    ),
)

# The paper's five curriculum stages (d, [d_min, d_max], threshold, min episodes).
PAPER_STAGES: tuple[CurriculumStage, ...] = (
    CurriculumStage(0.0, 0.0, 0.08, 0.5, 50),
    CurriculumStage(0.15, 0.08, 0.25, 0.5, 80),
    CurriculumStage(0.4, 0.25, 0.50, 0.45, 120),
    CurriculumStage(0.65, 0.50, 0.75, 0.4, 150),
    CurriculumStage(1.0, 0.75, 1.0, None, 0),
)


# -- progress pieces of the pick tasks (the oracle and the surrogate read them) ---------------
APPROACH_HEIGHT = 0.05  # approach aims 5 cm above the cube centre
APPROACH_SCALE = 0.5  # metres over which approach progress goes from 0 to 1
ALIGN_SCALE = 0.15
LIFT_SCALE = 0.05
CENTRE_TOL = 0.025  # the lift task's success distance


def pick_progress(states: np.ndarray, grasped: np.ndarray, rest_height: float) -> np.ndarray:
    """``(n, 3)`` approach / align / grasp progress in [0, 1] of a pick (lift task's definitions).

    approach: to a point 5 cm above the cube; align: to the grasp pose with open fingers; grasp:
    fingers on the cube, the grip centred on it, and lift height (counted only while centred: an
    ungated lift term let the worker lift cubes pinched at an edge, 3-4 cm off, forever).
    """
    s = np.asarray(states)
    obj = s[:, FETCH_SLICES["object_pos"]]
    rel = s[:, FETCH_SLICES["object_rel_pos"]]  # object - gripper
    grip = obj - rel
    above = obj + np.array([0.0, 0.0, APPROACH_HEIGHT])
    p_approach = 1.0 - np.clip(np.linalg.norm(grip - above, axis=-1) / APPROACH_SCALE, 0, 1)
    opening = np.clip(s[:, FETCH_SLICES["fingers"]].sum(-1) / (2 * FINGER_OPEN), 0, 1)
    p_align = (
        0.7 * (1.0 - np.clip(np.linalg.norm(rel, axis=-1) / ALIGN_SCALE, 0, 1)) + 0.3 * opening
    )
    lift = np.clip((obj[:, 2] - rest_height) / LIFT_SCALE, 0, 1)
    centred = np.clip((2 * CENTRE_TOL - np.linalg.norm(rel, axis=-1)) / CENTRE_TOL, 0, 1)
    p_grasp = 0.3 * np.asarray(grasped).astype(float) + 0.2 * centred + 0.5 * lift * centred
    return np.stack([p_approach, p_align, p_grasp], axis=1)


def gripper_object_distance(states: np.ndarray) -> np.ndarray:
    """``||object - gripper||`` per state."""
    return np.linalg.norm(np.asarray(states)[..., FETCH_SLICES["object_rel_pos"]], axis=-1)


def object_goal_distance(states: np.ndarray) -> np.ndarray:
    """``||object - goal||`` per task state with a goal (``GOAL_SLICES``)."""
    s = np.asarray(states)
    return np.linalg.norm(s[..., GOAL_SLICES["object_pos"]] - s[..., GOAL_SLICES["goal"]], axis=-1)


def check_increasing(n: int, what: str):
    """A ``check_bins`` for ``n`` strictly increasing positive edges."""

    def check(bins: tuple[float, ...]) -> str | None:
        b = tuple(bins)
        if len(b) != n:
            return f"need {n} edges ({what}), got {len(b)}"
        if not all(x > 0 for x in b) or any(b[i] >= b[i + 1] for i in range(n - 1)):
            return f"need 0 < {' < '.join(what.split(', '))}"
        return None

    return check


# -- the scripted picker ----------------------------------------------------------------------
HOVER = 0.05  # approach target above the cube centre
GAIN = 10.0  # action = GAIN * position error, clipped to [-1, 1] (action 1 = 5 cm)


class ScriptedPicker:
    """Stateful scripted pick from the privileged state; ``phase`` tells which stage it is in:
    0..3 = approach, align, grasp, lift (and 4 = transport to the goal, with ``transport``).

    Args:
        offset: Aim the align/grasp stages this far (metres, world frame) from the cube centre: a
            picker that closes its fingers beside the cube (a failed episode for the reward report).
        drop_after: Open the fingers after this many lift (or transport) steps (drops the cube).
        transport: After lifting ``transport_after`` steps, carry the cube to the goal (the state
            must hold the goal: ``GOAL_SLICES``).
    """

    def __init__(
        self,
        offset=(0.0, 0.0, 0.0),
        drop_after: int | None = None,
        transport: bool = False,
        transport_after: int = 2,
    ):
        self.offset = np.asarray(offset, dtype=np.float64)
        self.drop_after = drop_after
        self.transport = transport
        self.transport_after = transport_after
        self.reset()

    def reset(self):
        self.phase = 0
        self._closed_steps = 0
        self._lift_steps = 0

    def __call__(self, obs: dict) -> np.ndarray:
        s = obs["observation"]
        obj = s[FETCH_SLICES["object_pos"]]
        grip = obj - s[FETCH_SLICES["object_rel_pos"]]
        a = np.zeros(4)
        obj = obj + self.offset
        if self.phase == 0:
            err = obj + [0, 0, HOVER] - grip
            a[:3] = GAIN * err
            a[3] = 1.0
            if np.linalg.norm(err) < 0.01:
                self.phase = 1
        if self.phase == 1:
            err = obj - grip
            a[:3] = GAIN * err
            a[3] = 1.0
            if np.linalg.norm(err) < 0.008:
                self.phase = 2
        if self.phase == 2:
            a[:3] = GAIN * (obj - grip)
            a[3] = -1.0
            self._closed_steps += 1
            if self._closed_steps >= 3 or s[FETCH_SLICES["fingers"]].sum() < 0.052:
                self.phase = 3
        if self.phase == 3:
            a[:3] = [0.0, 0.0, 0.6]
            a[:2] = GAIN * (obj - grip)[:2]
            a[3] = -1.0
            self._lift_steps += 1
            if self.transport and self._lift_steps > self.transport_after:
                self.phase = 4
        if self.phase == 4:
            goal = np.asarray(obs["desired_goal"], dtype=np.float64)
            a[:3] = GAIN * (goal - obj)
            a[3] = -1.0
            self._lift_steps += 1
        if self.drop_after is not None and self.phase >= 3 and self._lift_steps > self.drop_after:
            a[:2] = 0.0
            a[3] = 1.0  # let go
        return np.clip(a, -1.0, 1.0)
