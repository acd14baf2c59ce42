"""``rmtl sweep``: a grid of rmtl runs scheduled by Ray Tune, resumable, with one report.

Layout of a sweep directory::

    SWEEP_DIR/sweep.yaml          the validated sweep file (what --resume runs)
    SWEEP_DIR/trials.json         the expanded trials (name, group, seed, preset, overrides)
    SWEEP_DIR/trials/NAME/        each trial: an ordinary rmtl run directory (config, logs,
                                  checkpoints, eval.jsonl, final_eval.json)
    SWEEP_DIR/state/NAME.json     each trial's status and attempts (start, train and eval wall)
    SWEEP_DIR/logs/NAME.log       each trial's console output
    SWEEP_DIR/sessions.jsonl      one row per `rmtl sweep` session (its wall time)
    SWEEP_DIR/ray/                Ray Tune's own experiment files
    SWEEP_DIR/report.{md,json}, success_vs_steps.png   (rmtl sweep SWEEP_DIR --report)

How a trial runs. Tune schedules trials on the resources each asks for; the trainable runs the
trial as its own ``rmtl train`` process (and ``rmtl eval`` after it), and reports each new
metrics row to Tune. A child process, not a thread, because the run owns things that must not
live in a Tune worker thread: signal handlers (SIGTERM saves a checkpoint), the run-directory
lock, torch's thread pool, the env worker processes. The child is tied to the trial: if the
Tune worker dies (Ctrl-C at the driver, a node lost), the child gets SIGTERM, writes a
checkpoint and exits; the driver waits for those checkpoints before it returns.

Resume is ours, not Tune's: the sweep's state is its run directories. A trial whose
``state/NAME.json`` says ``done`` is never rerun; one with a checkpoint continues with
``rmtl train --resume`` (bit-identical to running straight through); one with neither starts over.
"""

from __future__ import annotations

import contextlib
import fnmatch
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import yaml

from rmtl.errors import ConfigError, RmtlError
from rmtl.run.logs import say
from rmtl.run.signals import job_signals_blocked, signals_as_ctrl_c, unblock_job_signals
from rmtl.sweep.spec import (
    SPEC_NAME,
    SweepSpec,
    Trial,
    dump_spec,
    expand,
    load_sweep,
    parse_sweep,
    sweep_dir_of,
)
from rmtl.sweep.state import is_locked, read_state, trial_status, write_state

PROGRESS_EVERY_S = 30.0
_KEEP_CHILDREN = {
    "RAY_kill_child_processes_on_worker_exit": "false",
    "RAY_kill_child_processes_on_worker_exit_with_raylet_subreaper": "false",
}


def _say(msg: str) -> None:
    say(f"rmtl sweep: {msg}")


def prepare(
    target: str | Path, resume: bool, out: str | Path | None = None
) -> tuple[SweepSpec, Path, list[Trial]]:
    """Validate the sweep, create (or, with ``resume``, reopen) its directory.

    ``target`` is a sweep file (or a shipped sweep's name) or, with ``resume``, a sweep directory;
    ``out`` replaces the file's ``out_dir``.
    """
    target = Path(target)
    if target.is_dir():
        if not resume:
            raise RmtlError(f"{target} is a sweep directory: add --resume (or --report)")
        sweep_dir = target
        stored = sweep_dir / SPEC_NAME
        if not stored.is_file():
            raise RmtlError(f"{sweep_dir}: not a sweep directory (no {SPEC_NAME})")
        spec = parse_sweep(yaml.safe_load(stored.read_text()), str(stored))
    else:
        spec, _ = load_sweep(target)
        if out is not None:
            spec.out_dir = str(out)
        sweep_dir = sweep_dir_of(spec)
        stored = sweep_dir / SPEC_NAME
        if resume:
            if not stored.is_file():
                raise RmtlError(f"--resume: {sweep_dir} has no sweep to resume; drop --resume")
            old = parse_sweep(yaml.safe_load(stored.read_text()), str(stored))
            if old.model_dump() != spec.model_dump():
                raise RmtlError(
                    f"--resume: {target} differs from the sweep in {sweep_dir}; resume with "
                    f"`rmtl sweep {sweep_dir} --resume` or give the sweep another name"
                )
        elif sweep_dir.exists() and any(sweep_dir.iterdir()):
            raise RmtlError(
                f"sweep directory {sweep_dir} exists; continue it with --resume, or change name"
            )
    trials = expand(spec)
    (sweep_dir / "trials").mkdir(parents=True, exist_ok=True)
    (sweep_dir / "logs").mkdir(exist_ok=True)
    if not stored.is_file():
        stored.write_text(dump_spec(spec))
    (sweep_dir / "trials.json").write_text(
        json.dumps([t.model_dump(mode="json") for t in trials], indent=1)
    )
    return spec, sweep_dir, trials


