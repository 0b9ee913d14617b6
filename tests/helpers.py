"""Building a Chronos policy and whole-episode batches from a dataset the way lerobot-train does."""

from pathlib import Path

import torch
from lerobot.configs.types import FeatureType
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.utils.feature_utils import dataset_to_policy_features
from lerobot.datasets import LeRobotDatasetMetadata

from lerobot_chronos.configuration_chronos import ChronosConfig
from tests.conftest import TINY


def config_for(root: Path, **overrides) -> ChronosConfig:
    meta = LeRobotDatasetMetadata("local/reach", root=root)
    features = dataset_to_policy_features(meta.features)
    cfg = ChronosConfig(**{**TINY, **overrides})
    cfg.output_features = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
    cfg.input_features = {k: f for k, f in features.items() if k not in cfg.output_features}
    return cfg


def episode_dataset(root: Path, cfg: ChronosConfig) -> LeRobotDataset:
    meta = LeRobotDatasetMetadata("local/reach", root=root)
    return LeRobotDataset("local/reach", root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))


def first_frames_batch(dataset: LeRobotDataset, episodes: list[int]) -> dict:
    """A collated batch sampled at the first frame of each listed episode."""
    starts = dataset.meta.episodes["dataset_from_index"]
    items = [dataset[int(starts[e])] for e in episodes]
    return torch.utils.data.default_collate(items)
