"""Distillation data: rendered frames of every view, paired with the teacher's embeddings.

Rollouts come from the task's scripted expert, its scripted failures (in turn), the expert with
Gaussian action noise, uniform random actions, and (``wander``) random actions each held for a few
steps, which carry the arm across the workspace as an RL policy's early exploration does (a
uniform random action every step only jitters it near its start). They are spread evenly over
start difficulties (the curriculum's levels), from seeds far from those evaluation and the
reward report use. The task's
rule picks the active micro-task on the state acted in, as in training, so the phase one-hot and
the teacher's surrogate progress are what a run would see.

Frames are rendered inside ``env.step`` at the student's resolution (what the student sees at run
time). A teacher that reads pixels at another input size gets its own frames of the same state
from a second renderer at its size; the PRIVILEGED surrogate embeds the state. Every image the
teacher embeds is counted.

With ``distill.label_every`` n > 1 only env steps 0, n, 2n, ... of each rollout are kept and
labelled: consecutive frames of a rollout differ little, and the teacher's labels are most of a
distilled run's cost.

Rollouts are written in shards of ``distill.shard_episodes`` (``data/shard-00000.npz``, written
to a temporary name and renamed): a killed collection resumes at the first missing shard, and
the same seeds give the same rollouts.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

KIND_CODES = {"expert": 0, "failed": 1, "noisy": 2, "random": 3, "policy": 4, "wander": 5}


@dataclass(frozen=True)
class Job:
    index: int
    kind: str
    difficulty: float
    seed: int
    variant: int = 0
    """How many rollouts of the same kind come before it (failures take the variants in turn)."""


def plan_jobs(dcfg) -> list[Job]:
    """Rollout ``i``: kind and difficulty in turn over ``kinds`` x ``difficulties``, seed
    ``seed + i``."""
    combos = [(k, float(d)) for d in dcfg.difficulties for k in dcfg.kinds]
    seen: dict[str, int] = {}
    jobs = []
    for i in range(dcfg.episodes):
        kind, d = combos[i % len(combos)]
        jobs.append(Job(i, kind, d, dcfg.seed + i, seen.get(kind, 0)))
        seen[kind] = seen.get(kind, 0) + 1
    return jobs


POLICY_INDEX = 1_000_000
"""Policy rollouts (``--policy``) are numbered from here, so a frame's rollout index says which
pool it came from; their seeds are ``distill.seed + POLICY_INDEX + i``."""


ROUND_STRIDE = 100_000
"""Refresh round r's rollouts are numbered from ``POLICY_INDEX + r * ROUND_STRIDE``."""


def policy_prefix(round_: int) -> str:
    """Shard prefix of refresh round ``round_``'s rollouts (round 0: ``policy``)."""
    return "policy" if round_ == 0 else f"policy{round_}"


def plan_policy_jobs(dcfg, round_: int = 0) -> list[Job]:
    """The on-policy refresh's rollouts: difficulties in turn, seeds apart from the base pool's
    and from the other rounds'."""
    ds = [float(d) for d in dcfg.difficulties]
    base = POLICY_INDEX + round_ * ROUND_STRIDE
    return [
        Job(base + i, "policy", ds[i % len(ds)], dcfg.seed + base + i, i)
        for i in range(dcfg.policy_episodes)
    ]


def shard_path(folder: Path, index: int, prefix: str = "shard") -> Path:
    return Path(folder) / "data" / f"{prefix}-{index:05d}.npz"


class PolicyActor:
    """A trained run's policy (stochastic actions: the spread of states RL visits), on the
    observation as its frozen normaliser saw it; seeded per rollout."""

    def __init__(self, model, obs_rms, clip: float):
        self.model, self.obs_rms, self.clip = model, obs_rms, clip

    def seed(self, seed: int) -> None:
        import torch

        torch.manual_seed(seed)

    def __call__(self, obs, action_space) -> np.ndarray:
        from rmtl.eval.evaluate import normalize_obs

        batch = {k: np.asarray(v)[None] for k, v in obs.items()}
        a, _ = self.model.predict(
            normalize_obs(batch, self.obs_rms, self.clip), deterministic=False
        )
        return np.clip(a[0], action_space.low, action_space.high).astype(np.float32)


class RolloutActor:
    """The action source of one rollout kind (``expert``, ``failed``, ``noisy``, ``random``,
    ``wander``: a uniform random action held for ``hold`` steps, then another)."""

    def __init__(self, task, kind: str, noise: float, failure_index: int, rng, hold: int = 10):
        self.kind = kind
        self.noise = float(noise)
        self.rng = rng
        self.hold = int(hold)
        self._held, self._left = None, 0
        if kind == "failed":
            kinds = task.failure_kinds
            self.picker = task.make_expert(kinds[failure_index % len(kinds)]) if kinds else None
        elif kind in ("expert", "noisy"):
            self.picker = task.make_expert("expert")
        else:
            self.picker = None

    def __call__(self, obs, action_space) -> np.ndarray:
        lo, hi = action_space.low, action_space.high
        if self.kind == "wander":
            if self._left == 0:
                self._held, self._left = self.rng.uniform(lo, hi).astype(np.float32), self.hold
            self._left -= 1
            return self._held.copy()
        if self.picker is None:
            return self.rng.uniform(lo, hi).astype(np.float32)
        a = np.asarray(self.picker(obs), dtype=np.float64)
        if self.kind == "noisy":
            a = a + self.rng.normal(0.0, self.noise, a.shape)
        return np.clip(a, lo, hi).astype(np.float32)