# -- one trial (runs inside a Tune worker) -------------------------------------------------------
def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    # Ray's processes start with the job's signals blocked (run_sweep); the run must take them
    unblock_job_signals()  # (imported at the top: no import between fork and exec)


def _rows_since(path: Path, offset: int) -> tuple[list[dict], int]:
    if not path.is_file():
        return [], 0
    size = path.stat().st_size
    if size < offset:  # rewritten (a resume trims rows past its checkpoint)
        offset = 0
    with open(path, "rb") as f:
        f.seek(offset)
        data = f.read()
    end = data.rfind(b"\n") + 1  # a row still being written waits for the next poll
    rows = []
    for line in data[:end].splitlines():
        with contextlib.suppress(ValueError):
            rows.append(json.loads(line))
    return rows, offset + end


def _run_child(cmd: list[str], log: Path, env: dict, on_poll=None, cwd=None) -> int:
    with open(log, "ab") as out:
        out.write(f"\n$ {' '.join(cmd)}\n".encode())
        out.flush()
        proc = subprocess.Popen(
            cmd,
            stdout=out,
            stderr=subprocess.STDOUT,
            env=env,
            cwd=cwd,
            start_new_session=True,  # the terminal's Ctrl-C reaches the driver, not the run
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        )
        try:
            while proc.poll() is None:
                time.sleep(2.0)
                if on_poll:
                    on_poll()
        except BaseException:
            proc.terminate()  # SIGTERM: the run saves a checkpoint
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=120)
            raise
        if on_poll:
            on_poll()
        return proc.returncode


