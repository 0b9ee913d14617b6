"""Diffusion and flow-matching action heads: the ablations "Chronos w/ diffusion" and "Chronos w/ flow" of the
paper's ALOHA insertion table, in which a first-order generative head on the action chunk replaces both the
IMLE prior and the bridge (``docs/method.md``, "Ablations"). Tokenizer, SSM and c_t are Chronos's.

The noise schedules and update rules are diffusers' (``DDIMScheduler``, ``FlowMatchEulerDiscreteScheduler``), used
the way LeRobot's Diffusion Policy uses them; diffusers is the extra ``ablations``.

Glossary (code name -> meaning):
    sample              the noisy chunk x_tau, shape (B, H, A)
    tau                 diffusion time in [0, 1], shape (B,): k / K_train for DDIM's integer timestep k, the
                          noise level sigma for flow matching; tau = 1 is pure noise
    cond                c_t = Gamma_omega(y_t, x_t), shape (B, cond_dim)                   (eq. condition_mlp)
    noise               the initial sample x_1 ~ N(0, I), shape (B, H, A); at deployment the AR(2) latent z_t
                          (eq. latent_ar2), as for the IMLE generator
    target              the expert chunk q*_t, shape (B, H, A)                              (eq. expert_chunk)
    n_steps             sampling steps at inference (ChronosConfig.denoising_steps)
    H, A                chunk horizon H and action dimension d_a
"""

import torch
from torch import Tensor, nn

from lerobot_chronos.bridge import sinusoidal_embedding
from lerobot_chronos.imle import FiLMResidualBlock, check_sizes


def _diffusers():
    try:
        import diffusers
    except ImportError as error:
        raise ImportError(
            "The diffusion and flow-matching action heads (--policy.action_generator=diffusion or flow_matching) "
            "use diffusers' noise schedulers: pip install 'lerobot_policy_chronos[ablations]'."
        ) from error
    return diffusers


class ChunkDenoiser(nn.Module):
    """x_theta(x_tau, tau, c) or v_theta(x_tau, tau, c): the noisy chunk as one point of R^D (eq. q_dim), lifted to
    hidden_dim, n_blocks FiLM residual MLP blocks conditioned on proj(c) + time_mlp(emb(tau)), projected back.

    The same block as the IMLE generator G (eq. imle_generator) at the same width and depth, with diffusion time
    as a second condition, so that the ablation changes the head's objective and sampler, not its capacity.
    """

    def __init__(self, action_dim: int, horizon: int, cond_dim: int, hidden_dim: int, n_blocks: int):
        super().__init__()
        check_sizes(action_dim=action_dim, horizon=horizon, cond_dim=cond_dim, hidden_dim=hidden_dim, n_blocks=n_blocks)
        if hidden_dim % 2:
            raise ValueError(f"hidden_dim must be even (a sinusoidal time embedding), got {hidden_dim!r}.")
        self.action_dim = action_dim
        self.horizon = horizon
        self.cond_dim = cond_dim
        self.hidden_dim = hidden_dim

        self.lift = nn.Linear(horizon * action_dim, hidden_dim)
        self.time_mlp = nn.Sequential(nn.Linear(hidden_dim, hidden_dim), nn.Mish(), nn.Linear(hidden_dim, hidden_dim))
        self.cond_proj = nn.Linear(cond_dim, hidden_dim)
        self.blocks = nn.ModuleList([FiLMResidualBlock(hidden_dim, hidden_dim) for _ in range(n_blocks)])
        self.head = nn.Sequential(nn.LayerNorm(hidden_dim), nn.Linear(hidden_dim, horizon * action_dim))

    def forward(self, sample: Tensor, tau: Tensor, cond: Tensor) -> Tensor:
        """sample (B, H, A), tau (B,) in [0, 1], cond (B, cond_dim) -> (B, H, A)."""
        batch = sample.shape[0]
        if sample.shape != (batch, self.horizon, self.action_dim):
            raise ValueError(f"sample must have shape (B, {self.horizon}, {self.action_dim}), got {tuple(sample.shape)}.")
        if tau.shape != (batch,):
            raise ValueError(f"tau must have shape ({batch},), got {tuple(tau.shape)}.")
        if cond.shape != (batch, self.cond_dim):
            raise ValueError(f"cond must have shape ({batch}, {self.cond_dim}), got {tuple(cond.shape)}.")
        film = self.cond_proj(cond) + self.time_mlp(sinusoidal_embedding(tau.to(sample.dtype), self.hidden_dim))
        h = self.lift(sample.flatten(1))  # (B, hidden)
        for block in self.blocks:
            h = block(h, film)  # (B, hidden)
        return self.head(h).unflatten(1, (self.horizon, self.action_dim))  # (B, H, A)


