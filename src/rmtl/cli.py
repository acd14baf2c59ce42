"""The ``rmtl`` command line.

Subcommands: ``tasks`` (the tasks, their micro-tasks, prompts, rule and success), ``render``
(look at the cameras and the visual domain), ``score`` (the VLM reward along a scripted episode),
``train`` (Stage 1; Stage 2 with ``--worker``), ``eval`` (paired-seed evaluation), ``compare``
(the 4-way table), ``sweep`` (a grid of runs on Ray Tune), ``config`` (print a resolved preset).
A bad argument or config value is one line on stderr and exit code 2; a write the filesystem
refuses (full disk, read-only mount, permissions) is one line naming the path and exit code 1.
"""

from __future__ import annotations

import argparse
import sys

from rmtl.errors import ClusterError, FilesystemError, RmtlError, ScorerError

EXIT_USAGE = 2
EXIT_FILESYSTEM = 1  # the disk or the filesystem refused a write (full, read-only, permission)
# exit 1: the environment (disk, scorer, cluster), not the input
ENVIRONMENT_ERRORS = (FilesystemError, ScorerError, ClusterError)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _add_set(p: argparse.ArgumentParser, flag: str, dest: str, help: str) -> None:
    """A repeatable ``KEY=VALUE`` config override option."""
    p.add_argument(flag, dest=dest, action="append", default=[], metavar="KEY=VALUE", help=help)


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "config",
        nargs="?",
        default="smoke",
        help="preset name (smoke, oracle, paper/stage1_rmtl, ...) or a YAML path",
    )
    _add_set(
        p,
        "--set",
        "overrides",
        "override a config value, e.g. --set ppo.learning_rate=1e-4 (repeatable)",
    )


def _shipped_sweeps() -> list[str]:
    from pathlib import Path

    here = Path(__file__).resolve().parent / "configs" / "sweeps"
    return sorted(p.stem for p in here.glob("*.yaml"))


