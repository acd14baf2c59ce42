"""The shared VLM scorer (``vlm.backend: ray``): same scores bit for bit as in-process, batched
across runs, one actor per model, one-line errors."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import torch

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.xdist_group("ray")  # one local Ray instance at a time

from rmtl.config.load import load_config  # noqa: E402
from rmtl.errors import ConfigError, WeightsError  # noqa: E402
from rmtl.run.build import make_embedder, make_reward_model  # noqa: E402
from rmtl.vlm import shared  # noqa: E402


@pytest.fixture(scope="module")
def cluster():
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        namespace=shared.NAMESPACE,
        log_to_driver=False,
        configure_logging=False,
    )
    yield
    shared.stop_shared_embedders()
    ray.shutdown()


def _cfg(*extra):
    return load_config("smoke", ["vlm.image_size=32", *extra])


def _frames(seed, n=4, v=6, s=32):
    return np.random.default_rng(seed).integers(0, 256, (n, v, s, s, 3), dtype=np.uint8)


def test_scores_equal_in_process_bit_for_bit_under_concurrent_batching(
    cluster, monkeypatch, request
):
    # one torch thread on both sides: float sums differ in their last bits between thread
    # counts (and MKL picks fewer threads on a busy machine), whichever process computes them
    torch_threads = torch.get_num_threads()
    request.addfinalizer(lambda: torch.set_num_threads(torch_threads))
    torch.set_num_threads(1)
    monkeypatch.setenv("MKL_DYNAMIC", "FALSE")
    one = "vlm.ray.threads=1"
    local = make_reward_model(_cfg(), make_embedder(_cfg()))
    client = make_embedder(_cfg("vlm.backend=ray", "vlm.ray.batch_wait_ms=50", one))
    assert isinstance(client, shared.RayEmbedder)
    remote = make_reward_model(_cfg("vlm.backend=ray", one), client)
    assert np.array_equal(local.scorer.targets.numpy(), remote.scorer.targets.numpy())
    phases = np.array([0, 1, 2, 1])
    frames = [_frames(i) for i in range(4)]
    want = [local.score(f, phases) for f in frames]
    before = client.stats()
    got = [None] * len(frames)

    def run(i):  # four "runs" asking at once: their requests share forward passes
        got[i] = remote.score(frames[i], phases)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(frames))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    after = client.stats()
    for w, g in zip(want, got):
        assert g.dtype == w.dtype and np.array_equal(g, w)  # bit for bit
    requests = after["requests"] - before["requests"]
    passes = after["passes"] - before["passes"]
    assert requests == len(frames)
    assert passes < requests  # batched across the concurrent requests


def test_one_actor_per_model(cluster):
    a = shared.actor_name(_cfg("vlm.backend=ray").vlm, 0)
    assert a == shared.actor_name(_cfg("vlm.backend=ray", "ppo.learning_rate=1e-4").vlm, 0)
    # random weights are drawn from the seed: another seed is another model
    assert a != shared.actor_name(_cfg("vlm.backend=ray").vlm, 1)
    assert a != shared.actor_name(_cfg("vlm.backend=ray", "vlm.image_size=48").vlm, 0)
    e1 = make_embedder(_cfg("vlm.backend=ray"))
    e2 = make_embedder(_cfg("vlm.backend=ray"))
    assert e1.info["pid"] == e2.info["pid"]


def test_unloadable_weights_are_one_line_and_the_actor_is_removed(cluster, tmp_path):
    missing = tmp_path / "nope.safetensors"
    cfg = _cfg("vlm.backend=ray", f"vlm.pretrained={missing}")
    with pytest.raises(WeightsError) as info:
        make_embedder(cfg)
    msg = str(info.value)
    assert "\n" not in msg and "vlm.pretrained" in msg
    name = shared.actor_name(cfg.vlm, 0)
    with pytest.raises(ValueError):
        ray.get_actor(name, namespace=shared.NAMESPACE)


def test_surrogate_cannot_be_shared():
    with pytest.raises(ConfigError, match="vlm.backend"):
        load_config("surrogate", ["vlm.backend=ray"])