class DiffusionHead(nn.Module):
    """Denoising diffusion on the chunk, as LeRobot's Diffusion Policy with ``noise_scheduler_type="DDIM"`` and
    ``prediction_type="sample"``: trained to predict the clean chunk q* from DDPM's forward process with the
    squared-cosine betas over ``train_timesteps`` steps, sampled with DDIM (eta = 0: deterministic given the
    initial noise) in ``n_steps`` steps on diffusers' default ("leading") timestep spacing, as LeRobot's: 90, 80,
    ..., 0 for 10 of 100 steps.

    Deviations from LeRobot's defaults. The clean chunk is the prediction, not the noise (LeRobot's default
    ``"epsilon"``): the clean chunk recovered from a predicted noise, (x_k - sqrt(1 - abar_k) eps) / sqrt(abar_k),
    carries the noise error times 1 / sqrt(abar_k) (7 at k = 90 of 100, 32 at k = 98), and the epsilon head
    failed every insertion episode (``docs/results.md``, "The paper's action-head ablations"). No clipping of the
    predicted chunk (``clip_sample=False``), because Chronos normalises actions by mean and standard deviation,
    not into [-1, 1].
    """

    def __init__(self, denoiser: ChunkDenoiser, train_timesteps: int):
        super().__init__()
        self.denoiser = denoiser
        self.scheduler = _diffusers().DDIMScheduler(
            num_train_timesteps=train_timesteps,
            beta_schedule="squaredcos_cap_v2",
            clip_sample=False,
            prediction_type="sample",
        )

    @property
    def train_timesteps(self) -> int:
        return self.scheduler.config.num_train_timesteps

    def loss(self, target: Tensor, cond: Tensor, noise: Tensor, u: Tensor) -> Tensor:
        """|| x_theta(sqrt(abar_k) q* + sqrt(1 - abar_k) eps, k, c) - q* ||^2 per chunk (n,), averaged over its entries.
        target (n, H, A), cond (n, cond_dim); the draws: noise eps (n, H, A) ~ N(0, I) and u (n,) ~ U(0, 1), which
        picks the timestep k = floor(u K) (training_noise.py keys both on the step and the sample)."""
        k = (u * self.train_timesteps).long().clamp(max=self.train_timesteps - 1)  # (n,) uniform over 0..K-1
        noisy = self.scheduler.add_noise(target, noise, k)  # (n, H, A)
        return (self.denoiser(noisy, k / self.train_timesteps, cond) - target).square().mean(dim=(1, 2))  # (n,)

    def sample(self, noise: Tensor, cond: Tensor, n_steps: int) -> Tensor:
        """The chunk denoised from ``noise`` (B, H, A) in ``n_steps`` DDIM steps, like LeRobot's
        ``DiffusionModel.conditional_sample``."""
        self.scheduler.set_timesteps(n_steps, device=noise.device)
        sample = noise
        for k in self.scheduler.timesteps:
            tau = (k / self.train_timesteps).expand(sample.shape[0])  # (B,)
            clean = self.denoiser(sample, tau, cond)  # (B, H, A), the predicted q*
            sample = self.scheduler.step(clean, k, sample).prev_sample
        return sample


class FlowMatchingHead(nn.Module):
    """Conditional flow matching on the chunk along the straight path x_sigma = sigma noise + (1 - sigma) q*, the
    convention of diffusers' ``FlowMatchEulerDiscreteScheduler``: trained with sigma ~ U(0, 1) to predict the
    path's velocity dx/dsigma = noise - q* (a first-order field), sampled by the scheduler's Euler steps from
    sigma = 1 to 0 (deterministic given the initial noise).
    """

    def __init__(self, denoiser: ChunkDenoiser):
        super().__init__()
        self.denoiser = denoiser
        self.scheduler = _diffusers().FlowMatchEulerDiscreteScheduler()

    def loss(self, target: Tensor, cond: Tensor, noise: Tensor, sigma: Tensor) -> Tensor:
        """|| v_theta(x_sigma, sigma, c) - (noise - q*) ||^2 per chunk (n,), averaged over its entries.
        target (n, H, A), cond (n, cond_dim); the draws: noise (n, H, A) ~ N(0, I), sigma (n,) ~ U(0, 1)."""
        s = sigma[:, None, None]  # (n, 1, 1)
        noisy = s * noise + (1.0 - s) * target  # (n, H, A), the scheduler's scale_noise
        return (self.denoiser(noisy, sigma, cond) - (noise - target)).square().mean(dim=(1, 2))  # (n,)

    def sample(self, noise: Tensor, cond: Tensor, n_steps: int) -> Tensor:
        """The chunk transported from ``noise`` (B, H, A) at sigma = 1 to sigma = 0 in ``n_steps`` Euler steps."""
        self.scheduler.set_timesteps(n_steps, device=noise.device)
        scale = self.scheduler.config.num_train_timesteps  # the scheduler's timesteps are sigma * scale
        sample = noise
        for t in self.scheduler.timesteps:
            sigma = (t / scale).to(sample.dtype).expand(sample.shape[0])  # (B,)
            velocity = self.denoiser(sample, sigma, cond)  # (B, H, A)
            sample = self.scheduler.step(velocity, t, sample).prev_sample
        return sample