def _show_defaults(parser: argparse.ArgumentParser) -> None:
    """Every option's help ends with its default, unless it already says it or has none."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    for sp in [parser, *(c for a in subs for c in a.choices.values())]:
        for a in sp._actions:
            d = a.default
            if a.help in (None, argparse.SUPPRESS) or isinstance(a, argparse._HelpAction):
                continue
            if d is None or d is False or d is argparse.SUPPRESS or d == []:
                continue
            if "default" not in a.help:
                a.help += " (default: %(default)s)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="rmtl",
        description="RMTL: RL for manipulation with per-micro-task, multi-view VLM rewards.",
    )
    from rmtl import __version__

    parser.add_argument("--version", action="version", version=f"rmtl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser(
        "tasks",
        help="list the tasks: micro-tasks, prompts, rule, success",
        description="Every task rmtl knows (the config key `task`), with its micro-tasks and "
        "their prompts, the rule that picks the active one, success and horizon.",
    )
    p.add_argument("name", nargs="?", default=None, help="show only this task")

    p = sub.add_parser(
        "render",
        help="write the camera views of one reset (PNG) or an episode (GIF/MP4)",
        description="Render every configured view of one reset side by side, labelled; with "
        "--episode, a short animation of a scripted or random episode.",
    )
    p.add_argument("--difficulty", type=float, default=1.0, help="start difficulty d in [0, 1]")
    p.add_argument("--seed", type=int, default=0, help="reset seed")
    p.add_argument(
        "--out", default="views.png", help="output file (.png; .gif/.mp4 with --episode)"
    )
    p.add_argument(
        "--episode",
        choices=["scripted", "random"],
        default=None,
        help="render a whole episode driven by the scripted picker or random actions",
    )
    p.add_argument("--resolution", type=int, default=224, help="per-view size in pixels")
    p.add_argument(
        "--views", default=None, help="comma-separated camera names (default: the task's views)"
    )
    p.add_argument("--task", default=None, help="task to render (default: fetch_lift; rmtl tasks)")
    p.add_argument("--no-visual-domain", action="store_true", help="stock Fetch appearance")

    p = sub.add_parser(
        "score",
        help="plot the VLM reward along a scripted pick",
        description="Run one scripted pick (approach, align, grasp, lift) and plot per-view VLM "
        "scores, their mean and the shaped reward, with the active micro-task as background bands "
        "and -||g - o|| for reference.",
    )
    _add_config_args(p)
    p.add_argument("--episode", choices=["scripted"], default="scripted", help="trajectory source")
    p.add_argument("--seed", type=int, default=0, help="reset seed")
    p.add_argument("--difficulty", type=float, default=1.0, help="start difficulty d")
    p.add_argument("--out", default="reward.png", help="output plot (PNG); a .json sits beside it")

    p = sub.add_parser(
        "reward-report",
        help="measure whether a VLM reward is learnable (VOC, AUROC, ranking, clipping)",
        description="Roll out scripted expert, failed and time-reversed episodes through the "
        "training reward path, embed their frames once, and report per micro-task reward-quality "
        "metrics with 95% bootstrap intervals for the config and for one-factor variants "
        "(single prompt, wide_view only, alpha 0..1, each shaping mode). Writes report.json, "
        "report.md and the alpha / multi-view figures.",
    )
    _add_config_args(p)
    p.add_argument("--episodes", type=int, default=20, help="expert episodes (as many failed)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0 (episode i: seed+i)")
    p.add_argument("--difficulty", type=float, default=1.0, help="start difficulty d")
    p.add_argument(
        "--variants",
        default=None,
        help="comma-separated variant names (default: all; e.g. base,single_prompt,alpha=0.5)",
    )
    p.add_argument("--alphas", default=None, help="alphas of the sweep (default 0,0.1,...,1)")
    p.add_argument("--bootstrap", type=int, default=1000, help="bootstrap resamples (0: none)")
    p.add_argument(
        "--recorded",
        default=None,
        metavar="DIR",
        help="report on recorded episodes in DIR (NAME.npz, or NAME[.VIEW].mp4 + NAME.json; "
        "docs/recorded_episodes.md) instead of simulating the task's; the config gives the "
        "model, prompts and shaping",
    )
    p.add_argument(
        "--save-episodes",
        default=None,
        metavar="DIR",
        help="also write the simulated episodes (frames, micro-tasks, progress) to DIR in the "
        "recorded format",
    )

    p = sub.add_parser(
        "distill",
        help="train a small student image encoder from a teacher VLM (rewards that read pixels)",
        description="Collect rendered frames of every view from the task's scripted expert, its "
        "failures, noisy and random rollouts across start difficulties; label them with the "
        "teacher's image embeddings; train a small open_clip image tower (random init) + linear "
        "head to match the teacher's standardised prompt cosines. DIR becomes a student folder "
        "(model.safetensors + config.json) that any preset loads with vlm.pretrained=DIR. The "
        "student of the PRIVILEGED surrogate is labelled DISTILLED from a PRIVILEGED teacher.",
    )
    p.add_argument(
        "teacher",
        nargs="?",
        default="surrogate",
        help="preset whose VLM is the teacher (default: surrogate, PRIVILEGED; with weights: "
        "paper/stage1_rmtl)",
    )
    _add_set(
        p,
        "--set",
        "overrides",
        "override a config value: distill.* for the student and data (rmtl config surrogate "
        "--docs lists them), anything else for the teacher (repeatable)",
    )
    p.add_argument("--out", required=True, help="the student folder to write")
    p.add_argument("--resume", action="store_true", help="continue a killed distillation in --out")
    p.add_argument(
        "--policy",
        default=None,
        metavar="RUN",
        help="with --resume: the on-policy refresh -- roll out RUN's trained policy "
        "(distill.policy_episodes), label the frames with the teacher, fine-tune the student on "
        "all the data (distill.refresh_epochs); the student before it stays in DIR/before-refresh",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")

    p = sub.add_parser(
        "train",
        help="train a Stage-1 worker (rule selector), or with --worker a Stage-2 manager",
        description="Stage 1: PPO worker with the distance-rule selector, VLM (or baseline) "
        "reward, reverse curriculum, periodic evaluation and checkpoints. Stage 2 "
        "(`rmtl train stage2 --worker RUN_DIR`): a learned micro-task manager over that worker "
        "(BC warm start from the rule, then REINFORCE; the worker's actor frozen at first).",
    )
    _add_config_args(p)
    p.add_argument(
        "--resume",
        metavar="RUN_DIR",
        default=None,
        help="continue a run from its latest checkpoint",
    )
    p.add_argument(
        "--worker",
        metavar="RUN[@STEP]",
        default=None,
        help="Stage 2: the Stage-1 worker: a run directory (its newest checkpoint), RUN@STEP "
        "(the checkpoint at that env step, e.g. RUN@560k, the paper's worker) or a checkpoint "
        "folder; CONFIG is then a Stage-2 preset (default `stage2`: the one made for the "
        "worker's preset)",
    )

    p = sub.add_parser(
        "eval",
        help="evaluate a checkpoint on paired seeds",
        description="Paired-seed evaluation: episode i gets the same initial state for every "
        "policy evaluated. Prints success with a 95% interval and the behaviour breakdown.",
    )
    p.add_argument(
        "target",
        help="run directory or checkpoint folder; RUN@STEP (e.g. RUN@560k) takes the run's "
        "checkpoint at that env step",
    )
    p.add_argument("--episodes", type=int, default=1000, help="number of episodes")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0 (episode i uses seed+i)")
    p.add_argument("--difficulty", type=float, default=1.0, help="start difficulty d")
    p.add_argument(
        "--selector",
        choices=["run", "rule", "manager"],
        default="run",
        help="micro-task selector: the run's own (default; a Stage-2 run's manager), the "
        "distance rule, or the run's manager (an error for a rule run)",
    )
    p.add_argument("--n-envs", type=int, default=8, help="parallel evaluation envs")
    p.add_argument(
        "--deterministic",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="use the policy mean",
    )
    p.add_argument("--json", dest="json_out", default=None, help="write results to this JSON file")
    p.add_argument(
        "--video", type=int, default=0, metavar="N", help="also write a GIF of the first N episodes"
    )

    p = sub.add_parser(
        "compare",
        help="the comparison table: several runs on the same paired seeds",
        description="Evaluate runs (RUN_DIR or checkpoint; RUN@rule or RUN@manager for another "
        "selector over the same worker) on the same paired seeds; write compare.json, "
        "compare.md and compare.png (success with 95% CI, reached/grasped/lifted, steps, "
        "micro-task shares, agreement with the rule).",
    )
    p.add_argument(
        "runs",
        nargs="*",
        metavar="RUN",
        help="run directories or checkpoints; RUN@STEP (e.g. RUN@560k) takes the checkpoint at "
        "that env step, RUN@rule / RUN@manager (or RUN@STEP@rule) another selector",
    )
    p.add_argument(
        "--sweep",
        default=None,
        metavar="SWEEP_DIR",
        help="instead of RUNs: every finished Stage-2 trial of a sweep, as its manager, the same "
        "worker under the rule and its Stage-1 worker under the rule, and a table per group over "
        "training seeds (the choice's and fine-tuning's points); files are reused on a rerun",
    )
    p.add_argument("--episodes", type=int, default=1000, help="paired-seed episodes per run")
    p.add_argument("--seed", type=int, default=0, help="seed of episode 0 (episode i uses seed+i)")
    p.add_argument("--difficulty", type=float, default=1.0, help="start difficulty d")
    p.add_argument("--n-envs", type=int, default=8, help="parallel evaluation envs")
    p.add_argument("--out", default="compare", help="output folder")

    p = sub.add_parser(
        "figures",
        help="every data figure of the paper from runs, sweeps, compare and report folders",
        description="Find run directories (in sweeps too), rmtl compare folders and reward "
        "reports under the given paths and write, each as PNG + CSV/JSON: success vs env steps "
        "with a band over seeds, the reverse-curriculum progression, the behaviour bars, the "
        "alpha figures, and (from a VLM-reward run's policy) the per-view snapshot and the "
        "multi-view story on two evaluation rollouts. figures.md lists what came from where.",
    )
    p.add_argument("paths", nargs="+", metavar="PATH", help="run/sweep/compare/report folders")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument(
        "--story",
        default=None,
        metavar="RUN",
        help="the run whose policy the snapshot and story roll out (default: the first "
        "micro-task VLM run found)",
    )
    p.add_argument(
        "--story-episodes",
        type=int,
        default=10,
        help="paired-seed rollouts at most, to find one success and one failure",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the first rollout")

    p = sub.add_parser(
        "reproduce",
        help="the paper's whole evidence as one resumable job (Stage 1 x baselines x seeds, "
        "Stage 2, compare, figures, report.md)",
        description="Stage 1 for RMTL and every baseline/ablation x seeds (a sweep), Stage 2 over "
        "each RMTL worker (a sweep), rmtl compare per seed (manager, rule on the same worker, "
        "rule on the Stage-1 worker, non-hierarchical worker, single prompt), the reward report, "
        "rmtl figures, and report.md beside the paper's numbers. --reward surrogate|oracle are "
        "PRIVILEGED rehearsals that run on a CPU; vlm is the real run (weights + GPUs). Ctrl-C "
        "stops it; --resume continues.",
    )
    p.add_argument(
        "--reward",
        choices=["vlm", "surrogate", "oracle"],
        default="vlm",
        help="vlm: the paper's VLM (weights + GPU; default); surrogate / oracle: PRIVILEGED "
        "rehearsals that run on a CPU",
    )
    p.add_argument("--seeds", type=int, default=3, help="training seeds (0..N-1)")
    p.add_argument("--steps", type=int, default=600_000, help="Stage-1 env steps per run")
    p.add_argument(
        "--stage2-steps",
        type=int,
        default=None,
        help="Stage-2 env steps (default: a third of --steps; the paper: 200k after 600k)",
    )
    p.add_argument("--episodes", type=int, default=1000, help="paired seeds per compared policy")
    p.add_argument("--eval-episodes", type=int, default=200, help="each run's own final evaluation")
    p.add_argument("--report-episodes", type=int, default=20, help="episodes of the reward report")
    p.add_argument(
        "--max-concurrent",
        type=int,
        default=None,
        help="runs at once at most (default: as many as the CPUs/GPUs allow)",
    )
    p.add_argument(
        "--gpu-per-run",
        type=float,
        default=0.25,
        help="--reward vlm: the share of a GPU each run asks Ray for; the runs on a GPU share one "
        "copy of the VLM (vlm.backend=ray). 0: no GPU (with --set vlm.device=cpu) (default: 0.25)",
    )
    p.add_argument("--address", default=None, help="Ray cluster to join (default: a local one)")
    p.add_argument("--out", required=True, metavar="DIR", help="the job's folder")
    p.add_argument("--resume", action="store_true", help="continue the job in --out")
    p.add_argument("--dry-run", action="store_true", help="print and write the plan; run nothing")
    _add_set(p, "--set", "overrides", "an override for every run of the job (repeatable)")
    _add_set(
        p,
        "--stage2-set",
        "stage2_overrides",
        "an override for the Stage-2 runs only (selector.*, stage2.*; repeatable)",
    )

    p = sub.add_parser(
        "sweep",
        help="run a grid of runs (presets x seeds) on Ray Tune, resumable, with one report",
        description="Run a sweep file's trials (each an ordinary run directory inside the "
        "sweep directory) on a local Ray instance or an existing cluster (--address). "
        "Interrupted (Ctrl-C), it resumes with --resume: finished trials are not rerun, "
        "unfinished ones continue from their checkpoints. --report (also written at the end) "
        "prints the success table over seeds and writes the success-vs-steps figure.",
    )
    p.add_argument(
        "target",
        help=f"sweep file (or a shipped one: {', '.join(_shipped_sweeps())}); a sweep "
        "directory with --resume or --report",
    )
    p.add_argument("--address", default=None, help="Ray cluster to join (default: a local one)")
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="parent folder of the sweep directory (default: the sweep file's out_dir)",
    )
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep")
    p.add_argument("--report", action="store_true", help="write the report of a sweep directory")
    p.add_argument(
        "--max-concurrent",
        type=int,
        default=None,
        metavar="N",
        help="at most N trials at once in this session (default: the sweep file's "
        "max_concurrent, else as the resources allow); not stored, so a resume may change it",
    )
    p.add_argument(
        "--only",
        default=None,
        metavar="GLOBS",
        help="run only the trials whose names match (comma-separated globs, e.g. "
        "'oracle-*,hard-banded-*'), in the file's order, this session; the rest wait for a "
        "later --resume",
    )

    p = sub.add_parser(
        "config",
        help="print a resolved config",
        description="Print a preset after --set overrides, as YAML; with --docs, every key with "
        "its value and what it means.",
    )
    _add_config_args(p)
    p.add_argument(
        "--docs", action="store_true", help="one line per key: key = value  # documentation"
    )
    _show_defaults(parser)
    return parser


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


def tasks_command(args) -> int:
    from rmtl.tasks import UnknownTaskError, get_task, task_names

    try:
        names = [args.name] if args.name else task_names()
        blocks = [describe_task(get_task(n)) for n in names]
    except UnknownTaskError as exc:  # a TaskModuleError (RMTL_TASKS that fails) is one too
        raise RmtlError(str(exc)) from None
    print("\n\n".join(blocks))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        if args.command == "tasks":
            return tasks_command(args)
        if args.command == "render":
            from rmtl.eval.render import render_command

            return render_command(args)
        if args.command == "score":
            from rmtl.eval.score import score_command

            return score_command(args)
        if args.command == "reward-report":
            from rmtl.eval.report import report_command

            return report_command(args)
        if args.command == "distill":
            from rmtl.distill.command import distill_command

            return distill_command(args)
        if args.command == "train":
            from rmtl.train.run import train_command

            return train_command(args)
        if args.command == "eval":
            from rmtl.eval.evaluate import eval_command

            return eval_command(args)
        if args.command == "compare":
            if args.sweep is not None:  # Stage 2 over a sweep's trials: the sweep room's
                from rmtl.sweep.stage2_compare import compare_sweep_command

                return compare_sweep_command(args)
            from rmtl.eval.compare import compare_command

            return compare_command(args)
        if args.command == "figures":
            from rmtl.eval.figures import figures_command

            return figures_command(args)
        if args.command == "reproduce":
            from rmtl.sweep.reproduce import reproduce_command

            return reproduce_command(args)
        if args.command == "sweep":
            from rmtl.sweep.run import sweep_command

            return sweep_command(args)
        if args.command == "config":
            from rmtl.config.load import config_docs, dump_config, load_config

            cfg = load_config(args.config, args.overrides)
            print(config_docs(cfg) if args.docs else dump_config(cfg), end="")
            return 0
    except RmtlError as exc:
        print(f"rmtl {args.command}: error: {exc}", file=sys.stderr)
        # a disk that refused a write or a scorer that failed mid-run: the environment, not the
        # command line (the run keeps its last checkpoint)
        return EXIT_FILESYSTEM if isinstance(exc, ENVIRONMENT_ERRORS) else EXIT_USAGE
    except OSError as exc:  # a full disk, a read-only mount, a missing permission
        from rmtl.run.fs import describe_os_error

        line = describe_os_error(exc)
        if line is None:
            raise
        print(f"rmtl {args.command}: error: {line}", file=sys.stderr)
        return EXIT_FILESYSTEM
    except KeyboardInterrupt as exc:  # a SetupInterrupted says what it stopped and what is kept
        print(str(exc) or f"rmtl {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:  # the checkpoints an eval/compare held for reading (rotation waits for them)
        ck = sys.modules.get("rmtl.run.checkpoint")
        if ck is not None:
            ck.release_reads()
    return 0


if __name__ == "__main__":
    sys.exit(main())
