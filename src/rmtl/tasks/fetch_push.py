"""``fetch_push``: push the cube across the table to the goal (``FetchPush-v4``, fingers locked).

Three micro-tasks (docs/method.md, "Tasks"), the scripted pusher's own stages: *approach* -- bring
the gripper over the pushing pose, ``HOVER`` above it; *align* -- lower it to the pushing pose,
just behind the cube on the side away from the goal, at the cube's height; *push* -- drive the
cube onto the goal while staying behind it. The hover is there for collision avoidance: with
approach going straight to the pushing pose (the first design, two micro-tasks), the oracle
workers reached the pose through the cube and knocked it away (98% of the steps that moved a
failed episode's cube away from the goal were in approach). The rule reads the state alone.
Success is the environment's own: the cube within 5 cm of the goal, held for two consecutive
steps; 50-step episodes.

Reverse curriculum: d moves the goal from 8 cm ahead of the cube (d = 0: a 3 cm push from the
pushing pose) to the full random draw on the table, and the gripper from the pushing pose to a
random workspace draw (kept out of the cube).
"""

from __future__ import annotations

import numpy as np

from rmtl.tasks import fetch_common as fc
from rmtl.tasks import register
from rmtl.tasks.base import (
    Chain,
    MicroTask,
    Privileged,
    Report,
    RuleSpec,
    SceneFacts,
    Starts,
    StartState,
    StepContext,
    Success,
    TaskSpec,
    VisualEdits,
)

APPROACH, ALIGN, PUSH = 0, 1, 2
GOAL_DISTANCE = 0.05
BEHIND = 0.05  # the pushing pose: this far behind the cube centre, away from the goal
REACHED = 0.04
HOVER = 0.06  # approach aims this far above the pushing pose (the scripted pusher's hover)
OVER_POSE = 0.03  # the grip horizontally this close to the pushing pose: align (lower to it)
ALIGN_SCALE = 0.1  # metres over which align progress goes from 0 to 1
MOVED = 0.02
# The pick-and-place arm's home: FetchPush-v4's own is 3.6 mm further in x (1.3455, 0.7490).
# Kept (every push result was measured with it); docs/method.md says so, with the second
# departure: the cube is drawn over the whole square, without upstream's redraw of cubes within
# 0.1 m of the gripper's home (the gripper starts elsewhere at d = 1; starts inside the cube are
# raised above it).
HOME_XY = np.array([1.3419, 0.7491])
RANGE = 0.15  # object and goal within this of the arm's home (gymnasium-robotics' ranges)
GOAL_MIN_DISTANCE = 0.08
KEEPOUT_XY = 0.06  # starts this close to the cube are raised above it
PUSH_SCALE = 0.3
APPROACH_SCALE = 0.5
ORACLE_BANDS = ((-1.0, -0.7), (-0.7, -0.5), (-0.5, 0.0))

_S = fc.GOAL_SLICES


def push_direction(states: np.ndarray) -> np.ndarray:
    """Unit horizontal direction from the cube to the goal, ``(..., 3)`` (z = 0)."""
    s = np.asarray(states)
    v = s[..., _S["goal"]] - s[..., _S["object_pos"]]
    v = v * np.array([1.0, 1.0, 0.0])
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-6)


def pushing_pose(states: np.ndarray) -> np.ndarray:
    """Where the grip site pushes from: ``BEHIND`` behind the cube centre, at its height."""
    s = np.asarray(states)
    return s[..., _S["object_pos"]] - BEHIND * push_direction(s)


def grip_to_pose(states: np.ndarray) -> np.ndarray:
    """``grip - pushing pose``, ``(..., 3)``: the rule and the two distances below read it."""
    s = np.asarray(states)
    return s[..., _S["grip_pos"]] - pushing_pose(s)


def pose_distance(states: np.ndarray) -> np.ndarray:
    return np.linalg.norm(grip_to_pose(states), axis=-1)


def over_pose_distance(states: np.ndarray) -> np.ndarray:
    """Horizontal distance of the grip to the pushing pose."""
    return np.linalg.norm(grip_to_pose(states)[..., :2], axis=-1)


