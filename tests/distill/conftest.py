import pytest

TINY = [
    "distill.episodes=4",
    "distill.epochs=1",
    "distill.resolution=32",
    "distill.shard_episodes=2",
    "distill.val_every=2",
    "distill.difficulties=[0.0,1.0]",
    "distill.kinds=[expert,random]",
    "distill.batch_size=64",
    "run.threads=1",
]


@pytest.fixture(scope="session")
def tiny_student(tmp_path_factory):
    """A student of the PRIVILEGED surrogate on 4 rollouts, one epoch (seconds): its weights
    mean little, its folder is a real one."""
    from rmtl.config.load import load_config
    from rmtl.distill.command import distill

    out = tmp_path_factory.mktemp("students") / "lift"
    cfg = load_config("surrogate", TINY)
    meta = distill(cfg, out, progress_bar=False)
    return out, meta
