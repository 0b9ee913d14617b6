"""IMLE coarse multimodal action prior (paper: "Coarse multimodal action prior").

Glossary (code name -> paper symbol):
    z                   latent z_t ~ N(0, I), one per chunk entry, shape (B, H, A) or (B, K, H, A)
    cond                IMLE condition c_t = Gamma_omega(y_t, x_t), shape (B, cond_dim)   (eq. imle_condition)
    generator           G_phi(z, c)                                                      (eq. imle_generator)
    candidates          q~_t^(1..K), shape (B, K, H, A)                                    (eq. imle_samples)
    index, nearest      k* and q_0 = q~_t^(k*)                                             (eq. imle_nearest)
    distance            d(q~_t^(k*), q_t*), the per-sample IMLE loss            (eq. imle_objective_nearest)
    H, A, K             chunk horizon H, action dimension d_a, number of samples K
"""

from typing import Literal

import torch
from torch import Tensor, nn


class FiLMResidualBlock(nn.Module):
    """Pre-LN residual MLP block with FiLM conditioning: h + W2 Mish((1 + scale(c)) * W1 LN(h) + shift(c)).

    The modulation starts near the identity. h (..., width), cond (..., cond_dim) broadcastable.
    """

    def __init__(self, width: int, cond_dim: int):
        super().__init__()
        self.norm = nn.LayerNorm(width)
        self.fc1 = nn.Linear(width, width)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * width))
        self.fc2 = nn.Linear(width, width)
        self.act = nn.Mish()

    def forward(self, h: Tensor, cond: Tensor) -> Tensor:
        scale, shift = self.film(cond).chunk(2, dim=-1)  # 2 x (..., width)
        return h + self.fc2(self.act((1.0 + scale) * self.fc1(self.norm(h)) + shift))


def check_sizes(**sizes: int) -> None:
    """Refuse a block size below 1, naming it."""
    for name, value in sizes.items():
        if value < 1:
            raise ValueError(f"{name} must be >= 1, got {value!r}.")


class ChunkGenerator(nn.Module):
    """G_phi(z, c): maps a latent chunk and the IMLE condition to an action chunk (eq. imle_generator).

    The chunk is one generalised coordinate q in R^D, D = H d_a (eq. q_dim): z is flattened, lifted to
    hidden_dim, passed through n_blocks FiLM residual MLP blocks conditioned on c, and projected back.
    The latent has the chunk's shape (H, A), as in the reference code. (The reference uses a 1D conv U-Net
    over the horizon; an MLP on R^D is several times cheaper per sample on a CPU, where Chronos evaluates
    G K times at every step of every episode.)
    """

    def __init__(self, action_dim: int, horizon: int, cond_dim: int, hidden_dim: int, n_blocks: int):
        super().__init__()
        check_sizes(action_dim=action_dim, horizon=horizon, cond_dim=cond_dim, hidden_dim=hidden_dim, n_blocks=n_blocks)
        self.action_dim = action_dim
        self.horizon = horizon
        self.cond_dim = cond_dim

        self.lift = nn.Linear(horizon * action_dim, hidden_dim)
        self.blocks = nn.ModuleList([FiLMResidualBlock(hidden_dim, cond_dim) for _ in range(n_blocks)])
        self.head = nn.Sequential(nn.LayerNorm(hidden_dim), nn.Linear(hidden_dim, horizon * action_dim))

    def forward(self, z: Tensor, c: Tensor) -> Tensor:
        """z (B, H, A) or (B, K, H, A), c (B, cond_dim) -> chunks of z's shape; c is shared over K."""
        if z.dim() not in (3, 4) or z.shape[-2:] != (self.horizon, self.action_dim):
            raise ValueError(
                f"z must have shape (B, {self.horizon}, {self.action_dim}) or (B, K, {self.horizon}, "
                f"{self.action_dim}), got {tuple(z.shape)}."
            )
        if c.shape != (z.shape[0], self.cond_dim):
            raise ValueError(f"c must have shape ({z.shape[0]}, {self.cond_dim}), got {tuple(c.shape)}.")
        if z.dim() == 4:
            c = c[:, None]  # (B, 1, cond_dim), broadcast over K
        h = self.lift(z.flatten(-2))  # (..., hidden)  z as a point of R^D
        for block in self.blocks:
            h = block(h, c)  # (..., hidden)
        return self.head(h).unflatten(-1, (self.horizon, self.action_dim))  # z's shape


def sample_candidates(
    generator: ChunkGenerator,
    cond: Tensor,
    k: int,
    generator_rng: torch.Generator | None = None,
    noise: Tensor | None = None,
) -> Tensor:
    """K candidates q~^(k) = G_phi(z^(k), c), z^(k) i.i.d. N(0, I) (eq. imle_samples).

    cond (B, cond_dim) -> (B, K, H, A). `noise` (B, K, H, A) replaces the draw; otherwise it is
    drawn with `generator_rng` (a torch.Generator on cond's device) for reproducibility.
    Raises ValueError if k < 1 or noise has the wrong shape.
    """
    if not isinstance(k, int) or k < 1:
        raise ValueError(f"k (the number of IMLE samples) must be an integer >= 1, got {k!r}.")
    shape = (cond.shape[0], k, generator.horizon, generator.action_dim)  # (B, K, H, A)
    if noise is None:
        noise = torch.randn(shape, generator=generator_rng, device=cond.device, dtype=cond.dtype)
    elif tuple(noise.shape) != shape:
        raise ValueError(f"noise must have shape {shape}, got {tuple(noise.shape)}.")
    return generator(noise, cond)


def nearest_candidate(
    candidates: Tensor, target: Tensor, metric: Literal["l1", "l2"] = "l2"
) -> tuple[Tensor, Tensor, Tensor]:
    """Nearest candidate to the expert chunk (eq. imle_nearest) and its distance (eq. imle_objective_nearest).

    candidates (B, K, H, A), target (B, H, A) -> index k* (B,), nearest q_0 (B, H, A), distance (B,).
    d is the mean over chunk entries of |.| ("l1") or (.)^2 ("l2"). The argmin carries no gradient;
    distance and nearest keep the gradient to the chosen candidate only (the others get zero).
    The caller detaches q_0 before the bridge if wanted.
    """
    if metric not in ("l1", "l2"):
        raise ValueError(f"metric must be 'l1' or 'l2', got {metric!r}.")
    if candidates.dim() != 4 or target.shape != candidates.shape[:1] + candidates.shape[2:]:
        raise ValueError(
            f"candidates must be (B, K, H, A) and target (B, H, A), "
            f"got {tuple(candidates.shape)} and {tuple(target.shape)}."
        )
    diff = candidates - target[:, None]  # (B, K, H, A)
    per_entry = diff.abs() if metric == "l1" else diff.square()  # (B, K, H, A)
    distances = per_entry.flatten(2).mean(dim=-1)  # (B, K)
    index = distances.detach().argmin(dim=1)  # (B,)
    rows = torch.arange(candidates.shape[0], device=candidates.device)  # (B,)
    return index, candidates[rows, index], distances[rows, index]
