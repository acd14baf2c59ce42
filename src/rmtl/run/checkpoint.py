"""Checkpoints: everything a run needs to continue exactly, in data formats, written atomically.

``RUN_DIR/checkpoints/step_000012345/``:

* ``policy.pt`` -- policy/value parameters and the Adam state, tensors only (loaded with
  ``torch.load(weights_only=True)``); the worker object is rebuilt from the run's config. An
  off-policy worker (SAC/TQC) adds its actor's, critics' and entropy coefficient's optimisers and
  its learned log entropy coefficient (SB3's own list, ``_get_torch_save_params``);
* ``ppo.json`` -- the worker's counters (``num_timesteps``, updates, episode statistics);
* ``replay.json`` + ``replay.npz`` -- an off-policy worker's replay buffer: its filled rows of
  observations, next observations, actions, final rewards, dones and timeouts, and its write
  position (0.57 kB per transition on the Fetch tasks, whose observations are float64: 1M transitions are 0.57 GB per checkpoint);
* ``vecnormalize.npz`` -- the observation normaliser's running statistics (also used by eval);
* ``state.json`` -- curriculum state, reward-wrapper counters and shaping calibration, selector
  state, trainer counters;
* ``rng.json`` + ``rng.npz`` -- python, numpy and torch RNG states of the learner;
* ``selector.json`` + ``selector.npz`` -- the micro-task selector (a learned manager's weights,
  exploration RNG, input normaliser); Stage 2 adds ``stage2.json`` + ``.npz`` (the manager's
  optimiser, open segments, freeze state);
* ``episodes.json`` + ``episodes.npz`` -- the episodes in flight: every env's simulation state,
  step counter and RNG, the reward wrapper's per-env state, the monitor's running returns, PPO's
  last observation / episode-start flags;
* ``manifest.json`` -- size and SHA-256 of every file above (written last).

Nothing is unpickled: arrays are read with ``np.load(allow_pickle=False)``, tensors with
``torch.load(weights_only=True)``, the rest is JSON. A run directory someone sent you cannot run
code when you evaluate or resume it (``docs/security.md``).

Writing: into ``.tmp-step_...``, every file fsynced, the manifest last; then renamed into place.
Replacing an existing step renames the old one aside first and removes it only once the new one
is in place; a run killed at any point leaves an intact checkpoint (stale temporary folders are
cleaned up, an old one left aside is restored if the new one never landed). Reading: the manifest
is verified; a damaged latest checkpoint is skipped, with one line, for the newest intact one.
"""

from __future__ import annotations

import errno
import fcntl
import json
import math
import os
import random
import shutil
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rmtl.errors import FilesystemError, RmtlError
from rmtl.run.fs import file_sha256

CKPT_DIR = "checkpoints"
FORMAT = 2
MANIFEST = "manifest.json"
_TMP, _OLD = ".tmp-", ".old-"


def checkpoint_name(step: int) -> str:
    return f"step_{step:09d}"


# -- trees of arrays and scalars <-> JSON + npz -------------------------------------------------
def to_data(obj: Any, arrays: dict[str, np.ndarray], path: str = "x") -> Any:
    """A JSON-able copy of ``obj``; its numpy arrays go into ``arrays`` under their path."""
    if isinstance(obj, np.ndarray):
        if obj.dtype == object:
            raise TypeError(f"{path}: object arrays cannot be stored without pickle")
        arrays[path] = obj
        return {"__array__": path}
    if isinstance(obj, torch.Tensor):
        arrays[path] = obj.detach().cpu().numpy()
        return {"__tensor__": path}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple):
        return {"__tuple__": [to_data(v, arrays, f"{path}.{i}") for i, v in enumerate(obj)]}
    if isinstance(obj, list):
        return [to_data(v, arrays, f"{path}.{i}") for i, v in enumerate(obj)]
    if isinstance(obj, dict):
        if not all(isinstance(k, str) for k in obj):
            raise TypeError(f"{path}: only string keys can be stored")
        return {k: to_data(v, arrays, f"{path}.{k}") for k, v in obj.items()}
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise TypeError(f"{path}: cannot store {type(obj).__name__} without pickle")


