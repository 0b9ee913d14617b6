"""The random draws of a training step, keyed on (seed, step, sample) instead of drawn from the global RNG.

Each step at which the action head's losses are taken (every valid step, or the subset of
``ChronosConfig.head_loss_steps``, which is drawn first) draws the K IMLE latents z^(k) (eq. imle_samples), the
bridge time s ~ U(0, 1) and the bridge noise eps (eq. noisy_bridge); the diffusion and flow-matching heads of the
ablations take that noise and that s as their noise and time (denoising.py). They come from a generator seeded by (seed, step, sample), where
``seed`` and ``step`` are buffers of the policy, saved with its weights, and ``sample`` is the dataset frame
``index`` the episode window was sampled at. Two reasons:

- Exact resume. LeRobot's checkpoint restores the global torch RNG, but a torch DataLoader draws from that RNG
  whenever an iterator starts, which in a resumed run happens after the restore: every later draw from the
  global RNG would differ from the uninterrupted run's. The saved (seed, step) makes the resumed run draw what
  the uninterrupted run drew.
- Several processes. A sample's draws do not depend on its place in the batch or on which process holds it, so
  P processes of B episodes draw what one process of P*B episodes draws, and no two processes share draws (as
  they would with the global RNG, which LeRobot seeds alike on every process).
"""

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor, nn


class TrainingDraws(NamedTuple):
    """One training step's draws for the m steps whose head losses it takes, episode by episode, float32.

    ``steps`` indexes the n valid steps in the order of ``x[valid]``; ``weights`` are each step's share of the
    loss, L_b / (m_b n) for a step of episode b with L_b valid steps of which m_b are taken, so that the weighted
    sum of the per-step losses is an unbiased estimate of their mean over all n valid steps (eq. trajectory_loss_sum),
    and equals it when every step is taken (weights 1 / n).
    """

    latents: Tensor  # (m, K, H, A) z^(k) ~ N(0, I)  eq. imle_samples
    times: Tensor  # (m,) s ~ U(0, 1)  eq. noisy_bridge
    bridge_noise: Tensor  # (m, H, A) eps ~ N(0, I)  eq. noisy_bridge
    steps: Tensor  # (m,) int64, indices into the n valid steps, increasing
    weights: Tensor  # (m,) sum to 1


def draw_key(seed: int, step: int, sample: int) -> int:
    """The generator seed of one sample's draws: numpy's SeedSequence hash of (seed, step, sample), 32 bits
    (torch's CPU generator uses only the low 32 bits of its seed). Distinct keys give unrelated streams."""
    return int(np.random.SeedSequence([seed, step, sample]).generate_state(1)[0])


class TrainingNoise(nn.Module):
    """Seed and step counter of the training draws (buffers ``seed`` and ``step``, saved in checkpoints).

    The seed is drawn from the global torch RNG at construction, so lerobot-train's ``--seed`` sets it; ``step``
    counts the training steps taken (``advance``).
    """

    def __init__(self):
        super().__init__()
        self.register_buffer("seed", torch.randint(0, 2**31, ()))  # int64
        self.register_buffer("step", torch.zeros((), dtype=torch.int64))

    def draw(
        self, samples: Tensor, lengths: Tensor, k: int, horizon: int, action_dim: int, head_loss_steps: int | None = None
    ) -> TrainingDraws:
        """samples (B,): each episode's dataset frame index; lengths (B,): its valid steps L_b -> the draws of the
        steps whose head losses are taken: all L_b steps of each episode (``head_loss_steps`` None, or at least L_b),
        or m = ``head_loss_steps`` of them drawn uniformly without replacement. Each sample's generator draws its
        subset (only when it takes one), then its latents, then its times, then its bridge noise."""
        seed, step, device = int(self.seed), int(self.step), self.step.device
        total = int(lengths.sum())
        latents, times, noise, steps, weights = [], [], [], [], []
        offset = 0
        for sample, length in zip(samples.tolist(), lengths.tolist()):
            rng = torch.Generator(device=device).manual_seed(draw_key(seed, step, sample))
            if head_loss_steps is None or head_loss_steps >= length:
                taken = torch.arange(length, device=device)
            else:
                taken = torch.randperm(length, generator=rng, device=device)[:head_loss_steps].sort().values
            m = len(taken)
            latents.append(torch.randn((m, k, horizon, action_dim), generator=rng, device=device))
            times.append(torch.rand((m,), generator=rng, device=device))
            noise.append(torch.randn((m, horizon, action_dim), generator=rng, device=device))
            steps.append(offset + taken)
            weights.append(torch.full((m,), length / (m * total), device=device))
            offset += length
        return TrainingDraws(*(torch.cat(d) for d in (latents, times, noise, steps, weights)))

    def advance(self) -> None:
        self.step += 1
