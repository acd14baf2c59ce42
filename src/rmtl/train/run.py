"""The run lifecycle: ``rmtl train`` -- a new run directory (or a resumed one), its lock, its
config and meta files, the trainer of its stage (Stage 1, or Stage 2 for a manager preset) and
the command's summary. It sits above both stages, so neither imports the other to dispatch.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

from rmtl.config.load import dump_config, load_run_config
from rmtl.config.schema import Config
from rmtl.errors import FilesystemError, RmtlError
from rmtl.run.fs import check_can_create, make_dirs, remove_created
from rmtl.run.logs import say
from rmtl.run.signals import SignalInterrupt, signals_interrupt
from rmtl.tasks import task_module
from rmtl.train.stage1 import Stage1Trainer


def _git(*args: str, cwd: Path | None = None) -> str | None:
    """``git ARGS`` in the checkout rmtl runs from (None where it is not one, or git is absent)."""
    try:
        out = subprocess.run(
            ["git", *args],
            cwd=cwd or Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def git_commit(cwd: Path | None = None) -> str | None:
    out = _git("rev-parse", "HEAD", cwd=cwd)
    if out is None:
        return None
    return out.strip() or None


def git_changes(cwd: Path | None = None) -> dict | None:
    """What the checkout runs beyond its commit: whether tracked files differ from it, and a
    SHA-1 of that diff (two runs of one commit ran the same code only if both agree). A run
    started with uncommitted edits is otherwise indistinguishable from its commit."""
    diff = _git("diff", "HEAD", "--no-ext-diff", "--binary", cwd=cwd)
    if diff is None:
        return None
    sha1 = hashlib.sha1(diff.encode()).hexdigest() if diff else None
    return {"dirty": bool(diff), "diff_sha1": sha1}


RECORDED_PACKAGES = (
    "torch",
    "numpy",
    "mujoco",
    "gymnasium",
    "gymnasium-robotics",
    "stable-baselines3",
    "open_clip_torch",
)
"""Packages whose versions a run records (any of them can change a run's numbers)."""


def package_versions() -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {}
    for name in RECORDED_PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def _cpu_model() -> str | None:
    """The CPU's name as the OS gives it (``/proc/cpuinfo`` on Linux), or None."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip() or None
    except OSError:
        pass
    return platform.processor() or None


def machine_facts() -> dict:
    """The machine a run ran on, as far as it can change the run's numbers. Floats differ in
    their last bits between CPUs (MuJoCo, numpy and torch take other vector paths), and the
    surrogate's per-frame noise is keyed on the state's bytes, so a surrogate run forks from its
    first steps on another CPU; a run's numbers are reproducible on a machine like the one
    named here."""
    import torch

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    affinity = getattr(os, "sched_getaffinity", None)
    return {
        "cpu": _cpu_model(),
        "arch": platform.machine() or None,
        # the vector instruction set torch dispatches its CPU kernels to (AVX512, AVX2, ...)
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cpus": len(affinity(0)) if affinity else os.cpu_count(),
        "gpu": gpu,
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
    }


def new_run_dir(cfg: Config) -> tuple[Path, list[Path]]:
    """The new run's directory, created, and the folders that were made for it (outermost
    first: removed again if the run fails before it starts)."""
    tag = ("-DISTILLED" if cfg.distilled else "") + ("-PRIVILEGED" if cfg.privileged else "")
    name = cfg.run.name or (f"{cfg.preset.replace('/', '-')}{tag}-{time.strftime('%Y%m%d-%H%M%S')}")
    d = Path(cfg.run.out_dir).expanduser() / name
    if d.exists() and any(d.iterdir()):
        raise RmtlError(
            f"run directory {d} exists and is not empty; pick another run.name or --resume it"
        )
    check_can_create(d, "run directory")
    return d, make_dirs(d)


def write_run_files(cfg: Config, run_dir: Path, argv: list[str]) -> None:
    from rmtl import __version__

    (run_dir / "config.yaml").write_text(dump_config(cfg))
    meta = {
        "rmtl_version": __version__,
        "git_commit": git_commit(),
        "git_changes": git_changes(),
        "packages": package_versions(),
        "machine": machine_facts(),
        "command": " ".join(argv),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "python": sys.version.split()[0],
        # where a task of the user's own came from (RMTL_TASKS): named when it is unknown later
        "task_module": task_module(cfg.task),
    }
    (run_dir / "meta.json").write_text(json.dumps(meta, indent=1))


class SetupInterrupted(SignalInterrupt):
    """A job signal while a run is being set up (before its first env step): nothing to save."""


def _linear_schedules(cfg: Config) -> list[str]:
    """The learning-rate schedules that end at ``run.total_steps`` (a new budget moves their end)."""
    names = []
    if cfg.on_policy and cfg.ppo.lr_schedule == "linear":
        names.append("ppo.lr_schedule")
    if not cfg.on_policy and cfg.offpolicy.lr_schedule == "linear":
        names.append("offpolicy.lr_schedule")
    if cfg.selector.kind == "manager" and cfg.stage2.finetune_schedule == "linear":
        names.append("stage2.finetune_schedule")
    return names


def _replace_text(path: Path, text: str) -> None:
    """Write ``path`` whole or not at all (a kill mid-write leaves the old file)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def record_resume(run_dir: Path, step: int, budget: tuple[int, int] | None) -> None:
    """Append this resume to ``meta.json``'s ``resumes``: when, from which env step, the code it
    ran (commit, uncommitted edits; a run resumed under other code is otherwise indistinguishable
    from one that never stopped) and, where the budget was raised, old and new
    ``run.total_steps``."""
    path = run_dir / "meta.json"
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError):
        meta = {}
    if not isinstance(meta, dict):
        meta = {}
    rec = {
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "env_step": int(step),
        "git_commit": git_commit(),
        "git_changes": git_changes(),
        "machine": machine_facts(),
    }
    if budget is not None:
        rec["total_steps"] = list(budget)
    meta.setdefault("resumes", []).append(rec)
    _replace_text(path, json.dumps(meta, indent=1))


