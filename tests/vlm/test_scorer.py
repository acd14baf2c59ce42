import numpy as np
import pytest
import torch

from rmtl.vlm.scorer import ProjectionScorer, projection_reward_reference


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def scorer_2d(alpha):
    # baseline (1, 0), one target (0, 1): d = (-1, 1), ||d||^2 = 2
    return ProjectionScorer(torch.tensor([[0.0, 1.0]]), torch.tensor([1.0, 0.0]), alpha)


@pytest.mark.parametrize(
    "x, alpha, expected",
    [
        # x = target -> 1 for any alpha
        ((0.0, 1.0), 0.9, 1.0),
        # x = baseline: u = (1, -1) lies on the axis; ||uP||^2 = 2 for every alpha -> 0
        ((1.0, 0.0), 1.0, 0.0),
        ((1.0, 0.0), 0.0, 0.0),
        # x = (0.6, 0.8): u = (0.6, -0.2), u.d = -0.8
        #   alpha 1:   uP = (-0.8/2)(-1, 1) = (0.4, -0.4)        -> 1 - 0.32/2 = 0.84
        #   alpha 0.5: uP = 0.5(0.4, -0.4) + 0.5(0.6, -0.2) = (0.5, -0.3) -> 1 - 0.34/2 = 0.83
        #   alpha 0:   ||u||^2 = 0.4 -> 0.8 (= x . e_target, the cosine form)
        ((0.6, 0.8), 1.0, 0.84),
        ((0.6, 0.8), 0.5, 0.83),
        ((0.6, 0.8), 0.0, 0.80),
    ],
)
def test_hand_worked_values(x, alpha, expected):
    r = scorer_2d(alpha)(torch.tensor([x], dtype=torch.float32), torch.tensor([0]))
    assert r.item() == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize("alpha", [0.0, 0.3, 0.9, 1.0])
def test_matches_matrix_transcription_on_random_embeddings(alpha):
    rng = np.random.default_rng(0)
    D, K, N = 32, 3, 50
    targets = np.array([unit(rng.standard_normal(D)) for _ in range(K)])
    base = unit(rng.standard_normal(D))
    x = np.array([unit(rng.standard_normal(D)) for _ in range(N)])
    idx = rng.integers(0, K, size=N)
    s = ProjectionScorer(torch.tensor(targets), torch.tensor(base), alpha)
    got = s(torch.tensor(x, dtype=torch.float32), torch.tensor(idx)).numpy()
    want = np.array(
        [
            projection_reward_reference(x[i : i + 1], targets[idx[i]], base, alpha)[0]
            for i in range(N)
        ]
    )
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_alpha_limits():
    rng = np.random.default_rng(1)
    D = 16
    t, b = unit(rng.standard_normal(D)), unit(rng.standard_normal(D))
    x = np.array([unit(rng.standard_normal(D)) for _ in range(10)])
    xt = torch.tensor(x, dtype=torch.float32)
    zero = torch.zeros(10, dtype=torch.long)
    cos = ProjectionScorer(torch.tensor(t[None]), torch.tensor(b), 0.0)(xt, zero).numpy()
    np.testing.assert_allclose(cos, x @ t, atol=1e-5)  # alpha = 0: cosine similarity
    proj = ProjectionScorer(torch.tensor(t[None]), torch.tensor(b), 1.0)(xt, zero).numpy()
    h = (t - b) / np.linalg.norm(t - b)
    np.testing.assert_allclose(proj, 1 - 0.5 * ((x - t) @ h) ** 2, atol=1e-5)  # pure projection


def test_only_the_active_prompt_is_scored():
    rng = np.random.default_rng(2)
    D = 8
    targets = np.array([unit(rng.standard_normal(D)) for _ in range(3)])
    base = unit(rng.standard_normal(D))
    s = ProjectionScorer(torch.tensor(targets), torch.tensor(base), 0.9)
    x = torch.tensor(np.array([unit(rng.standard_normal(D))] * 3), dtype=torch.float32)
    r = s(x, torch.tensor([0, 1, 2])).numpy()
    for i in range(3):
        alone = ProjectionScorer(torch.tensor(targets[i : i + 1]), torch.tensor(base), 0.9)
        assert r[i] == pytest.approx(alone(x[i : i + 1], torch.tensor([0])).item(), abs=1e-6)
    assert len(set(np.round(r, 6))) == 3


def test_negative_prompt_term():
    t, b, neg = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    x = torch.tensor(unit([0.0, 0.6, 0.8])[None], dtype=torch.float32)
    plain = ProjectionScorer(torch.tensor(t[None]), torch.tensor(b), 0.9)(x, torch.tensor([0]))
    with_neg = ProjectionScorer(
        torch.tensor(t[None]), torch.tensor(b), 0.9, negative=torch.tensor(neg), negative_weight=0.5
    )(x, torch.tensor([0]))
    assert (plain - with_neg).item() == pytest.approx(0.5 * 0.8, abs=1e-6)


def test_rejects_bad_inputs():
    with pytest.raises(ValueError):
        ProjectionScorer(torch.ones(1, 3), torch.ones(3), 1.5)
    with pytest.raises(ValueError, match="identically"):
        ProjectionScorer(torch.tensor([[1.0, 0.0]]), torch.tensor([1.0, 0.0]), 0.5)
    s = scorer_2d(0.9)
    with pytest.raises(IndexError):
        s(torch.tensor([[1.0, 0.0]]), torch.tensor([1]))


def test_every_embedder_declares_its_protocol():
    from rmtl.vlm.embedder import OpenClipEmbedder
    from rmtl.vlm.protocols import Embedder, ImageEmbedder, StateEmbedder
    from rmtl.vlm.shared import RayEmbedder
    from rmtl.vlm.simulated import SimulatedEmbedder
    from rmtl.vlm.student import StudentEmbedder
    from rmtl.vlm.surrogate import SurrogateVLM

    # declared (explicit bases), not only duck-typed
    for cls in (OpenClipEmbedder, SimulatedEmbedder, StudentEmbedder, RayEmbedder):
        assert ImageEmbedder in cls.__mro__ and StateEmbedder not in cls.__mro__, cls
    assert StateEmbedder in SurrogateVLM.__mro__ and Embedder in SurrogateVLM.__mro__
    sim = SimulatedEmbedder(0.0, 4, 16, 8, seed=0)
    assert isinstance(sim, ImageEmbedder) and not isinstance(sim, StateEmbedder)
