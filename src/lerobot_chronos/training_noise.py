"""The random draws of a training step, keyed on (seed, step, sample) instead of drawn from the global RNG.

Each valid step of each episode draws the K IMLE latents z^(k) (eq. imle_samples), the bridge time s ~ U(0, 1)
and the bridge noise eps (eq. noisy_bridge); the diffusion and flow-matching heads of the ablations take that noise
and that s as their noise and time (denoising.py). They come from a generator seeded by (seed, step, sample), where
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
    """One training step's draws for its n valid steps, episode by episode (the order of ``x[valid]``), float32."""

    latents: Tensor  # (n, K, H, A) z^(k) ~ N(0, I)  eq. imle_samples
    times: Tensor  # (n,) s ~ U(0, 1)  eq. noisy_bridge
    bridge_noise: Tensor  # (n, H, A) eps ~ N(0, I)  eq. noisy_bridge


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

    def draw(self, samples: Tensor, lengths: Tensor, k: int, horizon: int, action_dim: int) -> TrainingDraws:
        """samples (B,): each episode's dataset frame index; lengths (B,): its valid steps L_b -> the draws of
        sum(L_b) steps. Each sample's generator draws its latents, then its times, then its bridge noise."""
        seed, step, device = int(self.seed), int(self.step), self.step.device
        latents, times, noise = [], [], []
        for sample, length in zip(samples.tolist(), lengths.tolist()):
            rng = torch.Generator(device=device).manual_seed(draw_key(seed, step, sample))
            latents.append(torch.randn((length, k, horizon, action_dim), generator=rng, device=device))
            times.append(torch.rand((length,), generator=rng, device=device))
            noise.append(torch.randn((length, horizon, action_dim), generator=rng, device=device))
        return TrainingDraws(torch.cat(latents), torch.cat(times), torch.cat(noise))

    def advance(self) -> None:
        self.step += 1
