"""Building a Chronos policy and whole-episode batches from a dataset the way lerobot-train does, and running
lerobot-train itself."""

import os
import subprocess
import sys
from pathlib import Path

import torch
from lerobot.configs.types import FeatureType
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.utils.feature_utils import dataset_to_policy_features
from lerobot.datasets import LeRobotDatasetMetadata

from lerobot_chronos.configuration_chronos import ChronosConfig
from tests.conftest import TINY, tiny_cli_flags

LEROBOT_TRAIN = Path(sys.executable).parent / "lerobot-train"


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


def lerobot_train_flags(dataset_root: Path, output_dir: Path) -> list[str]:
    """lerobot-train's flags for the TINY Chronos config on a reach dataset: offline, no wandb, no workers."""
    return [
        "--policy.type=chronos",
        "--dataset.repo_id=local/reach",
        f"--dataset.root={dataset_root}",
        "--policy.push_to_hub=false",
        *tiny_cli_flags(),
        "--num_workers=0",
        f"--output_dir={output_dir}",
        "--wandb.enable=false",
    ]


def run_command(cmd: list[str], timeout: int = 300) -> str:
    """Run a LeRobot command offline; fail with its log's tail unless it exits 0; return stdout + stderr."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    result = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env, timeout=timeout)
    assert result.returncode == 0, result.stderr[-4000:]
    return result.stdout + result.stderr


def assert_deployment_equals_parallel_pass(policy, obs: dict, keys: list[str], y: torch.Tensor, steps: int) -> None:
    """Step the policy's deployment path (``_observe``, one token per control step, from ``reset()``) over the first
    ``steps`` frames of ``obs`` and compare x_t and y_t with the training pass's tokens and the given y (B, T, d)."""
    with torch.no_grad():
        x = policy.model.tokenizer(obs)
    policy.reset()
    for t in range(steps):
        x_t, y_t = policy._observe({k: obs[k][:, t] for k in keys})
        torch.testing.assert_close(x_t, x[:, t], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(y_t, y[:, t], rtol=1e-4, atol=1e-4)