def teacher_needs_frames(reward_model) -> bool:
    return not reward_model.from_states


def collect_rollout(
    env,
    task,
    selector,
    reward_model,
    job: Job,
    actor,
    teacher_renderer=None,
    past_success=False,
    label_every: int = 1,
):
    """One rollout: ``(frames (T, V, H, W, 3), embeddings (T, V, D), states, phases, images)``.

    ``images`` is how many images the teacher embedded; ``past_success``: play on to the
    horizon after the task's success; ``label_every``: keep (and label) env steps 0, n, 2n, ...
    of the rollout only (the rollout itself is played step by step as before)."""
    from rmtl.rewards.terms import StepBatch, gather_facts

    env.set_difficulty_range(job.difficulty, job.difficulty)
    obs, _ = env.reset(seed=job.seed)
    selector.reset(1)
    frames, tframes, states, phases, infos = [], [], [], [], []
    for t in range(env.max_episode_steps):
        phase = int(selector.select(task.state_of(obs)[None], np.ones(1, bool))[0])
        env.set_phase(phase)
        obs, _, term, trunc, info = env.step(actor(obs, env.action_space))
        if t % label_every == 0:
            frames.append(info["rmtl/frames"])
            if teacher_renderer is not None:
                tframes.append(teacher_renderer.render())
            states.append(task.state_of(obs))
            phases.append(phase)
            infos.append(info)
        if trunc or (term and not past_success):
            break
    F = np.stack(frames)
    S = np.stack(states)
    P = np.asarray(phases, dtype=np.int64)
    teacher_frames = np.stack(tframes) if tframes else F
    batch = StepBatch(S, P, teacher_frames, gather_facts(task.facts, infos))
    emb = reward_model.embed_batch(batch).cpu().numpy().astype(np.float32)
    return F, emb, S, P, int(F.shape[0] * F.shape[1])


