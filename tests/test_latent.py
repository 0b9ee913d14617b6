"""Tests for lerobot_chronos.latent: the AR(2) correlated IMLE latent of eq. latent_ar2."""

import math

import pytest
import torch

from lerobot_chronos.latent import LatentState, init_latent, latent_ar2_step, normalize_per_sample


def _run(steps, alpha=0.9, theta=0.1, seed=0, shape=(8, 16, 4)):
    g = torch.Generator().manual_seed(seed)
    state = init_latent(shape, generator=g, dtype=torch.float64)
    history = [state]
    for _ in range(steps):
        state = latent_ar2_step(state, alpha, theta, generator=g)
        history.append(state)
    return history


def test_init_latent_shapes_and_reproducibility():
    a = init_latent((2, 16, 4), generator=torch.Generator().manual_seed(3))
    b = init_latent((2, 16, 4), generator=torch.Generator().manual_seed(3))
    assert isinstance(a, LatentState) and a.z.shape == a.z_dot.shape == (2, 16, 4)
    torch.testing.assert_close(a.z, b.z, atol=0, rtol=0)
    torch.testing.assert_close(a.z_dot, b.z_dot, atol=0, rtol=0)
    assert (a.z - a.z_dot).abs().max() > 0.1  # two independent draws


def test_normalize_per_sample():
    g = torch.Generator().manual_seed(0)
    scale = torch.tensor([0.1, 1.0, 7.0], dtype=torch.float64).view(3, 1, 1)
    z = torch.randn(3, 16, 4, generator=g, dtype=torch.float64) * scale + 5.0
    out = normalize_per_sample(z)
    torch.testing.assert_close(out.mean(dim=(1, 2)), torch.zeros(3, dtype=torch.float64), atol=1e-12, rtol=0)
    std = out.std(dim=(1, 2), correction=0)
    torch.testing.assert_close(std, torch.ones(3, dtype=torch.float64), atol=1e-12, rtol=0)
    # Hand example: [1, 3] has mean 2 and population std 1.
    torch.testing.assert_close(normalize_per_sample(torch.tensor([[1.0, 3.0]])), torch.tensor([[-1.0, 1.0]]))
    torch.testing.assert_close(normalize_per_sample(torch.full((1, 4), 2.5)), torch.zeros(1, 4), atol=0, rtol=0)
    with pytest.raises(ValueError, match="batch dim and at least one more"):
        normalize_per_sample(torch.ones(4))


def test_ar2_step_hand_computed_with_explicit_noise():
    z = torch.tensor([[1.0, -1.0, 2.0, 0.0]], dtype=torch.float64)
    z_dot = torch.tensor([[0.5, 0.5, -1.0, 1.0]], dtype=torch.float64)
    noise = torch.tensor([[1.0, 0.0, -1.0, 2.0]], dtype=torch.float64)
    alpha, theta = 0.6, 0.3
    out = latent_ar2_step(LatentState(z, z_dot), alpha, theta, noise=noise)
    z_dot_new = 0.6 * z_dot + 0.8 * noise  # sqrt(1 - 0.36) = 0.8
    torch.testing.assert_close(out.z_dot, torch.tensor([[1.1, 0.3, -1.4, 2.2]], dtype=torch.float64))
    torch.testing.assert_close(out.z_dot, z_dot_new)
    z_bar = math.cos(theta) * z + math.sin(theta) * z_dot_new
    torch.testing.assert_close(out.z, (z_bar - z_bar.mean()) / z_bar.std(correction=0))


def test_ar2_long_run_is_standardised_and_correlated():
    history = _run(300)
    z = history[-1].z
    torch.testing.assert_close(z.mean(dim=(1, 2)), torch.zeros(8, dtype=torch.float64), atol=1e-5, rtol=0)
    torch.testing.assert_close(z.std(dim=(1, 2), correction=0), torch.ones(8, dtype=torch.float64), atol=1e-5, rtol=0)
    # z_dot keeps unit variance: sqrt(1 - alpha^2) exactly refills what alpha removes.
    assert history[-1].z_dot.std().item() == pytest.approx(1.0, abs=0.05)
    # Consecutive latents are close to cos(theta) = 0.995 apart; unrelated ones are not.
    cos = torch.nn.functional.cosine_similarity
    consecutive = torch.stack([cos(a.z.flatten(1), b.z.flatten(1)) for a, b in zip(history[200:], history[201:])])
    assert consecutive.min().item() > 0.98
    assert consecutive.mean().item() == pytest.approx(math.cos(0.1), abs=0.01)
    far = cos(history[100].z.flatten(1), history[300].z.flatten(1))
    assert far.abs().mean().item() < 0.3


def test_ar2_reproducible_with_seeded_generator():
    a, b = _run(20, seed=4), _run(20, seed=4)
    c = _run(20, seed=5)
    torch.testing.assert_close(a[-1].z, b[-1].z, atol=0, rtol=0)
    torch.testing.assert_close(a[-1].z_dot, b[-1].z_dot, atol=0, rtol=0)
    assert (a[-1].z - c[-1].z).abs().max() > 0.1


def test_ar2_generator_and_explicit_noise_agree():
    state = init_latent((2, 5), generator=torch.Generator().manual_seed(0))
    drawn = latent_ar2_step(state, 0.9, 0.1, generator=torch.Generator().manual_seed(9))
    noise = torch.randn((2, 5), generator=torch.Generator().manual_seed(9))
    given = latent_ar2_step(state, 0.9, 0.1, noise=noise)
    torch.testing.assert_close(drawn.z, given.z, atol=0, rtol=0)
    with pytest.raises(ValueError, match="noise must have shape"):
        latent_ar2_step(state, 0.9, 0.1, noise=noise[:, :4])


@pytest.mark.parametrize("alpha", [-0.1, 1.0, 1.5, float("nan")])
def test_ar2_alpha_outside_unit_interval_raises(alpha):
    state = init_latent((2, 5), generator=torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match=r"alpha must be in \[0, 1\)"):
        latent_ar2_step(state, alpha, 0.1)
