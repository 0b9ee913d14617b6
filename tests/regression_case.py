"""The fixed inputs of the stored regression artifact (see tests/artifacts/make_regression_artifact.py)."""

import torch
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.modeling_chronos import ChronosPolicy
from tests.conftest import TINY

T, LENGTHS = 8, (8, 5)


def make_case() -> tuple[ChronosPolicy, dict, dict, torch.Tensor]:
    torch.manual_seed(0)
    cfg = ChronosConfig(
        **{**TINY, "max_episode_length": T},
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (3,)),
            "observation.environment_state": PolicyFeature(FeatureType.ENV, (2,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (3,))},
    )
    policy = ChronosPolicy(cfg)
    g = torch.Generator().manual_seed(0)
    is_pad = torch.ones(len(LENGTHS), 2 * T, dtype=torch.bool)
    for row, length in enumerate(LENGTHS):
        is_pad[row, T : T + length] = False  # the sampled frame is each episode's first
    batch = {
        "observation.state": torch.randn(len(LENGTHS), 2 * T, 3, generator=g),
        "observation.environment_state": torch.randn(len(LENGTHS), 2 * T, 2, generator=g),
        "action": torch.randn(len(LENGTHS), 2 * T, 3, generator=g),
        "action_is_pad": is_pad,
        "index": torch.tensor([0, LENGTHS[0]]),  # the dataset frames sampled: each episode's first
    }
    observation = {"observation.state": torch.randn(2, 3, generator=g), "observation.environment_state": torch.randn(2, 2, generator=g)}
    noise = torch.randn(2, cfg.chunk_size, 3, generator=g)
    return policy, batch, observation, noise
