"""The shared-memory frame ring: the same frames as ``info`` carries, with only slot indices in
the pipes; terminal frames stay the terminal step's; the ring's file goes with it."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

from rmtl.envs.frames import FrameRing
from rmtl.envs.make import make_vec_env
from rmtl.tasks import get_task
from tests.fakes import FetchLiftEnv


def test_ring_views_writers_and_cleanup():
    ring = FrameRing(n_envs=2, views=3, height=4, width=5, slots=3)
    path = Path(ring.path)
    assert path.exists() and ring.nbytes == 3 * 2 * 3 * 4 * 5 * 3
    writers = [pickle.loads(pickle.dumps(ring.writer(i))) for i in range(2)]  # as a worker gets it
    for step in range(4):  # wraps round the 3 slots
        for i, w in enumerate(writers):
            slot, view = w.next_view()
            assert slot == step % 3 and view.shape == (3, 4, 5, 3)
            view[:] = 10 * step + i
        got = ring.read([step % 3, step % 3])
        assert np.shares_memory(got, ring.array)  # one step of all envs: a view, no copy
        assert got[0].min() == got[0].max() == 10 * step and got[1].max() == 10 * step + 1
    mixed = ring.read([0, 1])  # envs naming different slots (never in a vec env): a copy
    assert mixed.shape == (2, 3, 4, 5, 3)
    assert mixed[0, 0, 0, 0, 0] == 30 and mixed[1, 0, 0, 0, 0] == 11  # steps 3 and 1
    ring.close()
    assert not path.exists()
    with pytest.raises(ValueError, match="at least 2"):
        FrameRing(1, 1, 2, 2, slots=1)


def test_ring_frames_equal_info_frames_in_worker_processes():
    """Two envs in worker processes, the same seeds and actions: frames read from the ring equal
    the frames pickled in ``info``, step for step, including the terminal step's (auto-reset)."""
    task = get_task("fetch_lift")
    kw = dict(task=task, cameras=["front", "close_up"], resolution=32, max_episode_steps=3)
    ring = FrameRing(2, 2, 32, 32, slots=4)
    a = make_vec_env(2, 7, kind="subproc", **kw)
    b = make_vec_env(2, 7, kind="subproc", frame_ring=ring, **kw)
    try:
        a.reset(), b.reset()
        rng = np.random.default_rng(0)
        for t in range(5):  # 3-step episodes: t = 2 is a terminal step, reset after it
            act = rng.uniform(-1, 1, (2, 4)).astype(np.float32)
            a.step_async(act), b.step_async(act)
            (_, _, da, ia), (_, _, db, ib) = a.step_wait(), b.step_wait()
            assert (da == db).all() and da.all() == (t == 2)
            assert "rmtl/frames" not in ib[0] and ib[0]["rmtl/frame_slot"] == t % 4
            ref = np.stack([info["rmtl/frames"] for info in ia])
            np.testing.assert_array_equal(ring.read([i["rmtl/frame_slot"] for i in ib]), ref)
    finally:
        a.close(), b.close(), ring.close()


def test_env_renders_into_its_sink_in_process():
    ring = FrameRing(1, 1, 24, 24, slots=2)
    env = FetchLiftEnv(cameras=["front"], width=24, frame_sink=ring.writer(0))
    ref = FetchLiftEnv(cameras=["front"], width=24)
    env.reset(seed=3), ref.reset(seed=3)
    _, _, _, _, info = env.step(np.zeros(4))
    _, _, _, _, rinfo = ref.step(np.zeros(4))
    np.testing.assert_array_equal(ring.read([info["rmtl/frame_slot"]])[0], rinfo["rmtl/frames"])
    env.close(), ref.close(), ring.close()


def test_a_training_stack_leaves_no_file_behind(tmp_path):
    """Once every env worker has mapped the ring, its file is removed: a killed run leaves
    nothing in /dev/shm, and the frames still arrive."""
    import glob

    from rmtl.config.load import load_config
    from rmtl.run.build import build_env_stack, make_embedder, make_reward_model, make_term

    cfg = load_config(
        "smoke",
        [
            "env.n_envs=2",
            "env.vec_env=subproc",
            "render.views=[front,close_up]",
            "vlm.model=simulated",
            "vlm.simulated.latency_s=0",
            "vlm.simulated.image_size=32",
        ],
    )
    before = set(glob.glob("/dev/shm/rmtl-frames-*"))
    emb = make_embedder(cfg)
    stack = build_env_stack(cfg, 2, 0, make_term(cfg, make_reward_model(cfg, emb)), 32)
    try:
        ring = stack.reward.frame_ring
        assert ring is not None and not Path(ring.path).exists()
        assert set(glob.glob("/dev/shm/rmtl-frames-*")) == before
        stack.venv.reset()
        _, rewards, _, infos = stack.venv.step(np.zeros((2, 4), np.float32))
        stack.reward.drain()
        assert np.isfinite(infos[0]["rmtl/raw_reward"]) and ring.array[0].max() > 0
    finally:
        stack.venv.close()