def run_trial(config: dict) -> dict:
    """Tune's trainable: train (or resume) one trial, evaluate it, mark it done."""
    trial = Trial.model_validate(config["trial"])
    sweep_dir = Path(config["sweep_dir"])
    ev = config.get("eval")
    run_dir = trial.run_dir(sweep_dir)
    log = sweep_dir / "logs" / f"{trial.name}.log"
    # Tune runs this in a directory of its own: the run starts where `rmtl sweep` was started, so
    # a relative path in the sweep file (a Stage-2 `worker:`, a weights file) means what it says
    cwd = config.get("cwd")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with contextlib.suppress(Exception):
        import ray

        env["RAY_ADDRESS"] = ray.get_runtime_context().gcs_address  # shared scorers join it
    py = [sys.executable, "-m", "rmtl.cli"]
    status = trial_status(sweep_dir, trial)
    if status == "done":
        return {"done": True}
    if status == "partial":
        cmd = [*py, "train", "--resume", str(run_dir)]
    else:
        if run_dir.exists():
            if is_locked(run_dir):
                raise RmtlError(f"{run_dir} is in use by another rmtl process")
            shutil.rmtree(run_dir)  # started but never checkpointed: start over
        cmd = [*py, "train", trial.preset]
        if trial.worker is not None:  # a Stage-2 trial over its Stage-1 worker
            cmd += ["--worker", trial.worker]
        for o in [*trial.overrides, f"run.name={trial.name}", f"run.out_dir={run_dir.parent}"]:
            cmd += ["--set", o]
        cmd += ["--set", "run.progress=false"]

    from ray import tune

    state = {"metrics": 0, "eval": 0, "last": {}, "eval_success": None}

    def poll():
        rows, state["metrics"] = _rows_since(run_dir / "metrics.jsonl", state["metrics"])
        evals, state["eval"] = _rows_since(run_dir / "eval.jsonl", state["eval"])
        if evals:
            state["eval_success"] = evals[-1].get("success_rate")
        if rows or evals:
            last = rows[-1] if rows else state["last"]
            state["last"] = last
            tune.report(
                {
                    "env_steps": int(last.get("env_steps", 0)),
                    "curriculum_stage": int(last.get("curriculum_stage", 0)),
                    "rolling_success_100": last.get("rolling_success_100"),
                    "steps_per_s": last.get("steps_per_s"),
                    "eval_success": state["eval_success"],
                    "new_eval": bool(evals),
                }
            )

    info = read_state(sweep_dir, trial.name)
    t0 = time.time()
    attempt = {"started": round(t0, 1), "resumed": status == "partial"}
    if env.get("CUDA_VISIBLE_DEVICES"):  # the GPU(s) Ray gave this trial (its `gpu` request)
        attempt["gpus"] = env["CUDA_VISIBLE_DEVICES"]
    info.setdefault("attempts", []).append(attempt)
    info["status"] = "running"
    write_state(sweep_dir, trial.name, info)
    rc = _run_child(cmd, log, env, on_poll=poll, cwd=cwd)
    train_s = time.time() - t0
    if rc != 0:
        raise RuntimeError(f"{trial.name}: rmtl train exited with code {rc}; see {log}")
    eval_s = 0.0
    if ev:
        t1 = time.time()
        ecmd = [
            *py,
            "eval",
            str(run_dir),
            "--episodes",
            str(ev["episodes"]),
            "--seed",
            str(ev["seed"]),
            "--difficulty",
            str(ev["difficulty"]),
            "--n-envs",
            str(ev["n_envs"]),
            "--json",
            str(run_dir / "final_eval.json"),
        ]
        rc = _run_child(ecmd, log, env, cwd=cwd)
        if rc != 0:
            raise RuntimeError(f"{trial.name}: rmtl eval exited with code {rc}; see {log}")
        eval_s = time.time() - t1
    attempt.update(train_s=round(train_s, 1), eval_s=round(eval_s, 1))
    info["status"] = "done"
    write_state(sweep_dir, trial.name, info)
    final = {}
    if (run_dir / "final_eval.json").is_file():
        final = json.loads((run_dir / "final_eval.json").read_text())
    tune.report({"done": True, "final_success": final.get("success_rate")})
    return {"done": True}


def _close_interrupted_attempts(sweep_dir: Path, names: list[str]) -> None:
    """An interrupted attempt's wall time still counts towards its trial's."""
    now = time.time()
    for name in names:
        info = read_state(sweep_dir, name)
        if info.get("status") == "done":
            continue
        for a in info.get("attempts", []):
            if "train_s" not in a:
                a.update(train_s=round(now - a["started"], 1), interrupted=True)
        info["status"] = "interrupted" if info.get("attempts") else "new"
        write_state(sweep_dir, name, info)


# -- the driver ----------------------------------------------------------------------------------
def _progress_callback(totals: dict[str, tuple[int, int]]):
    from ray.tune import Callback

    class OneLine(Callback):
        """One line per trial: at most every 30 s, at each evaluation, at the end."""

        def __init__(self):
            self.last: dict[str, float] = {}

        def on_trial_result(self, iteration, trials, trial, result, **info):
            name = trial.config["trial"]["name"]
            now = time.time()
            if result.get("done") or result.get("final_success") is not None:
                return
            if not result.get("new_eval") and now - self.last.get(name, 0.0) < PROGRESS_EVERY_S:
                return
            self.last[name] = now
            total, n_stages = totals[name]
            ev = result.get("eval_success")
            roll = result.get("rolling_success_100")
            sps = result.get("steps_per_s")
            say(
                f"  {name:<28} {result.get('env_steps', 0):>9,}/{total:,} steps  "
                f"stage {result.get('curriculum_stage', 0) + 1}/{n_stages}  "
                f"success {'-' if roll is None else f'{roll:.2f}'}  "
                f"eval {'-' if ev is None else f'{ev:.2f}'}  "
                f"{'-' if sps is None else f'{sps:.0f}'} steps/s",
                out=True,
            )

        def on_trial_complete(self, iteration, trials, trial, **info):
            name = trial.config["trial"]["name"]
            fin = (trial.last_result or {}).get("final_success")
            tail = f"final success {fin:.3f}" if fin is not None else "done"
            say(f"  {name:<28} {tail}", out=True)

        def on_trial_error(self, iteration, trials, trial, **info):
            name = trial.config["trial"]["name"]
            say(f"  {name:<28} FAILED (log: logs/{name}.log)", out=True)

    return OneLine()


