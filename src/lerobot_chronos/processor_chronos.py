"""Pre/post-processing of Chronos: LeRobot's default pipeline (rename, batch, device, normalise; unnormalise,
to cpu), with point clouds left in metric units (per-element statistics of an unordered point set mean
nothing, and the PointNet encoder is permutation-invariant) and camera images left in [0, 1] (the frozen
backbone normalises them itself, identically in the feature cache and at deployment)."""

from typing import Any

import torch
from lerobot.configs.types import FeatureType
from lerobot.processor import (
    NormalizerProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)

from lerobot_chronos.configuration_chronos import OBS_POINT_CLOUD, ChronosConfig


def make_chronos_pre_post_processors(
    config: ChronosConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    steps = make_default_policy_processor_steps(config, dataset_stats)
    normalized = {
        k: f
        for k, f in {**config.input_features, **config.output_features}.items()
        if k != OBS_POINT_CLOUD and f.type is not FeatureType.VISUAL
    }
    normalize = NormalizerProcessorStep(features=normalized, norm_map=config.normalization_mapping, stats=dataset_stats)
    return make_policy_processor_pipelines(
        input_steps=[steps.rename_observations, steps.add_batch_dim, steps.to_device, normalize],
        output_steps=[steps.unnormalize, steps.to_cpu],
    )
