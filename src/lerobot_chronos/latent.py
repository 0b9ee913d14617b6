"""Temporally correlated IMLE latent for closed-loop inference (eq. latent_ar2).

Glossary (code name -> paper symbol):
    z, z_dot        latent z_t and latent velocity z_dot_t, same shape (B, ...)
    alpha           alpha, persistence of the latent velocity, in [0, 1)
    theta           theta, rotation angle per control step (latent evolution speed)
    noise           epsilon_t ~ N(0, I), shape of z_dot
"""

import math
from typing import NamedTuple

import torch
from torch import Tensor

_NORM_EPS = 1e-6  # floor on the per-sample std, so a constant latent maps to 0 instead of NaN


class LatentState(NamedTuple):
    """(z_t, z_dot_t), both (B, ...); owned by the policy and rebuilt on reset()."""

    z: Tensor
    z_dot: Tensor


def init_latent(shape, generator: torch.Generator | None = None, device=None, dtype=None) -> LatentState:
    """Episode start: z_0, z_dot_0 ~ N(0, I) of the given shape (alg. inference); z is drawn first."""
    z = torch.randn(shape, generator=generator, device=device, dtype=dtype)
    z_dot = torch.randn(shape, generator=generator, device=device, dtype=dtype)
    return LatentState(z, z_dot)


def normalize_per_sample(z: Tensor) -> Tensor:
    """Norm(.) of eq. latent_ar2: zero mean and unit (population) std over all non-batch dims.

    z (B, ...) with at least one non-batch dim -> same shape. The std is floored at 1e-6.
    """
    if z.dim() < 2:
        raise ValueError(f"z must have a batch dim and at least one more, got shape {tuple(z.shape)}.")
    dims = tuple(range(1, z.dim()))
    mean = z.mean(dim=dims, keepdim=True)  # (B, 1, ..., 1)
    std = z.std(dim=dims, keepdim=True, correction=0).clamp_min(_NORM_EPS)  # (B, 1, ..., 1)
    return (z - mean) / std


def latent_ar2_step(
    state: LatentState,
    alpha: float,
    theta: float,
    noise: Tensor | None = None,
    generator: torch.Generator | None = None,
) -> LatentState:
    """One control step of the correlated latent (eq. latent_ar2):

        z_dot_t = alpha z_dot_{t-1} + sqrt(1 - alpha^2) eps_t
        z_bar_t = cos(theta) z_{t-1} + sin(theta) z_dot_t
        z_t     = Norm(z_bar_t)

    z_dot stays N(0, I) in distribution; z is standardised per sample. `noise` replaces eps_t,
    otherwise it is drawn with `generator`. Raises ValueError if alpha is not in [0, 1).
    """
    if not 0.0 <= alpha < 1.0:  # also rejects NaN
        raise ValueError(f"alpha must be in [0, 1), got {alpha!r}.")
    if not math.isfinite(theta):
        raise ValueError(f"theta must be finite, got {theta!r}.")
    z, z_dot = state
    if noise is None:
        noise = torch.randn(z_dot.shape, generator=generator, device=z_dot.device, dtype=z_dot.dtype)
    elif noise.shape != z_dot.shape:
        raise ValueError(f"noise must have shape {tuple(z_dot.shape)}, got {tuple(noise.shape)}.")
    z_dot = alpha * z_dot + math.sqrt(1.0 - alpha**2) * noise
    z_bar = math.cos(theta) * z + math.sin(theta) * z_dot
    return LatentState(normalize_per_sample(z_bar), z_dot)