def run_sweep(
    target: str | Path,
    address: str | None = None,
    resume: bool = False,
    out: str | Path | None = None,
    max_concurrent: int | None = None,
    only: str | None = None,
) -> int:
    """Run (or resume) a sweep; write its report when every trial is done. Returns an exit code.

    ``max_concurrent`` caps the trials running at once in this session only (the stored sweep
    keeps its own), e.g. to leave cores for other work while a long sweep runs. ``only``
    (comma-separated globs on trial names, e.g. ``"oracle-*,hard-banded-*"``) runs just those
    trials this session, in the file's order; the others wait for a later ``--resume``."""
    from rmtl.run.lock import RunLock

    if max_concurrent is not None and max_concurrent < 1:
        raise ConfigError(f"--max-concurrent {max_concurrent}: must be at least 1")
    from rmtl.vlm.shared import check_ray_address

    check_ray_address(address)  # before the sweep's folder exists: nothing left to block a retry
    spec, sweep_dir, trials = prepare(target, resume, out)
    if max_concurrent is not None:
        spec = spec.model_copy(update={"max_concurrent": max_concurrent})
    selected = select_trials(trials, only)
    # One driver per sweep directory: a second one stops here, naming the holder.
    with RunLock(sweep_dir):
        return _run_locked(spec, sweep_dir, trials, address, selected)


def select_trials(trials: list[Trial], only: str | None) -> set[str]:
    """Names of the trials ``only``'s globs match (all of them for None); none: a one-line error."""
    if only is None:
        return {t.name for t in trials}
    globs = [g.strip() for g in only.split(",") if g.strip()]
    names = {t.name for t in trials if any(fnmatch.fnmatchcase(t.name, g) for g in globs)}
    if not names:
        groups = sorted({t.group for t in trials})
        raise ConfigError(
            f"--only {only!r} matches no trial; trials are GROUP-seedN, groups: {', '.join(groups)}"
        )
    return names


def _run_locked(spec, sweep_dir: Path, trials: list[Trial], address, selected=None) -> int:
    from rmtl.config.load import load_config

    selected = {t.name for t in trials} if selected is None else selected
    status = {t.name: trial_status(sweep_dir, t) for t in trials}
    todo = [t for t in trials if status[t.name] != "done" and t.name in selected]
    counts = {s: sum(v == s for v in status.values()) for s in ("done", "partial", "new")}
    say(
        f"sweep {spec.name}: {len(trials)} trials ({counts['done']} done, {counts['partial']} to "
        f"resume, {counts['new']} new) in {sweep_dir}",
        out=True,
    )
    totals = {}
    for t in trials:
        cfg = load_config(t.preset, t.overrides)
        totals[t.name] = (cfg.run.total_steps, len(cfg.curriculum.stages))
    session = {"started": time.time()}
    if todo:
        interrupted = _run_with_tune(spec, sweep_dir, todo, totals, address)
    else:
        interrupted = False
    session["wall_s"] = round(time.time() - session["started"], 1)
    session["trials_run"] = [t.name for t in todo]
    sessions_path = sweep_dir / "sessions.jsonl"
    with open(sessions_path, "a") as f:
        f.write(json.dumps(session) + "\n")
    status = {t.name: trial_status(sweep_dir, t) for t in trials}
    left = [n for n, s in status.items() if s != "done"]
    if left:
        say(
            f"sweep {spec.name}: {len(trials) - len(left)} of {len(trials)} trials done; "
            f"continue with: rmtl sweep {sweep_dir} --resume",
            out=True,
        )
        if not interrupted and not any(n in selected for n in left):
            return 0  # every trial --only chose is done; the rest wait for a resume
        return 130 if interrupted else 1
    from rmtl.sweep.report import write_report

    paths = write_report(sweep_dir)
    say(paths["markdown_text"], out=True, end="")
    say(f"report: {paths['md']}  figure: {paths['png']}", out=True)
    return 0