def run_training(
    cfg: Config | None = None,
    resume_dir: Path | None = None,
    argv=None,
    total_steps: int | None = None,
) -> dict:
    """Train (or resume) one run and return a summary dict.

    ``total_steps`` (with ``resume_dir`` only): run on to this budget instead of the saved one
    (``rmtl train --resume RUN --set run.total_steps=N``); the run's ``config.yaml`` then says N."""
    budget = None
    if resume_dir is not None:
        resume_dir = Path(resume_dir)
        if not (resume_dir / "config.yaml").is_file():
            raise RmtlError(f"--resume {resume_dir}: not a run directory (no config.yaml)")
        cfg = load_run_config(resume_dir)
        if total_steps is not None and int(total_steps) != cfg.run.total_steps:
            budget = (cfg.run.total_steps, int(total_steps))
            over = [f"run.total_steps={budget[1]}"]
            if cfg.selector.kind == "manager" and not cfg.on_policy:
                # a manager over an off-policy worker keeps that worker frozen throughout
                over.append(f"stage2.freeze_steps={budget[1]}")
            cfg = load_run_config(resume_dir, over)
        run_dir = resume_dir
        created: list[Path] = []
        if not os.access(run_dir, os.W_OK | os.X_OK):
            raise FilesystemError(
                f"--resume {run_dir}: the run directory is read-only; copy it somewhere writable "
                f"(cp -r {run_dir} NEW_DIR) and resume the copy"
            )
    elif total_steps is not None:
        raise RmtlError("total_steps= goes with resume_dir=; a new run takes run.total_steps")
    else:
        run_dir, created = new_run_dir(cfg)
    from rmtl.run.lock import RunLock

    lock = RunLock(run_dir).acquire()  # a second train/--resume of this dir stops here
    if resume_dir is None:
        write_run_files(cfg, run_dir, argv or sys.argv)
    trainer_cls = Stage1Trainer
    if cfg.selector.kind == "manager":
        from rmtl.train.stage2 import Stage2Trainer

        trainer_cls = Stage2Trainer
    trainer = trainer_cls(cfg, run_dir, resume=resume_dir is not None)
    try:
        try:
            with signals_interrupt("rmtl train", SetupInterrupted):
                trainer.setup()
        except BaseException as exc:
            if resume_dir is None:  # nothing ran: do not leave an empty run directory behind
                shutil.rmtree(run_dir, ignore_errors=True)
                remove_created(created)
            if isinstance(exc, SetupInterrupted):
                kept = (
                    f"{run_dir} is as it was: rmtl train --resume {run_dir}"
                    if resume_dir is not None
                    else "its folder is removed: run the same command again"
                )
                raise SetupInterrupted(
                    f"{exc} before the first env step (building the envs, loading the worker): "
                    f"nothing was trained, so nothing is saved; {kept}"
                ) from None
            raise
        if cfg.privileged:  # after setup: a failed setup stays a one-line error
            reads = (
                "its reward reads pixels through a student DISTILLED from a PRIVILEGED teacher"
                if cfg.distilled
                else "its reward reads simulator state"
            )
            say(
                f"note: preset {cfg.preset} is PRIVILEGED ({reads}); its "
                "numbers measure the machinery, not a VLM method"
            )
        if cfg.distilled:
            from rmtl.vlm.student_folder import read_student_config, signal_warning

            warning = signal_warning(read_student_config(cfg.vlm.pretrained))
            if warning:
                say(warning)
        if resume_dir is not None:
            step = int(trainer.model.num_timesteps)
            if budget is not None:
                if budget[1] < step:
                    raise RmtlError(
                        f"run.total_steps={budget[1]}: below env step {step}, where {run_dir} "
                        f"resumes; give at least {step} (its saved budget is {budget[0]})"
                    )
                _replace_text(run_dir / "config.yaml", dump_config(cfg))
                say(f"run.total_steps: {budget[0]} -> {budget[1]} (saved in config.yaml)")
                for name in _linear_schedules(cfg):
                    say(
                        f"note: {name} is linear: from here the learning rate anneals to 0 at "
                        f"{budget[1]}, not {budget[0]}, so this is not the run a budget of "
                        f"{budget[1]} from the start makes"
                    )
            record_resume(run_dir, step, budget)
        if trainer.resumed_from is not None:
            say(
                f"resuming {run_dir} from {trainer.resumed_from.name} "
                f"(env step {trainer.model.num_timesteps}, curriculum stage "
                f"{trainer.curriculum.stage_index + 1} of {len(trainer.curriculum.stages)}, "
                f"curriculum_stage {trainer.curriculum.stage_index} in metrics.jsonl)",
                out=True,
            )
        return trainer.train()
    finally:
        trainer.close()
        lock.release()
