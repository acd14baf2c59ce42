"""``fetch_lift``: the paper's grasp-and-lift on ``FetchPickAndPlace-v4`` (the default task).

Micro-tasks approach, align, grasp; the rule bins the gripper-object distance; success is the grip
site within 2.5 cm of the cube centre with the cube 2 cm above its resting height, for two
consecutive steps; 40-step episodes. The goal the base env samples is not part of the task (its
marker is hidden).
"""

from __future__ import annotations

import numpy as np

from rmtl.tasks import fetch_common as fc
from rmtl.tasks import register
from rmtl.tasks.base import (
    Chain,
    Privileged,
    Report,
    RuleSpec,
    SceneFacts,
    Starts,
    StartState,
    StepContext,
    Success,
    TaskSpec,
)

APPROACH, ALIGN, GRASP = 0, 1, 2
SUCCESS_DISTANCE = 0.025
SUCCESS_LIFT = 0.02
# Bands keep the oracle from dropping when the active micro-task advances: every align reward is
# above every approach reward, and every grasp reward above every align one. Unbanded terms each in
# [-1, 0] made align pay worse than approach and the agent fled the cube (0% at 150k steps).
ORACLE_BANDS = ((-1.0, -0.6), (-0.6, -0.3), (-0.3, 0.0))

_S = fc.FETCH_SLICES


def distance_phase(distance: np.ndarray, bins: tuple[float, ...] = (0.04, 0.15)) -> np.ndarray:
    """(0, a] -> grasp, (a, b] -> align, (b, inf) -> approach (a distance of exactly 0 is grasp)."""
    a, b = bins
    d = np.asarray(distance)
    return np.where(d <= a, GRASP, np.where(d <= b, ALIGN, APPROACH)).astype(np.int64)


def rule(states: np.ndarray, bins: tuple[float, ...]) -> np.ndarray:
    """The lift task's rule: :func:`distance_phase` of the gripper-object distance."""
    return distance_phase(fc.gripper_object_distance(states), bins)


def success_parts(grip_pos, object_pos, rest_height: float) -> tuple[float, float, bool, bool]:
    """Distance, lift height, and the reached / lifted flags of one state."""
    dist = float(np.linalg.norm(np.asarray(grip_pos) - np.asarray(object_pos)))
    lift = float(np.asarray(object_pos)[2] - rest_height)
    return dist, lift, dist <= SUCCESS_DISTANCE, lift >= SUCCESS_LIFT


def outcomes(state: np.ndarray, ctx: StepContext) -> dict:
    dist, lift, reached, lifted = success_parts(
        state[_S["grip_pos"]], state[_S["object_pos"]], ctx["rest_height"]
    )
    return {
        "success": reached and lifted,
        "reached": reached,
        "grasped": ctx["grasped"],
        "lifted": lifted,
        "distance": dist,
        "lift_height": lift,
    }


def sample_start(rng: np.random.Generator, d: float, scene: SceneFacts) -> StartState:
    """Cube on the table, a goal anywhere in the box (unused), the gripper interpolated between 5 cm
    above the cube (d = 0, fingers open) and a random draw (d = 1)."""
    rest_height = float(scene["rest_height"])
    olo, ohi = fc.object_region()
    obj_xy = rng.uniform(olo, ohi)
    obj_pos = np.array([obj_xy[0], obj_xy[1], rest_height])
    goal = rng.uniform(fc.WORKSPACE_LOW, fc.WORKSPACE_HIGH)
    glo, ghi = fc.gripper_region()
    grip_draw = rng.uniform(glo, ghi)
    finger_draw = rng.uniform(0.0, fc.FINGER_OPEN)
    target = fc.interpolate_start(obj_pos + [0, 0, fc.ABOVE_CUBE], grip_draw, d, obj_pos)
    fingers = (1.0 - d) * fc.FINGER_OPEN + d * finger_draw
    return StartState(obj_pos, goal, target, fingers)


def progress(batch) -> np.ndarray:
    return fc.pick_progress(batch.states, batch.facts["grasped"], batch.facts["rest_height"])


def dense(batch) -> np.ndarray:
    return fc.gripper_object_distance(batch.states)


def report_features(states: np.ndarray, facts):
    return [
        ("gripper–object distance (m)", fc.gripper_object_distance(states)),
        (
            "cube lift above rest (m)",
            np.asarray(states)[:, _S["object_pos"]][:, 2] - facts["rest_height"],
        ),
    ]


# Perturbed pickers for failed episodes (reward report): miss the cube beside it, or drop it.
FAILURES = {
    "miss": {"offset": (0.0, 0.045, 0.0)},
    "drop": {"drop_after": 0},
}


def make_expert(kind: str = "expert") -> fc.ScriptedPicker:
    """``expert`` or one of :data:`FAILURES`."""
    if kind == "expert":
        return fc.ScriptedPicker()
    if kind not in FAILURES:
        raise ValueError(f"unknown picker {kind!r}; expected expert or one of {sorted(FAILURES)}")
    return fc.ScriptedPicker(**FAILURES[kind])


TASK = register(
    TaskSpec(
        name="fetch_lift",
        title="grasp the red cube and lift it (the paper's task)",
        scene=fc.fetch_scene(),
        chain=Chain(
            micro_tasks=fc.PICK_MICRO_TASKS,
            baseline_prompt="a robot gripper and a red cube on a table",
            single_prompt="a robot gripper lifting a red cube",
        ),
        rule=RuleSpec(
            select=rule,
            bins=(0.04, 0.15),
            text=(
                "gripper-object distance d: d <= {0} -> grasp, {0} < d <= {1} -> align, "
                "d > {1} -> approach"
            ),
            check_bins=fc.check_increasing(2, "grasp edge, align edge"),
        ),
        success=Success(
            outcomes=outcomes,
            outcome_keys=("reached", "grasped", "lifted"),
            text=(
                f"grip site within {SUCCESS_DISTANCE} m of the cube centre and the cube "
                f">= {SUCCESS_LIFT} m above its resting height"
            ),
            streak=2,
            horizon=40,
        ),
        starts=Starts(sample=sample_start, curriculum=fc.PAPER_STAGES),
        privileged=Privileged(
            progress=progress,
            oracle_bands=ORACLE_BANDS,
            dense=dense,
            make_expert=make_expert,
            failure_kinds=tuple(FAILURES),
        ),
        report=Report(features=report_features, dense_text="−‖g − o‖"),
    )
)
