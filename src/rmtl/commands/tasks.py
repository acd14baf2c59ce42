"""``rmtl tasks``: list the tasks: micro-tasks, prompts, rule, success."""

from __future__ import annotations

from rmtl.errors import RmtlError


def add_parser(sub) -> None:
    p = sub.add_parser(
        "tasks",
        help="list the tasks: micro-tasks, prompts, rule, success",
        description="Every task rmtl knows (the config key `task`), with its micro-tasks and "
        "their prompts, the rule that picks the active one, success and horizon.",
    )
    p.add_argument("name", nargs="?", default=None, help="show only this task")


def describe_task(task) -> str:
    """``rmtl tasks``' block for one task."""
    lines = [f"{task.name}: {task.title}", f"  env: {task.base_env.split(':')[-1]}"]
    lines.append(f"  micro-tasks (K = {task.n_phases}):")
    for i, m in enumerate(task.micro_tasks):
        what = f" -- {m.description}" if m.description else ""
        lines.append(f"    {i} {m.name}{what}")
        lines.append(f'      prompt: "{m.prompt}"')
    lines.append(f'  baseline prompt: "{task.baseline_prompt}"')
    lines.append(f'  single prompt: "{task.single_prompt}"')
    lines.append(f"  rule (selector.bins = {list(task.rule_bins)}): {task.describe_rule()}")
    lines.append(
        f"  success: {task.success_text}, for {task.success_streak} consecutive steps; "
        f"horizon {task.horizon} steps"
    )
    lines.append(f"  outcomes: {', '.join(task.outcome_keys)}")
    lines.append(
        f"  curriculum: {len(task.curriculum)} stages; views: {', '.join(task.default_views)}"
    )
    return "\n".join(lines)


def run(args) -> int:
    from rmtl.tasks import UnknownTaskError, get_task, task_names

    try:
        names = [args.name] if args.name else task_names()
        blocks = [describe_task(get_task(n)) for n in names]
    except UnknownTaskError as exc:  # a TaskModuleError (RMTL_TASKS that fails) is one too
        raise RmtlError(str(exc)) from None
    print("\n\n".join(blocks))
    return 0