def _not_unstarted_trials(record) -> bool:
    """False for Tune's warning that lists only trials with no results yet (never started)."""
    msg = record.getMessage()
    if not msg.startswith("Failed to fetch metrics"):
        return True
    items = [line for line in msg.splitlines()[1:] if line.startswith("- ")]
    return not items or not all("FileNotFoundError" in line for line in items)


def _run_with_tune(spec, sweep_dir: Path, todo: list[Trial], totals, address) -> bool:
    # Tune's legacy output honours verbose=0 (the new one prints its own banner and tables);
    # progress is ours: one line per trial.
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    import logging

    # Tune's "resume with Tuner.restore(...)": not how a sweep resumes (we print the command)
    logging.getLogger("ray.tune.tune").addFilter(lambda r: "Tuner.restore" not in r.getMessage())
    # at Ctrl-C Tune lists the trials that never started as "Failed to fetch metrics ...
    # FileNotFoundError": they are "new" in the sweep's own state, which --resume reads
    logging.getLogger("ray.tune.analysis.experiment_analysis").addFilter(_not_unstarted_trials)
    try:
        import ray
        from ray import tune
    except ImportError:
        raise RmtlError("rmtl sweep needs Ray: pip install 'rmtl[ray]'") from None
    from rmtl.vlm.shared import NAMESPACE, stop_shared_embedders

    started_here = not ray.is_initialized()
    if started_here:
        for k, v in _KEEP_CHILDREN.items():  # a local cluster started here reads them at start
            os.environ.setdefault(k, v)
        try:
            with job_signals_blocked():  # the local cluster outlives a signal to the whole job
                ctx = ray.init(
                    address=address,
                    namespace=NAMESPACE,
                    log_to_driver=False,
                    configure_logging=False,
                    # Ray kills a worker's child processes when the worker exits; a trial's run must
                    # outlive its Tune worker long enough to write its checkpoint (SIGTERM).
                    runtime_env={"env_vars": dict(_KEEP_CHILDREN)},
                )
        except ConnectionError as exc:
            raise RmtlError(f"--address {address}: cannot join the Ray cluster ({exc})") from None
        url = getattr(ctx, "dashboard_url", None)
        if url:
            say(f"Ray dashboard: http://{url}", out=True)
    pgs = {
        t.name: tune.PlacementGroupFactory(
            [{"CPU": t.resources.cpu, **({"GPU": t.resources.gpu} if t.resources.gpu else {})}]
        )
        for t in todo
    }
    trainable = tune.with_resources(run_trial, lambda c: pgs[c["trial"]["name"]])
    param_space = {
        "trial": tune.grid_search([t.model_dump(mode="json") for t in todo]),
        "sweep_dir": str(sweep_dir.resolve()),
        "cwd": os.getcwd(),
        "eval": spec.eval.model_dump() if spec.eval else None,
    }
    tuner = tune.Tuner(
        trainable,
        param_space=param_space,
        tune_config=tune.TuneConfig(
            max_concurrent_trials=spec.max_concurrent,
            trial_name_creator=lambda tr: tr.config["trial"]["name"],
            trial_dirname_creator=lambda tr: tr.config["trial"]["name"],
        ),
        run_config=tune.RunConfig(
            name="tune",
            storage_path=str((sweep_dir / "ray").resolve()),
            verbose=0,
            callbacks=[_progress_callback(totals)],
            failure_config=tune.FailureConfig(max_failures=0),
        ),
    )
    interrupted = False
    try:
        with signals_as_ctrl_c():  # SIGTERM/SIGHUP to the whole job stop it as Ctrl-C does
            grid = tuner.fit()
        interrupted = any(r.metrics is None or not r.metrics.get("done") for r in grid) and all(
            r.error is None for r in grid
        )
    except KeyboardInterrupt:
        interrupted = True
    finally:
        runs = [t.run_dir(sweep_dir) for t in todo]
        if any(is_locked(r) for r in runs):
            _say("waiting for interrupted trials to write their checkpoints")
            deadline = time.time() + 300
            while any(is_locked(r) for r in runs) and time.time() < deadline:
                time.sleep(1.0)
        _close_interrupted_attempts(sweep_dir, [t.name for t in todo])
        if started_here:  # on a cluster we joined, other sweeps may share the scorers
            with contextlib.suppress(Exception):
                stop_shared_embedders()
            ray.shutdown()
    return interrupted
