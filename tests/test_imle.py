"""Tests for lerobot_chronos.imle: generator shapes, candidate sampling, nearest-candidate selection."""

import pytest
import torch

from lerobot_chronos.imle import ChunkGenerator, nearest_candidate, sample_candidates


def _generator(seed=0, dtype=torch.float64):
    torch.manual_seed(seed)
    return ChunkGenerator(action_dim=3, horizon=8, cond_dim=5, hidden_dim=16, n_blocks=2).to(dtype)


def _cond(b=2, seed=0, dtype=torch.float64):
    return torch.randn(b, 5, generator=torch.Generator().manual_seed(seed), dtype=dtype)


# ChunkGenerator.


def test_generator_shapes_with_and_without_k():
    gen = _generator()
    c = _cond()
    g = torch.Generator().manual_seed(1)
    assert gen(torch.randn(2, 8, 3, generator=g, dtype=torch.float64), c).shape == (2, 8, 3)
    assert gen(torch.randn(2, 4, 8, 3, generator=g, dtype=torch.float64), c).shape == (2, 4, 8, 3)


def test_generator_broadcasts_condition_over_k():
    gen = _generator()
    c = _cond()
    z = torch.randn(2, 4, 8, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    out = gen(z, c)  # (B, K, H, A)
    for k in range(4):
        torch.testing.assert_close(out[:, k], gen(z[:, k], c), atol=1e-12, rtol=0)
    # Candidate k of sample b sees c[b] only: changing c[1] leaves sample 0 untouched.
    c2 = c.clone()
    c2[1] += 1.0
    out2 = gen(z, c2)
    torch.testing.assert_close(out2[0], out[0], atol=0, rtol=0)
    assert (out2[1] - out[1]).abs().max() > 1e-3


def test_generator_output_depends_on_z_and_c():
    gen = _generator()
    c = _cond()
    g = torch.Generator().manual_seed(1)
    z1, z2 = torch.randn(2, 2, 8, 3, generator=g, dtype=torch.float64)
    assert (gen(z1, c) - gen(z2, c)).abs().max() > 1e-3
    assert (gen(z1, c) - gen(z1, _cond(seed=5))).abs().max() > 1e-3


def test_generator_rejects_bad_shapes_and_sizes():
    gen = _generator()
    with pytest.raises(ValueError, match="z must have shape"):
        gen(torch.zeros(2, 7, 3, dtype=torch.float64), _cond())
    with pytest.raises(ValueError, match="c must have shape"):
        gen(torch.zeros(2, 8, 3, dtype=torch.float64), _cond(b=3))
    with pytest.raises(ValueError, match="n_blocks must be >= 1"):
        ChunkGenerator(action_dim=3, horizon=8, cond_dim=5, hidden_dim=16, n_blocks=0)
    with pytest.raises(ValueError, match="hidden_dim must be >= 1"):
        ChunkGenerator(action_dim=3, horizon=8, cond_dim=5, hidden_dim=0, n_blocks=1)


# sample_candidates.


def test_sample_candidates_shape_and_reproducibility():
    gen = _generator()
    c = _cond()
    a = sample_candidates(gen, c, 5, generator_rng=torch.Generator().manual_seed(7))
    b = sample_candidates(gen, c, 5, generator_rng=torch.Generator().manual_seed(7))
    d = sample_candidates(gen, c, 5, generator_rng=torch.Generator().manual_seed(8))
    assert a.shape == (2, 5, 8, 3)
    torch.testing.assert_close(a, b, atol=0, rtol=0)
    assert (a - d).abs().max() > 1e-3
    # The K candidates of one condition differ from each other.
    assert (a[:, 0] - a[:, 1]).abs().max() > 1e-3


def test_sample_candidates_with_explicit_noise():
    gen = _generator()
    c = _cond()
    noise = torch.randn(2, 3, 8, 3, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    torch.testing.assert_close(sample_candidates(gen, c, 3, noise=noise), gen(noise, c), atol=0, rtol=0)
    with pytest.raises(ValueError, match="noise must have shape"):
        sample_candidates(gen, c, 4, noise=noise)


@pytest.mark.parametrize("k", [0, -1, 2.5])
def test_sample_candidates_bad_k_raises(k):
    with pytest.raises(ValueError, match="k .* must be an integer >= 1"):
        sample_candidates(_generator(), _cond(), k)


# nearest_candidate.


def _hand_built():
    # B = 2, K = 3, H = 2, A = 1; target = 0 for sample 0, 1 for sample 1.
    candidates = torch.tensor(
        [
            [[[1.0], [1.0]], [[0.0], [1.8]], [[2.0], [2.0]]],  # l1: 1, 0.9, 2   l2: 1, 1.62, 4
            [[[3.0], [1.0]], [[1.5], [0.5]], [[1.1], [1.2]]],  # l1: 1, 0.5, .15 l2: 2, 0.25, .025
        ],
        dtype=torch.float64,
        requires_grad=True,
    )
    target = torch.stack([torch.zeros(2, 1), torch.ones(2, 1)]).to(torch.float64)
    return candidates, target


def test_nearest_candidate_l2_picks_nearest_and_pins_distance():
    candidates, target = _hand_built()
    index, nearest, distance = nearest_candidate(candidates, target, "l2")
    assert index.tolist() == [0, 2]
    torch.testing.assert_close(nearest, candidates.detach()[[0, 1], [0, 2]])
    torch.testing.assert_close(distance.detach(), torch.tensor([1.0, 0.025], dtype=torch.float64))


def test_nearest_candidate_l1_can_disagree_with_l2():
    candidates, target = _hand_built()
    index, _, distance = nearest_candidate(candidates, target, "l1")
    assert index.tolist() == [1, 2]  # l1 prefers [0, 1.8] over [1, 1]; l2 does not
    torch.testing.assert_close(distance.detach(), torch.tensor([0.9, 0.15], dtype=torch.float64))


def test_nearest_candidate_gradient_reaches_only_the_chosen_candidate():
    candidates, target = _hand_built()
    _, _, distance = nearest_candidate(candidates, target, "l2")
    distance.sum().backward()
    grad = candidates.grad
    # d/dc mean((c - t)^2) = 2 (c - t) / (H A) = (c - t) for H A = 2.
    expected = torch.zeros_like(grad)
    expected[0, 0] = torch.tensor([[1.0], [1.0]], dtype=torch.float64)
    expected[1, 2] = torch.tensor([[0.1], [0.2]], dtype=torch.float64)
    torch.testing.assert_close(grad, expected, atol=1e-12, rtol=0)


def test_nearest_candidate_default_metric_is_l2_and_bad_input_raises():
    candidates, target = _hand_built()
    assert nearest_candidate(candidates, target)[0].tolist() == [0, 2]
    with pytest.raises(ValueError, match="metric must be 'l1' or 'l2'"):
        nearest_candidate(candidates, target, "linf")
    with pytest.raises(ValueError, match="candidates must be"):
        nearest_candidate(candidates, target[:, :1])
