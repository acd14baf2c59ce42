"""Stage 1: a PPO worker trained on the (VLM) reward with the distance-rule selector.

``rmtl train PRESET`` builds ``SubprocVecEnv -> VecRewardWrapper -> RewardMonitor -> VecNormalize``
and a vanilla SB3 PPO with the paper's hyperparameters (docs/method.md), then runs with the
curriculum, metrics, periodic evaluation at d = 1 on fixed seeds, and checkpoints (periodic and on
Ctrl-C/SIGTERM). ``rmtl train --resume RUN_DIR`` continues from the newest intact checkpoint with
the policy, optimizer, normaliser statistics, curriculum, shaping calibration, counters, RNG
states and the episodes in flight restored. A run directory is locked by the process using it.

A run directory holds ``config.yaml`` (resolved), ``meta.json`` (package version, git commit, the
command, the module of a task of your own), ``metrics.jsonl``/``metrics.csv`` (one row per
rollout), ``eval.jsonl``, ``tb/`` (TensorBoard), ``checkpoints/`` and ``success_curve.png``.
"""

from __future__ import annotations

import json
import shutil
import signal
import threading
import time
from pathlib import Path

import numpy as np

from rmtl.config.schema import Config
from rmtl.errors import RmtlError, ScorerError
from rmtl.run import checkpoint as ck
from rmtl.run.logs import read_jsonl, say
from rmtl.run.signals import handlers
from rmtl.train.callbacks import (
    CurriculumCallback,
    MetricsCallback,
    PeriodicCallback,
    ProgressCallback,
    RunState,
    StopCallback,
)


def _say(msg: str) -> None:
    say(f"rmtl: {msg}")


# What a run writes while it trains: removed when a run that never checkpointed starts afresh.
RUN_LOGS = (
    "metrics.jsonl",
    "metrics.csv",
    "eval.jsonl",
    "curriculum.jsonl",
    "success_curve.png",
    "tb",
    "checkpoints",
)