def rule(states: np.ndarray, bins: tuple[float, ...]) -> np.ndarray:
    """p = distance of the grip to the pushing pose, h = its horizontal distance to it:
    p <= a -> push; h <= b -> align; else approach."""
    a, b = bins
    v = grip_to_pose(states)
    align = np.where(np.linalg.norm(v[..., :2], axis=-1) <= b, ALIGN, APPROACH)
    return np.where(np.linalg.norm(v, axis=-1) <= a, PUSH, align).astype(np.int64)


def check_bins(bins: tuple[float, ...]) -> str | None:
    b = tuple(bins)
    if len(b) != 2:
        return f"need 2 edges (push edge, over-the-pose edge), got {len(b)}"
    if not all(x > 0 for x in b):
        return "need a push edge > 0 and an over-the-pose edge > 0"
    return None


def outcomes(state: np.ndarray, ctx: StepContext) -> dict:
    obj, goal = state[_S["object_pos"]], state[_S["goal"]]
    goal_dist = float(np.linalg.norm(obj - goal))
    pose = float(pose_distance(state[None])[0])
    moved = float(np.linalg.norm(obj - ctx["object_start"]))
    return {
        "success": goal_dist < GOAL_DISTANCE,
        "reached": pose <= REACHED,
        "moved": moved >= MOVED,
        "pose_distance": pose,
        "goal_distance": goal_dist,
    }


def sample_start(rng: np.random.Generator, d: float, scene: SceneFacts) -> StartState:
    rest_height = float(scene["rest_height"])
    obj_xy = HOME_XY + rng.uniform(-RANGE, RANGE, size=2)
    obj = np.array([obj_xy[0], obj_xy[1], rest_height])
    goal_xy = HOME_XY + rng.uniform(-RANGE, RANGE, size=2)
    v = goal_xy - obj_xy
    n = float(np.linalg.norm(v))
    u = v / n if n > 1e-6 else np.array([1.0, 0.0])
    far = max(n, GOAL_MIN_DISTANCE)
    length = GOAL_MIN_DISTANCE + d * (far - GOAL_MIN_DISTANCE)
    goal = np.array([*(obj_xy + u * length), rest_height])
    pose = obj - BEHIND * 1.2 * np.array([u[0], u[1], 0.0])  # 6 cm behind: clear of the cube
    glo, ghi = fc.gripper_region()
    grip_draw = rng.uniform(glo, ghi)
    target = fc.interpolate_start(pose, grip_draw, d, obj, keepout_xy=KEEPOUT_XY, min_above=0.06)
    return StartState(obj, goal, target, 0.0)


def progress(batch) -> np.ndarray:
    """approach: closeness to the hover point over the pushing pose; align: closeness to the
    pushing pose; push: the cube's closeness to the goal (70%) and the grip staying at the pushing
    pose (30%)."""
    s = np.asarray(batch.states)
    grip, pose = s[:, _S["grip_pos"]], pushing_pose(s)
    p = np.linalg.norm(grip - pose, axis=-1)
    hover = np.linalg.norm(grip - (pose + [0.0, 0.0, HOVER]), axis=-1)  # to over the pose
    p_approach = 1.0 - np.clip(hover / APPROACH_SCALE, 0, 1)
    p_align = 1.0 - np.clip(p / ALIGN_SCALE, 0, 1)
    at_pose = np.clip((2 * REACHED - p) / REACHED, 0, 1)
    cube = 1.0 - np.clip(fc.object_goal_distance(s) / PUSH_SCALE, 0, 1)
    p_push = 0.3 * at_pose + 0.7 * cube
    return np.stack([p_approach, p_align, p_push], axis=1)


def dense(batch) -> np.ndarray:
    """||gripper - pushing pose|| + ||object - goal||."""
    return pose_distance(batch.states) + fc.object_goal_distance(batch.states)


def report_features(states: np.ndarray, facts):
    return [
        ("gripper–pushing-pose distance (m)", pose_distance(states)),
        ("gripper–pushing-pose horizontal distance (m)", over_pose_distance(states)),
        ("cube–goal distance (m)", fc.object_goal_distance(states)),
    ]