def from_data(obj: Any, arrays) -> Any:
    """Inverse of :func:`to_data`."""
    if isinstance(obj, dict):
        if "__array__" in obj:
            return np.array(arrays[obj["__array__"]], copy=True)
        if "__tensor__" in obj:
            return torch.from_numpy(np.array(arrays[obj["__tensor__"]], copy=True))
        if "__tuple__" in obj:
            return tuple(from_data(v, arrays) for v in obj["__tuple__"])
        return {k: from_data(v, arrays) for k, v in obj.items()}
    if isinstance(obj, list):
        return [from_data(v, arrays) for v in obj]
    return obj


def _write_tree(folder: Path, stem: str, obj: Any) -> None:
    arrays: dict[str, np.ndarray] = {}
    data = to_data(obj, arrays)
    _write_file(folder / f"{stem}.json", json.dumps(data).encode())
    with open(folder / f"{stem}.npz", "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())


def _read_tree(folder: Path, stem: str) -> Any:
    data = json.loads((folder / f"{stem}.json").read_text())
    with np.load(folder / f"{stem}.npz", allow_pickle=False) as arrays:
        return from_data(data, arrays)


def _write_file(path: Path, payload: bytes) -> None:
    with open(path, "wb") as f:
        f.write(payload)
        f.flush()
        os.fsync(f.fileno())


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _sha256(path: Path) -> str:
    return file_sha256(path)


# -- RNG ------------------------------------------------------------------------------------------
def rng_state() -> dict:
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),  # noqa: NPY002 - SB3 and user code use the global RNG
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: dict) -> None:
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    np.random.set_state(state["numpy"])  # noqa: NPY002
    torch.set_rng_state(state["torch"])


# -- listing, verifying, recovering ----------------------------------------------------------------
def list_checkpoints(run_dir: Path) -> list[Path]:
    """Complete-looking checkpoints (with a ``state.json``), oldest first."""
    d = Path(run_dir) / CKPT_DIR
    if not d.is_dir():
        return []
    return sorted(
        p for p in d.iterdir() if p.name.startswith("step_") and (p / "state.json").is_file()
    )