def write_shard(path: Path, rollouts: list[dict]) -> None:
    """Concatenate rollouts into one npz, atomically (temporary name, fsync, rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {
        "frames": np.concatenate([r["frames"] for r in rollouts]),
        "embeddings": np.concatenate([r["embeddings"] for r in rollouts]),
        "states": np.concatenate([r["states"] for r in rollouts]),
        "phases": np.concatenate([r["phases"] for r in rollouts]),
        "rollout": np.concatenate([np.full(len(r["phases"]), r["index"]) for r in rollouts]),
        "kind": np.array([KIND_CODES[r["kind"]] for r in rollouts], dtype=np.int64),
        "difficulty": np.array([r["difficulty"] for r in rollouts], dtype=np.float64),
        "seed": np.array([r["seed"] for r in rollouts], dtype=np.int64),
        "index": np.array([r["index"] for r in rollouts], dtype=np.int64),
        "teacher_images": np.array(sum(r["images"] for r in rollouts), dtype=np.int64),
        "label_every": np.array(rollouts[0]["label_every"], dtype=np.int64),
    }
    tmp = path.with_name(f".tmp-{path.name}")
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def collect(
    cfg,
    reward_model,
    folder: Path,
    jobs: list[Job],
    progress_bar: bool = True,
    policy: PolicyActor | None = None,
    prefix: str = "shard",
) -> dict:
    """Collect every shard not yet on disk; returns the counts of what was collected now.
    ``policy`` drives the ``policy`` rollouts (``--policy``), written as ``prefix-*.npz``."""
    from tqdm import tqdm

    from rmtl.envs.cameras import MultiViewRenderer
    from rmtl.envs.make import make_env
    from rmtl.phases.rule import RuleSelector
    from rmtl.run.logs import bar_interval

    d = cfg.distill
    task = cfg.task_spec
    shards = [jobs[i : i + d.shard_episodes] for i in range(0, len(jobs), d.shard_episodes)]
    todo = [(k, s) for k, s in enumerate(shards) if not shard_path(folder, k, prefix).is_file()]
    done_now = {"rollouts": 0, "teacher_images": 0, "shards": 0}
    if not todo:
        return done_now
    env = make_env(
        task,
        cameras=cfg.camera_specs(),
        resolution=d.resolution,
        visual_domain=cfg.env.visual_domain,
        phases=cfg.env.phases,
        max_episode_steps=cfg.env.max_episode_steps,
    )
    teacher_renderer = None
    tsize = int(reward_model.embedder.input_size)
    if teacher_needs_frames(reward_model) and tsize != d.resolution:
        teacher_renderer = MultiViewRenderer(env.model, env.data, env.cameras, tsize, tsize)
    selector = RuleSelector(task, cfg.selector.bins)
    n_todo = sum(len(s) for _, s in todo)
    bar = tqdm(
        total=n_todo,
        desc="distill: collect",
        unit="rollout",
        disable=not progress_bar,
        mininterval=bar_interval(),
    )
    try:
        for k, shard in todo:
            rollouts = []
            for job in shard:
                rng = np.random.default_rng([job.seed, 0xD157])
                if job.kind == "policy":
                    policy.seed(job.seed)
                    actor = policy
                else:
                    actor = RolloutActor(task, job.kind, d.noise, job.variant, rng, d.wander_hold)
                F, emb, S, P, images = collect_rollout(
                    env,
                    task,
                    selector,
                    reward_model,
                    job,
                    actor,
                    teacher_renderer,
                    d.past_success,
                    d.label_every,
                )
                rollouts.append(
                    {
                        "frames": F,
                        "embeddings": emb,
                        "states": S,
                        "phases": P,
                        "images": images,
                        "kind": job.kind,
                        "difficulty": job.difficulty,
                        "seed": job.seed,
                        "index": job.index,
                        "label_every": d.label_every,
                    }
                )
                done_now["rollouts"] += 1
                done_now["teacher_images"] += images
                bar.update(1)
            write_shard(shard_path(folder, k, prefix), rollouts)
            done_now["shards"] += 1
    finally:
        bar.close()
        if teacher_renderer is not None:
            teacher_renderer.close()
        env.close()
    return done_now


@dataclass
class Dataset:
    """Every collected frame, flattened over views: frame ``m`` is view ``view[m]`` of step
    ``step[m]`` of rollout ``rollout[m]``."""

    frames: np.ndarray  # (M, H, W, 3) uint8
    embeddings: np.ndarray  # (M, D) teacher image embeddings
    view: np.ndarray  # (M,)
    rollout: np.ndarray  # (M,)
    phases: np.ndarray  # (M,)
    n_views: int
    counts: dict


def _dataset_paths(folder: Path, n_shards: int, n_policy_shards: int, pools: list | None):
    paths = [shard_path(folder, k) for k in range(n_shards)]
    for prefix, n in pools if pools is not None else [("policy", n_policy_shards)]:
        paths += [shard_path(folder, k, prefix) for k in range(n)]
    return paths


class _Counter:
    """What a dataset holds, added up shard by shard: rollouts (by kind), steps, frames and the
    teacher images they cost."""

    def __init__(self):
        self.kinds: dict[str, int] = {}
        self.steps = self.images = self.n_views = 0
        self.label_every: set[int] = set()
        self._names = {v: k for k, v in KIND_CODES.items()}

    def add(self, z, T: int, V: int) -> None:
        self.n_views = V
        self.steps += T
        # shards written before ``distill.label_every`` existed kept every step
        self.label_every.add(int(z["label_every"]) if "label_every" in z.files else 1)
        for c in z["kind"]:
            name = self._names[int(c)]
            self.kinds[name] = self.kinds.get(name, 0) + 1
        self.images += int(z["teacher_images"])

    def counts(self) -> dict:
        return {
            "rollouts": int(sum(self.kinds.values())),
            "rollouts_by_kind": self.kinds,
            "steps": int(self.steps),
            "frames": int(self.steps * self.n_views),
            "teacher_images": self.images,
            "label_every": sorted(self.label_every),
        }


def shard_counts(
    folder: Path, n_shards: int, n_policy_shards: int = 0, pools: list | None = None
) -> dict:
    """``load_dataset(...).counts`` without loading the frames (each shard's embeddings and its
    small per-rollout arrays are read; the frames are most of a shard)."""
    counter = _Counter()
    for path in _dataset_paths(folder, n_shards, n_policy_shards, pools):
        with np.load(path, allow_pickle=False) as z:
            counter.add(z, *z["embeddings"].shape[:2])
    return counter.counts()


def load_dataset(
    folder: Path, n_shards: int, n_policy_shards: int = 0, pools: list | None = None
) -> Dataset:
    """The base shards, then round 0's ``n_policy_shards`` policy shards, or, given ``pools``
    (``(prefix, n_shards)`` per refresh round), every round's."""
    frames, emb, view, rollout, phases = [], [], [], [], []
    counter = _Counter()
    for path in _dataset_paths(folder, n_shards, n_policy_shards, pools):
        with np.load(path, allow_pickle=False) as z:
            F, E = z["frames"], z["embeddings"]
            T, V = F.shape[:2]
            counter.add(z, T, V)
            frames.append(F.reshape(T * V, *F.shape[2:]))
            emb.append(E.reshape(T * V, -1))
            view.append(np.tile(np.arange(V), T))
            rollout.append(np.repeat(z["rollout"], V))
            phases.append(np.repeat(z["phases"], V))
    return Dataset(
        np.concatenate(frames),
        np.concatenate(emb),
        np.concatenate(view),
        np.concatenate(rollout),
        np.concatenate(phases),
        counter.n_views,
        counter.counts(),
    )
