"""Tests for lerobot_chronos.denoising: the diffusion and flow-matching heads' losses against their closed forms,
and their samplers, given the exact denoiser of a single target chunk, landing on that chunk."""

import sys

import pytest
import torch

from lerobot_chronos.denoising import ChunkDenoiser, DiffusionHead, FlowMatchingHead

B, H, A, COND = 3, 4, 2, 5


def _denoiser():
    torch.manual_seed(0)
    return ChunkDenoiser(action_dim=A, horizon=H, cond_dim=COND, hidden_dim=16, n_blocks=2)


def _target_and_cond():
    g = torch.Generator().manual_seed(1)
    return torch.randn(B, H, A, generator=g), torch.randn(B, COND, generator=g)


class Oracle(torch.nn.Module):
    """The exact minimiser of a head's loss when the data is one chunk q* per condition."""

    def __init__(self, target, output):
        super().__init__()
        self.target, self.output = target, output

    def forward(self, sample, tau, cond):
        return self.output(sample, tau, self.target)


def test_diffusion_loss_is_the_clean_chunk_error_of_ddpm_forward_process():
    head = DiffusionHead(_denoiser(), train_timesteps=100)
    target, cond = _target_and_cond()
    torch.manual_seed(2)
    noise, u = torch.randn_like(target), torch.rand(B)
    loss = head.loss(target, cond, noise, u)
    k = (u * 100).floor().long()  # uniform over the 100 training timesteps
    abar = head.scheduler.alphas_cumprod[k].view(B, 1, 1)
    noisy = abar.sqrt() * target + (1 - abar).sqrt() * noise
    expected = (head.denoiser(noisy, k / 100, cond) - target).square().mean(dim=(1, 2))  # (B,) one loss per chunk
    torch.testing.assert_close(loss, expected)


def test_flow_matching_loss_is_the_velocity_error_of_the_straight_path():
    head = FlowMatchingHead(_denoiser())
    target, cond = _target_and_cond()
    torch.manual_seed(2)
    noise, sigma = torch.randn_like(target), torch.rand(B)
    loss = head.loss(target, cond, noise, sigma)
    noisy = sigma.view(B, 1, 1) * noise + (1 - sigma.view(B, 1, 1)) * target
    expected = (head.denoiser(noisy, sigma, cond) - (noise - target)).square().mean(dim=(1, 2))  # (B,) one loss per chunk
    torch.testing.assert_close(loss, expected)


@pytest.mark.parametrize("n_steps", [1, 3, 10])
def test_ddim_with_the_exact_clean_chunk_prediction_follows_the_ddim_path_to_the_target(n_steps):
    """x*(x, k) = q*: each DDIM step (eta = 0) maps x_k to sqrt(abar_prev) q* + sqrt(1 - abar_prev) eps_k with
    eps_k = (x_k - sqrt(abar_k) q*) / sqrt(1 - abar_k), and the last one (abar_prev = 1) lands on q*."""
    target, cond = _target_and_cond()
    head = DiffusionHead(_denoiser(), train_timesteps=100)
    abar = head.scheduler.alphas_cumprod
    head.denoiser = Oracle(target, lambda sample, tau, q: q)
    start = torch.randn(B, H, A, generator=torch.Generator().manual_seed(3))
    out = head.sample(start, cond, n_steps)
    torch.testing.assert_close(out, target, atol=1e-5, rtol=0)
    assert len(head.scheduler.timesteps) == n_steps

    steps = head.scheduler.timesteps.tolist()
    k, prev = steps[0], steps[1] if n_steps > 1 else -1
    eps = (start - abar[k].sqrt() * target) / (1 - abar[k]).sqrt()
    a_prev = abar[prev] if prev >= 0 else torch.tensor(1.0)
    expected = a_prev.sqrt() * target + (1 - a_prev).sqrt() * eps
    torch.testing.assert_close(head.scheduler.step(target, k, start).prev_sample, expected, atol=1e-5, rtol=0)


@pytest.mark.parametrize("n_steps", [1, 3, 10])
def test_flow_matching_euler_with_the_exact_velocity_lands_on_the_target(n_steps):
    """v*(x, sigma) = (x - q*) / sigma, the velocity the loss's target noise - q* has on the path through q*."""
    target, cond = _target_and_cond()
    head = FlowMatchingHead(_denoiser())
    head.denoiser = Oracle(target, lambda sample, sigma, q: (sample - q) / sigma.view(-1, 1, 1))
    out = head.sample(torch.randn(B, H, A, generator=torch.Generator().manual_seed(3)), cond, n_steps)
    torch.testing.assert_close(out, target, atol=1e-5, rtol=0)


def test_samplers_are_deterministic_given_the_initial_noise():
    target, cond = _target_and_cond()
    noise = torch.randn(B, H, A, generator=torch.Generator().manual_seed(4))
    for head in (DiffusionHead(_denoiser(), train_timesteps=100), FlowMatchingHead(_denoiser())):
        torch.manual_seed(0)
        a = head.sample(noise, cond, 4)
        torch.manual_seed(123)
        torch.testing.assert_close(head.sample(noise, cond, 4), a, atol=0, rtol=0)
        assert not torch.equal(head.sample(noise + 1.0, cond, 4), a)


def test_denoiser_shapes_and_bad_inputs():
    denoiser = _denoiser()
    target, cond = _target_and_cond()
    assert denoiser(target, torch.rand(B), cond).shape == (B, H, A)
    with pytest.raises(ValueError, match="sample must have shape"):
        denoiser(target[:, :3], torch.rand(B), cond)
    with pytest.raises(ValueError, match="tau must have shape"):
        denoiser(target, torch.rand(B, 1), cond)
    with pytest.raises(ValueError, match="cond must have shape"):
        denoiser(target, torch.rand(B), cond[:, :4])
    with pytest.raises(ValueError, match="hidden_dim must be even"):
        ChunkDenoiser(action_dim=A, horizon=H, cond_dim=COND, hidden_dim=15, n_blocks=1)


def test_missing_diffusers_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "diffusers", None)  # import diffusers now raises ImportError
    with pytest.raises(ImportError, match=r"lerobot_policy_chronos\[ablations\]"):
        FlowMatchingHead(_denoiser())