def verify_checkpoint(ckpt: Path) -> str | None:
    """None if intact, else why not (one phrase)."""
    ckpt = Path(ckpt)
    if (ckpt / "model.zip").is_file() and not (ckpt / MANIFEST).is_file():
        return "written by rmtl 0.1 (pickled files, which this version never loads)"
    try:
        manifest = json.loads((ckpt / MANIFEST).read_text())
        files = manifest["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return "no readable manifest"
    for name, meta in files.items():
        p = ckpt / name
        if not p.is_file():
            return f"{name} is missing"
        if p.stat().st_size != meta["size"]:
            return f"{name} is truncated or changed ({p.stat().st_size} of {meta['size']} bytes)"
        if _sha256(p) != meta["sha256"]:
            return f"{name} does not match its checksum"
    return None


def recover(run_dir: Path) -> None:
    """Clean up after a run killed while checkpointing (see the module docstring)."""
    root = Path(run_dir) / CKPT_DIR
    if not root.is_dir():
        return
    for p in root.iterdir():
        if p.name.startswith(_TMP):
            shutil.rmtree(p, ignore_errors=True)
        elif p.name.startswith(_OLD):
            final = root / p.name[len(_OLD) :]
            if final.is_dir() and verify_checkpoint(final) is None:
                shutil.rmtree(p, ignore_errors=True)
            else:  # the replacement never landed: the old one is the checkpoint
                shutil.rmtree(final, ignore_errors=True)
                p.rename(final)


def latest_checkpoint(run_dir: Path, warn: Callable[[str], None] | None = None) -> Path | None:
    """The newest *intact* checkpoint; damaged newer ones are reported through ``warn``."""
    skipped = []
    for ckpt in reversed(list_checkpoints(run_dir)):
        why = verify_checkpoint(ckpt)
        if why is None:
            if skipped and warn is not None:
                warn(f"checkpoint {', '.join(skipped)} damaged; using {ckpt.name}")
            return ckpt
        skipped.append(f"{ckpt.name} ({why})")
    if skipped:
        raise RmtlError(f"{run_dir}: no intact checkpoint: {'; '.join(skipped)}")
    return None


# -- writing ----------------------------------------------------------------------------------------
def _attr(obj, dotted: str):
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def model_tensors(model) -> dict:
    """The worker's tensors: ``policy`` and (PPO) ``optimizer``, as checkpoints always held; an
    off-policy worker's further optimisers (``optimizers``) and variables (``variables``), from
    SB3's own list of what its ``save`` keeps."""
    names, variables = model._get_torch_save_params()
    out: dict = {"policy": model.policy.state_dict()}
    optimizers = {n: _attr(model, n).state_dict() for n in names if n != "policy"}
    if set(optimizers) == {"policy.optimizer"}:  # PPO: the layout of every earlier checkpoint
        out["optimizer"] = optimizers["policy.optimizer"]
    else:
        out["optimizers"] = optimizers
        out["variables"] = {n: _attr(model, n).detach().clone() for n in variables}
    return out


def replay_state(buf) -> dict:
    """An SB3 (dict) replay buffer's filled rows and position, as arrays (no pickle)."""
    if hasattr(buf, "finalize_rewards"):
        buf.finalize_rewards()  # overlapped scoring: no placeholder reward is saved
    n = buf.buffer_size if buf.full else buf.pos
    cols = getattr(buf, "columns", None)
    return {
        "pos": int(buf.pos),
        "full": bool(buf.full),
        "buffer_size": int(buf.buffer_size),
        "n_envs": int(buf.n_envs),
        "observations": {k: v[:n] for k, v in buf.observations.items()},
        "next_observations": {k: v[:n] for k, v in buf.next_observations.items()},
        "actions": buf.actions[:n],
        "rewards": buf.rewards[:n],
        "dones": buf.dones[:n],
        "timeouts": buf.timeouts[:n],
        # offpolicy.replay_reward: relevel -- what re-levels each row (absent otherwise)
        **({"columns": {k: v[:n] for k, v in cols.items()}} if cols else {}),
    }


def load_replay(buf, state: dict, ckpt: Path) -> None:
    """Fill a freshly built replay buffer from :func:`replay_state`'s tree."""
    if (int(state["buffer_size"]), int(state["n_envs"])) != (buf.buffer_size, buf.n_envs):
        raise RmtlError(
            f"{ckpt}: its replay buffer holds {state['buffer_size']} rows x {state['n_envs']} "
            f"envs, this run's is {buf.buffer_size} x {buf.n_envs} (offpolicy.buffer_size or "
            "env.n_envs changed since): resume with the run's saved config"
        )
    n = int(state["rewards"].shape[0])
    for name in ("observations", "next_observations"):
        for k, v in state[name].items():
            getattr(buf, name)[k][:n] = v
    for name in ("actions", "rewards", "dones", "timeouts"):
        getattr(buf, name)[:n] = state[name]
    columns = state.get("columns") or {}
    if set(columns) != set(getattr(buf, "columns", None) or {}):
        raise RmtlError(
            f"{ckpt}: its replay buffer was kept for offpolicy.replay_reward="
            f"{'relevel' if columns else 'stored'}, this run's config says otherwise: resume "
            "with the run's saved config"
        )
    for k, v in columns.items():
        buf.columns[k][:n] = v
    buf.pos, buf.full = int(state["pos"]), bool(state["full"])


def ppo_counters(model) -> dict:
    return {
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(model._n_updates),
        "episode_num": int(model._episode_num),
        "ep_info_buffer": [dict(e) for e in (model.ep_info_buffer or [])],
        "ep_success_buffer": list(model.ep_success_buffer or []),
    }


def save_checkpoint(
    run_dir: Path,
    step: int,
    model,
    normalize,
    state: dict,
    keep: int,
    episodes=None,
    trees: dict[str, Any] | None = None,
) -> Path:
    """Write one checkpoint atomically and prune older periodic ones (keeping ``keep``).

    ``trees`` are further named trees of arrays/tensors/scalars (``NAME.json`` + ``NAME.npz``):
    the selector (a learned manager's weights, RNG), Stage 2's optimiser and segments."""
    root = Path(run_dir) / CKPT_DIR
    root.mkdir(parents=True, exist_ok=True)
    final = root / checkpoint_name(step)
    tmp = root / f"{_TMP}{checkpoint_name(step)}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir()
        with open(tmp / "policy.pt", "wb") as f:
            torch.save(model_tensors(model), f)
            f.flush()
            os.fsync(f.fileno())
        _write_file(tmp / "ppo.json", json.dumps(to_data(ppo_counters(model), {})).encode())
        replay = getattr(model, "replay_buffer", None)
        if replay is not None:
            _write_tree(tmp, "replay", replay_state(replay))
        if normalize is not None:
            stats = {
                f"{k}.{a}": np.asarray(getattr(rms, a), dtype=np.float64)
                for k, rms in normalize.obs_rms.items()
                for a in ("mean", "var", "count")
            }
            stats["clip_obs"] = np.asarray(normalize.clip_obs, dtype=np.float64)
            with open(tmp / "vecnormalize.npz", "wb") as f:
                np.savez(f, **stats)
                f.flush()
                os.fsync(f.fileno())
        _write_tree(tmp, "rng", rng_state())
        if episodes is not None:
            _write_tree(tmp, "episodes", episodes)
        for name, tree in (trees or {}).items():
            if name in ("rng", "episodes", "state", "ppo", "manifest", "replay"):
                raise ValueError(f"checkpoint tree name {name!r} is taken")
            _write_tree(tmp, name, tree)
        _write_file(tmp / "state.json", json.dumps(state, indent=1).encode())
        files = {p.name: {"size": p.stat().st_size, "sha256": _sha256(p)} for p in tmp.iterdir()}
        _write_file(
            tmp / MANIFEST, json.dumps({"format": FORMAT, "files": files}, indent=1).encode()
        )
        _fsync_dir(tmp)
    except BaseException as exc:
        why = _write_failure(exc, root)  # before the cleanup frees the space it looks for
        shutil.rmtree(tmp, ignore_errors=True)  # no temporary left; the previous step is intact
        if why is None:
            raise
        prev = list_checkpoints(run_dir)
        kept = (
            f"{prev[-1].name} is intact" if prev else "there is no earlier one; --resume restarts"
        )
        raise FilesystemError(
            f"checkpoint {final.name} could not be written in {root} ({why}); {kept}: make room "
            f"or fix the folder, then `rmtl train --resume {Path(run_dir)}`"
        ) from None
    old = root / f"{_OLD}{final.name}"
    if final.exists():  # the new step is complete before the old one goes
        shutil.rmtree(old, ignore_errors=True)
        final.rename(old)
    tmp.rename(final)
    _fsync_dir(root)
    shutil.rmtree(old, ignore_errors=True)
    for stale in list_checkpoints(run_dir)[:-keep]:
        _remove_unless_read(stale)  # one being evaluated goes at the next rotation
    return final


# -- readers and rotation ------------------------------------------------------------------------
_READ_LOCKS: dict[str, int] = {}


def hold_for_reading(ckpt: Path) -> bool:
    """Hold a shared lock on ``ckpt`` until the process ends (or :func:`release_reads`):
    rotation does not remove a checkpoint someone reads. False if it is already gone."""
    key = str(Path(ckpt).resolve())
    if key in _READ_LOCKS:
        return (Path(ckpt) / "state.json").is_file()
    try:
        fd = os.open(ckpt, os.O_RDONLY)
    except FileNotFoundError:
        return False
    fcntl.flock(fd, fcntl.LOCK_SH)
    if not (Path(ckpt) / "state.json").is_file():  # removed between listing and locking
        os.close(fd)
        return False
    _READ_LOCKS[key] = fd
    return True


def release_reads() -> None:
    """Drop every read lock :func:`hold_for_reading` took."""
    for fd in _READ_LOCKS.values():
        os.close(fd)
    _READ_LOCKS.clear()


def _remove_unless_read(ckpt: Path) -> bool:
    try:
        fd = os.open(ckpt, os.O_RDONLY)
    except FileNotFoundError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return False
    try:
        shutil.rmtree(ckpt, ignore_errors=True)
    finally:
        os.close(fd)
    return True


def _write_failure(exc: BaseException, root: Path) -> str | None:
    """Why a checkpoint write failed, if the filesystem refused it (None: a bug, re-raised)."""
    from rmtl.run.fs import FS_ERRNOS, disk_is_full

    if isinstance(exc, OSError) and exc.errno in FS_ERRNOS:
        return exc.strerror or str(exc)
    if isinstance(exc, (OSError, RuntimeError)) and disk_is_full(root):
        return "no space left on the device"  # torch.save reports a full disk as RuntimeError
    return None


# -- reading ----------------------------------------------------------------------------------------
def read_state(ckpt: Path) -> dict:
    return json.loads((Path(ckpt) / "state.json").read_text())


def read_rng(ckpt: Path) -> dict:
    return _read_tree(Path(ckpt), "rng")


def read_episodes(ckpt: Path):
    if not (Path(ckpt) / "episodes.json").is_file():
        return None
    return _read_tree(Path(ckpt), "episodes")


def read_tree(ckpt: Path, name: str):
    """A named tree written with ``save_checkpoint(trees=...)``, or None if absent."""
    if not (Path(ckpt) / f"{name}.json").is_file():
        return None
    return _read_tree(Path(ckpt), name)


def load_selector(cfg, ckpt: Path):
    """The run's selector with its checkpointed state (a learned manager's weights)."""
    from rmtl.run.build import make_selector

    sel = make_selector(cfg)
    saved = read_tree(ckpt, "selector")
    if saved is not None:
        sel.load_state_dict(saved)
    elif getattr(sel, "stateful", False):
        raise RmtlError(
            f"{ckpt}: no selector state although the run's selector is {cfg.selector.kind}"
        )
    return sel


def read_policy(ckpt: Path) -> dict:
    """Tensors only: ``torch.load(weights_only=True)`` refuses anything that could run code."""
    path = Path(ckpt) / "policy.pt"
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except OSError:
        raise
    except Exception as exc:  # noqa: BLE001 - the safe unpickler raises several kinds
        if not path.is_file():  # removed while being read (a rotating run): not a refusal
            raise FileNotFoundError(errno.ENOENT, "removed while being read", str(path)) from None
        raise RmtlError(
            f"{ckpt}/policy.pt holds more than tensors and was not loaded "
            f"({type(exc).__name__}); rmtl never runs code from a run directory"
        ) from None


def read_ppo_counters(ckpt: Path) -> dict:
    return json.loads((Path(ckpt) / "ppo.json").read_text())


def load_obs_rms(ckpt: Path):
    """``{key: RunningMeanStd}`` and the clip of the checkpoint's normaliser (None if none)."""
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    path = Path(ckpt) / "vecnormalize.npz"
    if not path.is_file():
        return None, 10.0
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    out = {}
    for name in data:
        if name.endswith(".mean"):
            key = name[: -len(".mean")]
            rms = RunningMeanStd(shape=data[name].shape)
            rms.mean = data[f"{key}.mean"].copy()
            rms.var = data[f"{key}.var"].copy()
            rms.count = float(data[f"{key}.count"])
            out[key] = rms
    return out, float(data["clip_obs"])


def restore_model(model, ckpt: Path, replay: bool = True) -> None:
    """Load a checkpoint's weights, optimiser state and counters into a freshly built worker
    (and, off-policy with ``replay``, its replay buffer)."""
    from collections import deque

    blob = read_policy(ckpt)
    model.policy.load_state_dict(blob["policy"])
    if "optimizer" in blob:
        model.policy.optimizer.load_state_dict(blob["optimizer"])
    else:
        for name, sd in blob.get("optimizers", {}).items():
            _attr(model, name).load_state_dict(sd)
        with torch.no_grad():
            for name, t in blob.get("variables", {}).items():
                _attr(model, name).copy_(t)
    if replay and getattr(model, "replay_buffer", None) is not None:
        if not (Path(ckpt) / "replay.json").is_file():
            raise RmtlError(f"{ckpt}: an off-policy worker's checkpoint without its replay buffer")
        load_replay(model.replay_buffer, _read_tree(Path(ckpt), "replay"), ckpt)
    c = read_ppo_counters(ckpt)
    for key in ("num_timesteps", "n_updates", "episode_num"):
        v = c.get(key)
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise RmtlError(
                f"{ckpt}: ppo.json's {key} is {v!r}, not a count (>= 0); the checkpoint is "
                "damaged: resume from an earlier one (delete this folder)"
            )
    model.num_timesteps = int(c["num_timesteps"])
    model._n_updates = int(c["n_updates"])
    model._episode_num = int(c["episode_num"])
    model.ep_info_buffer = deque(c["ep_info_buffer"], maxlen=model._stats_window_size)
    model.ep_success_buffer = deque(c["ep_success_buffer"], maxlen=model._stats_window_size)


def resolve_checkpoint(target: Path, warn: Callable[[str], None] | None = None):
    """(run_dir, checkpoint) from a run directory or a checkpoint folder, verified."""
    target = Path(target)
    if (target / "state.json").is_file():
        why = verify_checkpoint(target)
        if why is not None:
            raise RmtlError(f"{target}: checkpoint {why}")
        return target.parent.parent, target
    if (target / "config.yaml").is_file():
        ckpt = latest_checkpoint(target, warn)
        if ckpt is None:
            raise RmtlError(f"{target}: this run has no checkpoint yet")
        return target, ckpt
    raise RmtlError(
        f"{target}: neither a run directory (config.yaml) nor a checkpoint (state.json)"
    )


def parse_step(text: str) -> int:
    """``560000``, ``560k``, ``1.2M`` -> env steps (an int)."""
    t = text.strip().lower().replace("_", "")
    mult = {"k": 10**3, "m": 10**6}.get(t[-1:], 1)
    try:
        value = float(t[:-1] if mult > 1 else t)
    except ValueError:
        raise RmtlError(f"@{text}: not a step count (e.g. @560000 or @560k)") from None
    if not math.isfinite(value) or not math.isfinite(value * mult):
        raise RmtlError(f"@{text}: a step count is a finite number (e.g. @560000 or @560k)")
    if value < 0:
        raise RmtlError(f"@{text}: a step count is >= 0")
    return int(round(value * mult))


def split_at_step(target: str | Path) -> tuple[Path, int | None]:
    """``RUN@STEP`` -> (RUN, STEP); a plain path -> (path, None)."""
    text = str(target)
    if Path(text).exists():  # a folder whose name holds an "@"
        return Path(text), None
    base, sep, at = text.rpartition("@")
    if not sep or not base or "/" in at:
        return Path(text), None
    return Path(base), parse_step(at)


def at_step(target: str | Path) -> Path:
    """``RUN@STEP`` -> that run's checkpoint at env step STEP (within one rollout after it, where
    periodic checkpoints land); anything else is returned as a path."""
    from rmtl.config.load import load_run_config

    run, step = split_at_step(target)
    if step is None:
        return run
    if not (run / "config.yaml").is_file():
        raise RmtlError(f"{target}: @STEP needs a run directory ({run} has no config.yaml)")
    cfg = load_run_config(run)
    return checkpoint_at(run, step, slack=cfg.steps_per_update)


def step_of(ckpt: Path) -> int | None:
    """The env step in a checkpoint folder's name (``step_000280576`` -> 280576), or None."""
    name = Path(ckpt).name
    digits = name.removeprefix("step_")
    return int(digits) if name.startswith("step_") and digits.isdigit() else None


def checkpoint_at(run_dir: Path, step: int, slack: int = 0) -> Path:
    """The run's checkpoint at env step ``step``: exactly, or the first one after it within
    ``slack`` steps (periodic checkpoints land at the first rollout boundary past their step).

    Raises:
        RmtlError: no such checkpoint; the message lists the steps there are.
    """
    cks = list_checkpoints(run_dir)
    steps = [step_of(c) for c in cks]
    for c, s in zip(cks, steps):
        if step <= s <= step + slack:
            why = verify_checkpoint(c)
            if why is not None:
                raise RmtlError(f"{c}: checkpoint {why}")
            return c
    have = ", ".join(f"{s:,}" for s in steps) or "none"
    raise RmtlError(
        f"{run_dir}: no checkpoint at step {step:,} (checkpoints there: {have}; older ones are "
        "rotated away unless run.keep_checkpoints keeps them)"
    )


def load_checkpoint_for_eval(target: Path, warn: Callable[[str], None] | None = None):
    """Config, PPO model, normaliser statistics and checkpoint path of a run or checkpoint."""
    from rmtl.config.load import load_run_config
    from rmtl.run.build import make_model, spaces_env

    target = Path(target)
    for _attempt in range(_READ_ATTEMPTS):
        run_dir, ckpt = resolve_checkpoint(target, warn)
        if not hold_for_reading(ckpt):  # rotated away since it was listed: the next newest
            continue
        cfg = load_run_config(run_dir)
        venv = spaces_env(cfg)
        try:
            with warnings.catch_warnings():  # a 1-env shell: SB3's batch-size advice is moot
                warnings.filterwarnings("ignore", message=".*mini-batch size.*")
                model = make_model(cfg, venv, device="cpu", eval_shell=True)
            restore_model(model, ckpt, replay=False)
            obs_rms, _clip = load_obs_rms(ckpt)
        except FileNotFoundError:  # replaced under us (the same step written again)
            if ckpt == target:
                raise RmtlError(
                    f"{target}: the checkpoint was removed while being read (its run rotates "
                    "checkpoints); evaluate the run directory instead"
                ) from None
            continue
        finally:
            venv.close()
        return cfg, model, obs_rms, ckpt
    raise RmtlError(f"{target}: its checkpoints kept changing while being read; try again")


_READ_ATTEMPTS = 5