GAIN = fc.GAIN


class ScriptedPusher:
    """Above the pushing pose, down to it, then push towards the goal (phases 0, 1, 2: the
    micro-tasks approach, align, push).

    Args:
        lateral: Aim this far (metres) to the side of the pushing pose (misses the cube's centre).
        stall: Stop once at the pushing pose (never pushes).
        direct: Go straight to the pushing pose, not over the cube (knocks it when the gripper
            starts on the goal side).
    """

    def __init__(self, lateral: float = 0.0, stall: bool = False, direct: bool = False):
        self.lateral = float(lateral)
        self.stall = stall
        self.direct = direct
        self.reset()

    def reset(self):
        self.phase = 1 if self.direct else 0

    def __call__(self, obs: dict) -> np.ndarray:
        s = np.concatenate([obs["observation"], obs["desired_goal"]])
        grip = s[_S["grip_pos"]]
        u = push_direction(s)
        side = np.array([-u[1], u[0], 0.0]) * self.lateral
        pose = pushing_pose(s) + side
        a = np.zeros(4)
        if self.phase == 0:
            err = pose + [0.0, 0.0, HOVER] - grip
            a[:3] = GAIN * err
            if np.linalg.norm(err) < 0.015:
                self.phase = 1
        if self.phase == 1:
            err = pose - grip
            a[:3] = GAIN * err
            if np.linalg.norm(err) < 0.01:
                self.phase = 2
        if self.phase == 2:
            if self.stall:
                return np.zeros(4)
            a[:3] = GAIN * (pose + 0.03 * u - grip)
        return np.clip(a, -1.0, 1.0)


FAILURES = {"miss": {"lateral": 0.05}, "stall": {"stall": True}, "direct": {"direct": True}}


def make_expert(kind: str = "expert") -> ScriptedPusher:
    if kind == "expert":
        return ScriptedPusher()
    if kind not in FAILURES:
        raise ValueError(f"unknown pusher {kind!r}; expected expert or one of {sorted(FAILURES)}")
    return ScriptedPusher(**FAILURES[kind])


TASK = register(
    TaskSpec(
        name="fetch_push",
        title="push the red cube across the table onto the green target",
        scene=fc.fetch_scene(
            base_env="gymnasium_robotics.envs.fetch.push:MujocoFetchPushEnv",
            goal=True,
            visual=VisualEdits(show_goal=True),
        ),
        chain=Chain(
            micro_tasks=(
                MicroTask(
                    "approach",
                    "a robot gripper raised above the table behind a red cube, away from the "
                    "green target",
                    "bring the gripper over the pushing pose, above the table",
                ),
                MicroTask(
                    "align",
                    "a robot gripper low on the table just behind a red cube, on the side away "
                    "from the green target",
                    "lower it to the pushing pose behind the cube",
                ),
                MicroTask(
                    "push",
                    "a robot gripper pushing a red cube onto the green target",
                    "push the cube onto the goal, staying behind it",
                ),
            ),
            baseline_prompt="a robot gripper, a red cube and a green target on a table",
            single_prompt="a robot gripper pushing a red cube to the green target",
        ),
        rule=RuleSpec(
            select=rule,
            bins=(REACHED, OVER_POSE),
            text=(
                f"p = distance of the grip to the pushing pose ({BEHIND} m behind the cube, "
                "away from the goal), h = its horizontal distance to it: p <= {0} -> push; "
                "h <= {1} -> align; else approach"
            ),
            check_bins=check_bins,
        ),
        success=Success(
            outcomes=outcomes,
            outcome_keys=("reached", "moved"),
            text=f"the cube within {GOAL_DISTANCE} m of the goal (the environment's own)",
            streak=2,
            horizon=50,
        ),
        starts=Starts(sample=sample_start, curriculum=fc.PAPER_STAGES),
        privileged=Privileged(
            progress=progress,
            oracle_bands=ORACLE_BANDS,
            dense=dense,
            make_expert=make_expert,
            failure_kinds=tuple(FAILURES),
        ),
        report=Report(features=report_features, dense_text="−(‖g − pose‖ + ‖o − goal‖)"),
    )
)
