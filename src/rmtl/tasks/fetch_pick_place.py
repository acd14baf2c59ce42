"""``fetch_pick_place``: the environment's own task -- pick the cube and place it at the goal.

``FetchPickAndPlace-v4`` with its goal sampled as gymnasium-robotics samples it (within 15 cm of
the arm's home position over the table; on the table or, half the time, up to 45 cm in the air),
four micro-tasks (approach, align, grasp, transport), the goal marker visible as a small green
sphere, and success the environment's own: the cube within 5 cm of the goal, here held for two
consecutive steps. 50-step episodes (gymnasium's horizon for this env).

The rule extends the lift task's distance bins: once the cube is held -- the grip within the grasp
edge and the cube either off the table by the lift edge or already near the goal -- the active
micro-task is transport. "Near the goal" keeps a cube that is being set down on a goal on the
table in transport: with the lift edge alone the rule fell back to grasp there, a lower reward
band one step before success (measured: 9% at 400k steps; on 40 seeds at 350k, table goals 4%). The task
state is the 25-D observation plus the goal, so the rule, the manager and the oracle see it.

Reverse curriculum: difficulty d moves the goal from 10 cm straight above the cube (d = 0: a
grasp-and-lift) to the full random draw (d = 1), and the gripper from 5 cm above the cube to a
random workspace draw, as in the lift task; the goal never starts within 8 cm of the cube.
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

APPROACH, ALIGN, GRASP, TRANSPORT = 0, 1, 2, 3
GOAL_DISTANCE = 0.05  # gymnasium-robotics' distance_threshold
REACH_DISTANCE = 0.025
LIFTED = 0.02
# gymnasium-robotics samples goals within target_range of the arm's home grip position
HOME_XY = np.array([1.3419, 0.7491])
TARGET_RANGE = 0.15
AIR_MAX = 0.45  # goals in the air: up to this far above the table, half of the time
GOAL_START_ABOVE = 0.10  # d = 0: the goal this far straight above the cube
GOAL_MIN_DISTANCE = 0.08  # no start within this of the goal (it would start solved)
# A held cube this close to the goal is in transport, lifted or not. Below GOAL_MIN_DISTANCE, so
# no start puts a cube held at rest in transport: at 0.10 (the d = 0 goal's height) the easiest
# stage skipped grasp and its lift shaping and learned nothing in 95k steps (docs/tasks).
NEAR_GOAL = 0.06
TRANSPORT_SCALE = 0.4  # metres over which transport progress goes from 0 to 1
ORACLE_BANDS = ((-1.0, -0.7), (-0.7, -0.45), (-0.45, -0.2), (-0.2, 0.0))

_S = fc.GOAL_SLICES


def rule(states: np.ndarray, bins: tuple[float, ...]) -> np.ndarray:
    """d = gripper-object distance, h = cube height above the table, g = cube-goal distance:
    d <= a and (h >= c or g <= r) -> transport; d <= a -> grasp; a < d <= b -> align;
    d > b -> approach. A fifth value o (opt-in) narrows align to a grip horizontally within o of
    the cube (over it); beside it, approach (to above the cube) instead."""
    a, b, c, *rest = bins
    r = rest[0] if rest else 0.0  # three thresholds: no near-goal clause (runs made before it)
    s = np.asarray(states)
    d = fc.gripper_object_distance(s)
    lifted = s[..., _S["object_pos"]][..., 2] - fc.REST_HEIGHT >= c
    held = lifted | (fc.object_goal_distance(s) <= r)
    grasp = np.where(held, TRANSPORT, GRASP)
    align = d <= b
    if len(rest) > 1:
        over = np.linalg.norm(s[..., _S["object_rel_pos"]][..., :2], axis=-1) <= rest[1]
        align = align & over
    return np.where(d <= a, grasp, np.where(align, ALIGN, APPROACH)).astype(np.int64)


def check_bins(bins: tuple[float, ...]) -> str | None:
    b = tuple(bins)
    if len(b) not in (3, 4, 5):
        return (
            f"need 4 values (grasp edge, align edge, lift edge, near-goal edge; 3: no near-goal "
            f"clause; 5: and an over-the-cube edge for align), got {len(b)}"
        )
    if not 0 < b[0] < b[1] or b[2] <= 0 or (len(b) >= 4 and b[3] < 0):
        return "need 0 < grasp edge < align edge, a lift edge > 0 and a near-goal edge >= 0"
    if len(b) == 5 and b[4] <= 0:
        return "need an over-the-cube edge > 0"
    return None


def outcomes(state: np.ndarray, ctx: StepContext) -> dict:
    grip, obj, goal = state[_S["grip_pos"]], state[_S["object_pos"]], state[_S["goal"]]
    dist = float(np.linalg.norm(grip - obj))
    lift = float(obj[2] - ctx["rest_height"])
    goal_dist = float(np.linalg.norm(obj - goal))
    return {
        "success": goal_dist < GOAL_DISTANCE,
        "reached": dist <= REACH_DISTANCE,
        "grasped": ctx["grasped"],
        "lifted": lift >= LIFTED,
        "distance": dist,
        "lift_height": lift,
        "goal_distance": goal_dist,
    }


def _goal_draw(rng: np.random.Generator, rest_height: float) -> np.ndarray:
    """gymnasium-robotics' goal: around the arm's home, on the table or (p = 0.5) in the air."""
    xy = HOME_XY + rng.uniform(-TARGET_RANGE, TARGET_RANGE, size=2)
    z = rest_height + (rng.uniform(0.0, AIR_MAX) if rng.uniform() < 0.5 else 0.0)
    return np.array([xy[0], xy[1], z])


def sample_start(rng: np.random.Generator, d: float, scene: SceneFacts) -> StartState:
    rest_height = float(scene["rest_height"])
    olo, ohi = fc.object_region()
    obj_xy = rng.uniform(olo, ohi)
    obj = np.array([obj_xy[0], obj_xy[1], rest_height])
    draw = _goal_draw(rng, rest_height)
    for _ in range(100):  # a goal the cube starts on would be solved before any step
        if np.linalg.norm(draw - obj) >= GOAL_MIN_DISTANCE:
            break
        draw = _goal_draw(rng, rest_height)
    goal = (1.0 - d) * (obj + [0.0, 0.0, GOAL_START_ABOVE]) + d * draw
    if np.linalg.norm(goal - obj) < GOAL_MIN_DISTANCE:
        goal[2] = max(goal[2], obj[2] + GOAL_MIN_DISTANCE)
    glo, ghi = fc.gripper_region()
    grip_draw = rng.uniform(glo, ghi)
    finger_draw = rng.uniform(0.0, fc.FINGER_OPEN)
    target = fc.interpolate_start(obj + [0, 0, fc.ABOVE_CUBE], grip_draw, d, obj)
    fingers = (1.0 - d) * fc.FINGER_OPEN + d * finger_draw
    return StartState(obj, goal, target, fingers)


def progress(batch) -> np.ndarray:
    """approach / align / grasp as the lift task; transport: the cube's closeness to the goal,
    counted only while the grip is centred on the cube (carried, not pushed or thrown)."""
    s = np.asarray(batch.states)
    pick = fc.pick_progress(s, batch.facts["grasped"], batch.facts["rest_height"])
    rel = np.linalg.norm(s[:, _S["object_rel_pos"]], axis=-1)
    centred = np.clip((2 * fc.CENTRE_TOL - rel) / fc.CENTRE_TOL, 0, 1)
    near = 1.0 - np.clip(fc.object_goal_distance(s) / TRANSPORT_SCALE, 0, 1)
    return np.concatenate([pick, (centred * near)[:, None]], axis=1)


def dense(batch) -> np.ndarray:
    """||gripper - object|| + ||object - goal||."""
    return fc.gripper_object_distance(batch.states) + fc.object_goal_distance(batch.states)


def report_features(states: np.ndarray, facts):
    return [
        ("gripper–object distance (m)", fc.gripper_object_distance(states)),
        ("cube–goal distance (m)", fc.object_goal_distance(states)),
    ]


FAILURES = {
    "miss": {"offset": (0.0, 0.045, 0.0), "transport": True},
    "drop": {"transport": True, "drop_after": 3},  # lets go as the carry starts
}


def make_expert(kind: str = "expert") -> fc.ScriptedPicker:
    if kind == "expert":
        return fc.ScriptedPicker(transport=True)
    if kind not in FAILURES:
        raise ValueError(f"unknown picker {kind!r}; expected expert or one of {sorted(FAILURES)}")
    return fc.ScriptedPicker(**FAILURES[kind])


TASK = register(
    TaskSpec(
        name="fetch_pick_place",
        title="pick the red cube and place it at the green target (table or air)",
        scene=fc.fetch_scene(goal=True, visual=VisualEdits(show_goal=True)),
        chain=Chain(
            micro_tasks=(
                *fc.PICK_MICRO_TASKS,
                MicroTask(
                    "transport",
                    "a robot gripper moving the red cube to the green target",
                    "carry the cube to the goal",
                ),
            ),
            baseline_prompt="a robot gripper, a red cube and a green target on a table",
            single_prompt="a robot gripper placing a red cube at the green target",
        ),
        rule=RuleSpec(
            select=rule,
            bins=(0.04, 0.15, LIFTED, NEAR_GOAL),
            text=(
                "gripper-object distance d, cube height h above the table, cube-goal distance "
                "g: d <= {0} and (h >= {2} or g <= {3}) -> transport, d <= {0} -> grasp, "
                "{0} < d <= {1} -> align, d > {1} -> approach (a fifth value o: align only "
                "with the grip horizontally within o of the cube)"
            ),
            check_bins=check_bins,
        ),
        success=Success(
            outcomes=outcomes,
            outcome_keys=("reached", "grasped", "lifted"),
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
        report=Report(features=report_features, dense_text="−(‖g − o‖ + ‖o − goal‖)"),
    )
)