class Stage1Trainer:
    """One Stage-1 run.

    Args:
        cfg: The run's config.
        run_dir: Its directory (created by :func:`new_run_dir`, or an existing one to resume).
        resume: Continue from the latest checkpoint in ``run_dir``.
    """

    RUN_LOGS = RUN_LOGS  # what a fresh start of the run directory removes

    def __init__(self, cfg: Config, run_dir: Path, resume: bool = False):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        self.resume = resume
        self._stop = False
        self._signalled = False  # the stop came from SIGINT/SIGTERM/SIGHUP (not request_stop)
        self.model = None
        self.stack = None
        self.resumed_from: Path | None = None
        self.metrics_extra: dict = {}  # merged into every metrics row (Stage 2's manager stats)

    # -- construction ---------------------------------------------------------------------------
    def setup(self) -> None:
        import torch
        from stable_baselines3.common.logger import configure

        from rmtl.envs.cameras import ensure_gl_backend
        from rmtl.envs.curriculum import Curriculum, sync_envs
        from rmtl.run.build import (
            build_env_stack,
            check_gl,
            make_embedder,
            make_model,
            make_reward_model,
            make_term,
            render_resolution,
        )

        cfg = self.cfg
        ensure_gl_backend()  # a bad MUJOCO_GL is one line here, not a worker-process traceback
        from rmtl.run.build import spaces_env

        spaces_env(cfg).close()  # a task that does not fit its env: one line here, not in a worker
        if cfg.run.threads:
            torch.set_num_threads(cfg.run.threads)
        if self.resume:
            ck.recover(self.run_dir)
        ckpt = ck.latest_checkpoint(self.run_dir, warn=_say) if self.resume else None
        if self.resume and ckpt is None:
            # Stopped (SIGKILL, OOM, a full disk) before its first checkpoint: nothing was kept
            # that a fresh start would not redo, so start it again rather than leave a dead end.
            _say(
                f"{self.run_dir} has no checkpoint yet (it stopped before its first); starting "
                "it from scratch with its saved config"
            )
            self.resume = False
            clear_run_logs(self.run_dir, self.RUN_LOGS)
        state = ck.read_state(ckpt) if ckpt else {}
        saved_algo = state.get("worker_algo", "ppo") if ckpt else cfg.worker.algo
        if saved_algo != cfg.worker.algo:
            raise RmtlError(
                f"--resume {self.run_dir}: its checkpoint {ckpt.name} holds a {saved_algo} "
                f"worker, its config.yaml now says worker.algo: {cfg.worker.algo}; a worker "
                "cannot change algorithm mid-run: put it back, or start a new run"
            )
        # checkpoints written before the task was recorded are the lift's or their config's
        saved_task = state.get("task", cfg.task) if ckpt else cfg.task
        if saved_task != cfg.task:
            raise RmtlError(
                f"--resume {self.run_dir}: its checkpoint {ckpt.name} was trained on task "
                f"{saved_task}, its config.yaml now says task: {cfg.task}; a run cannot change "
                "task mid-run: put it back, or start a new run"
            )
        self.run_state = RunState(**state.get("run_state", {}))
        self.curriculum = Curriculum(
            cfg.curriculum_stages(), cfg.curriculum.window, cfg.curriculum.enabled
        )
        if ckpt:
            self.curriculum.load_state_dict(state["curriculum"])

        embedder = reward_model = None
        if cfg.needs_vlm:
            embedder = make_embedder(cfg)
            reward_model = make_reward_model(cfg, embedder)
        term = make_term(cfg, reward_model)
        if term.needs_frames:
            check_gl(cfg)
        self.resolution = render_resolution(cfg, embedder)
        # On resume the envs are not reset: the checkpoint's episodes (and env RNGs) are restored.
        self.stack = build_env_stack(
            cfg,
            cfg.env.n_envs,
            cfg.run.seed,
            term,
            self.resolution,
            difficulty=self.curriculum.d_range,
            selector=self.make_selector(),
        )
        if ckpt and self.stack.normalize is not None:
            obs_rms, _ = ck.load_obs_rms(ckpt)
            if obs_rms is None:
                raise RmtlError(f"{ckpt}: no vecnormalize.npz although ppo.normalize_obs is on")
            self.stack.normalize.obs_rms = obs_rms
        sync_envs(self.stack.venv, self.curriculum)

        self.model = make_model(cfg, self.stack.venv, reward=self.stack.reward)
        if ckpt:
            self.stack.reward.load_state_dict(state["reward"])
            saved = ck.read_tree(ckpt, "selector")
            if saved is not None:
                self.stack.reward.selector.load_state_dict(saved)
            ck.restore_model(self.model, ckpt)
            ck.set_rng_state(ck.read_rng(ckpt))
            episodes = ck.read_episodes(ckpt)
            if episodes is not None:
                self._restore_episodes(episodes)
            self.run_state.resumes += 1
            self.resumed_from = ckpt
        else:
            self.run_state.next_eval = cfg.eval.every_steps if cfg.eval.every_steps else 0
            self.run_state.next_checkpoint = cfg.run.checkpoint_every
        self.setup_extra(ckpt, state)
        fmt = ["csv"] + (["tensorboard"] if cfg.run.tensorboard else [])
        self.model.set_logger(configure(str(self.run_dir / "tb"), fmt))

    def make_selector(self):
        """The micro-task selector of this run's envs (Stage 2: the learned manager)."""
        from rmtl.run.build import make_selector

        return make_selector(self.cfg)

    def setup_extra(self, ckpt: Path | None, state: dict) -> None:
        """Hook after the PPO model is built and (on resume) restored; Stage 2 adds its parts."""

    def _episode_state(self) -> dict | None:
        if self.model._last_obs is None:  # before the first env step: no episode is running
            return None
        mon = self.stack.monitor
        return {
            "reward": self.stack.reward.get_episode_state(),
            "monitor": {
                "returns": mon.episode_returns.copy(),
                "lengths": mon.episode_lengths.copy(),
                "count": mon.episode_count,
            },
            "episode_starts": np.array(self.model._last_episode_starts, copy=True),
        }

    def _restore_episodes(self, ep: dict) -> None:
        """Continue the episodes that were running at the checkpoint, where they were."""
        obs = self.stack.reward.set_episode_state(ep["reward"])
        mon = self.stack.monitor
        mon.episode_returns = ep["monitor"]["returns"].copy()
        mon.episode_lengths = ep["monitor"]["lengths"].copy()
        mon.episode_count = ep["monitor"]["count"]
        if self.stack.normalize is not None:
            self.stack.normalize.old_obs = obs
            self.model._last_original_obs = obs
            obs = self.stack.normalize.normalize_obs(obs)
        self.model._last_obs = obs  # so learn() continues instead of resetting the envs
        self.model._last_episode_starts = np.array(ep["episode_starts"], copy=True)

    # -- pieces the callbacks call ----------------------------------------------------------------
    def checkpoint_state(self) -> dict:
        return {
            "env_steps": int(self.model.num_timesteps),
            "run_state": self.run_state.to_dict(),
            "curriculum": self.curriculum.state_dict(),
            "reward": self.stack.reward.state_dict(),
            "config_preset": self.cfg.preset,
            "worker_algo": self.cfg.worker.algo,
            "task": self.cfg.task,
        }

    def save_checkpoint(self, step: int | None = None) -> Path:
        step = int(self.model.num_timesteps if step is None else step)
        self.stack.reward.drain()  # scores in flight (overlapped): shaping state, segments, returns
        return ck.save_checkpoint(
            self.run_dir,
            step,
            self.model,
            self.stack.normalize,
            self.checkpoint_state(),
            keep=self.cfg.run.keep_checkpoints,
            episodes=self._episode_state(),
            trees=self.checkpoint_trees(),
        )

    def checkpoint_trees(self) -> dict:
        """Named trees of arrays saved beside ``state.json`` (Stage 2 adds its own)."""
        return {"selector": self.stack.reward.selector.state_dict()}

    def evaluate(self, step: int) -> dict:
        import copy

        from rmtl.eval.evaluate import evaluate

        e = self.cfg.eval
        obs_rms = None
        if self.stack.normalize is not None:
            obs_rms = {k: v for k, v in self.stack.normalize.obs_rms.items()}
        result, _ = evaluate(
            self.model,
            self.cfg,
            obs_rms,
            episodes=e.episodes,
            seed=e.seed,
            difficulty=e.difficulty,
            n_envs=e.n_envs,
            clip_obs=self.stack.normalize.clip_obs if self.stack.normalize else 10.0,
            # a copy: evaluation must not touch the training envs' held choices or the RNG
            selector=copy.deepcopy(self.stack.reward.selector),
        )
        row = {"env_steps": int(step), **result.to_dict()}
        with open(self.run_dir / "eval.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
        self.model.logger.record("eval/success_rate", result.success_rate)
        keys = self.cfg.task_spec.outcome_keys
        if keys:  # the outcome nearest success (lift: lifted); a task may declare none
            self.model.logger.record(f"eval/{keys[-1]}_rate", result.rate(keys[-1]))
        if result.agreement is not None:
            self.model.logger.record("eval/agreement", result.agreement)
        self.last_eval = row
        return row

    def evaluate_or_checkpoint(self, step: int) -> dict:
        """The periodic evaluation; if it fails, training is not lost: a checkpoint is written
        first, the traceback goes to ``RUN_DIR/errors.log``, and the error is one line."""
        try:
            return self.evaluate(step)
        except Exception as exc:  # noqa: BLE001 - any failure of evaluation code
            import traceback

            with open(self.run_dir / "errors.log", "a") as f:
                f.write(f"periodic evaluation at env step {step}:\n{traceback.format_exc()}\n")
            ckpt = self.save_checkpoint()
            why = " ".join(str(exc).split())[:200] or type(exc).__name__
            raise RmtlError(
                f"the periodic evaluation at env step {step} failed ({type(exc).__name__}: {why}; "
                f"traceback in {self.run_dir / 'errors.log'}); training is saved in {ckpt}: fix "
                f"it, or set eval.every_steps=0, and rmtl train --resume {self.run_dir}"
            ) from None

    def truncate_logs_after(self, step: int) -> None:
        """After a crash, drop metric/eval rows written after the checkpoint we resume from."""
        for name in ("metrics.jsonl", "eval.jsonl"):
            path = self.run_dir / name
            if not path.exists():
                continue
            every = read_jsonl(path)  # torn and undecodable lines are dropped there
            lines = sum(1 for x in path.read_bytes().splitlines() if x.strip())

            def numeric(r):
                v = r.get("env_steps")
                return isinstance(v, (int, float)) and not isinstance(v, bool) and v == v

            keep = [r for r in every if numeric(r) and r["env_steps"] <= step]
            bad = lines - sum(1 for r in every if numeric(r))
            if bad:
                _say(f"{path}: {bad} damaged line(s) skipped (metrics are logs; training resumes)")
            path.write_text("".join(json.dumps(r) + "\n" for r in keep))
        csv_path = self.run_dir / "metrics.csv"
        if csv_path.exists():
            import csv

            with open(csv_path, newline="") as f:
                rows = list(csv.DictReader(f))
            if rows:

                def _ok(r):
                    try:
                        return int(r["env_steps"]) <= step and None not in r.values()
                    except (TypeError, ValueError):
                        return False

                with open(csv_path, "w", newline="") as f:
                    w = csv.DictWriter(f, fieldnames=list(rows[0]))
                    w.writeheader()
                    w.writerows(r for r in rows if _ok(r))

    # -- the run ---------------------------------------------------------------------------------
    def _handle_signal(self, signum, frame):
        if self._stop:
            # A second Ctrl-C gives up at once. A second SIGTERM/SIGHUP does not: supervisors
            # and a sweep's trial (its Tune worker's stop and its parent's death) send more than
            # one, and the first is still being saved.
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            return
        self._stop = self._signalled = True
        say(f"\nrmtl train: {signal.Signals(signum).name} received; saving a checkpoint")

    def signals_stop(self):
        """Within the block, SIGINT/SIGTERM/SIGHUP ask the run to stop (``self._stop``) and save
        a checkpoint, as they do in training; work in the block checks ``self._stop``."""
        return handlers(self._handle_signal)

    def request_stop(self) -> None:
        """Stop at the next env step, saving a checkpoint (what SIGINT/SIGTERM/SIGHUP do);
        thread-safe."""
        self._stop = True

    def stage_callbacks(self) -> list:
        """Callbacks that run first each step and rollout end (Stage 2: segments, the manager's
        update and the worker's freeze), before the metrics row is written."""
        return []

    def train(self, extra_callbacks=()) -> dict:
        """Run to ``run.total_steps``; ``extra_callbacks`` (SB3 callbacks) ride along."""
        cfg = self.cfg
        if self.resumed_from is not None:
            self.truncate_logs_after(int(self.model.num_timesteps))
        from rmtl.train.callbacks import OFFPOLICY_UPDATE_KEYS, UPDATE_KEYS

        cur_cb = CurriculumCallback(self.curriculum, self.run_state, on_advance=self._on_advance)
        metrics_cb = MetricsCallback(
            self.run_dir,
            self.stack.reward,
            cur_cb,
            self.run_state,
            extra=self.row_extra,
            update_keys=UPDATE_KEYS if cfg.on_policy else OFFPOLICY_UPDATE_KEYS,
            row_every=0 if cfg.on_policy else cfg.offpolicy.log_every,
        )
        callbacks = [
            *self.stage_callbacks(),
            cur_cb,
            metrics_cb,
            StopCallback(lambda: self._stop),
            PeriodicCallback(
                cfg.eval.every_steps, self.run_state, "next_eval", self.evaluate_or_checkpoint
            ),
            PeriodicCallback(
                cfg.run.checkpoint_every, self.run_state, "next_checkpoint", self.save_checkpoint
            ),
        ]
        if cfg.run.progress:
            callbacks.append(ProgressCallback(cfg.run.total_steps, cur_cb, desc=cfg.preset))
        callbacks += list(extra_callbacks)
        remaining = cfg.run.total_steps - self.model.num_timesteps
        # Signal handlers can only be installed from the main thread; a run driven from another
        # thread (a Ray Tune function trainable, a notebook executor) is stopped with
        # request_stop() instead, which saves a checkpoint the same way.
        old = {}
        if threading.current_thread() is threading.main_thread():
            old = {
                s: signal.signal(s, self._handle_signal)
                for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
            }
        t0 = time.perf_counter()
        steps0 = self.model.num_timesteps
        try:
            try:
                if remaining > 0 and not self._stop:  # (stopped in setup: Stage 2's warm start)
                    self.model.learn(
                        remaining,
                        callback=callbacks,
                        reset_num_timesteps=False,
                        # off-policy: SB3 would dump its logger every few episodes; the metrics
                        # rows dump it instead (PPO keeps its dump per rollout)
                        **({} if cfg.on_policy else {"log_interval": None}),
                    )
            except ScorerError as exc:
                import traceback

                with open(self.run_dir / "errors.log", "a") as f:
                    f.write("".join(traceback.format_exception(exc.__cause__ or exc)) + "\n")
                raise ScorerError(
                    f"{exc}; traceback in {self.run_dir / 'errors.log'}; the last checkpoint is "
                    f"kept: rmtl train --resume {self.run_dir}"
                ) from None
            wall = time.perf_counter() - t0
            interrupted = self._stop
            if (
                not interrupted
                and cfg.eval.every_steps
                and (
                    not hasattr(self, "last_eval")
                    or self.last_eval["env_steps"] != self.model.num_timesteps
                )
            ):
                step = self.model.num_timesteps
                self.evaluate_or_checkpoint(step)
                # as the periodic evaluation would have: this step is evaluated, so a resume
                # with a raised budget does not evaluate it again (a duplicate eval.jsonl row)
                every = cfg.eval.every_steps
                if step >= self.run_state.next_eval:
                    self.run_state.next_eval = (step // every + 1) * every
            final = self.save_checkpoint()  # under the handlers: a repeated SIGTERM waits for it
        finally:
            for s, h in old.items():
                # Stopped by a job signal: the process is on its way out, and a repeated SIGTERM
                # or SIGHUP (a supervisor's, a dying parent's) must not kill it before its summary
                # and exit code 130; Ctrl-C gets its handler back.
                keep_out = self._signalled and s != signal.SIGINT
                signal.signal(s, signal.SIG_IGN if keep_out else h)
        self.plot()
        steps = self.model.num_timesteps - steps0
        return {
            "run_dir": str(self.run_dir),
            "checkpoint": str(final),
            "env_steps": int(self.model.num_timesteps),
            "interrupted": interrupted,
            "wall_s": wall,
            "steps_per_s": steps / wall if wall > 0 else float("nan"),
            "curriculum_stage": self.curriculum.stage_index,
            "last_eval": getattr(self, "last_eval", None),
        }

    def row_extra(self) -> dict:
        """Further columns of each metrics row: Stage 2's manager statistics and, with
        ``offpolicy.replay_reward: relevel``, how far re-levelling moved the stored rewards."""
        shift = getattr(getattr(self.model, "replay_buffer", None), "relevel_shift", None)
        value = shift() if shift is not None else None
        return {**self.metrics_extra, **({} if value is None else {"replay_relevel_shift": value})}

    def _on_advance(self, curriculum, step):
        with open(self.run_dir / "curriculum.jsonl", "a") as f:
            f.write(json.dumps({"env_steps": int(step), "stage": curriculum.stage_index}) + "\n")

    def plot(self) -> Path | None:
        from rmtl.eval.plots import plot_training

        try:
            return plot_training(
                self.run_dir,
                title=self.cfg.preset,
                tag=self.cfg.reward_tag,
                levels=len(self.cfg.curriculum.stages) if self.cfg.curriculum.enabled else 1,
            )
        except Exception as exc:  # noqa: BLE001 - a plot must never lose a finished run
            say(f"rmtl train: could not plot ({exc})")
            return None

    def close(self) -> None:
        if self.stack is not None:
            self.stack.venv.close()
            self.stack = None


def clear_run_logs(run_dir: Path, names=RUN_LOGS) -> None:
    """Remove what a run writes while training (not its config, meta or lock): a fresh start."""
    for name in names:
        p = Path(run_dir) / name
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
