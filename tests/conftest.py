"""Shared fixtures: small LeRobotDatasets written with LeRobot's own writer, and tiny Chronos configs."""

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.datasets import LeRobotDataset

FPS = 50
STATE_DIM, ENV_DIM, ACTION_DIM = 3, 2, 3
IMAGE_SHAPE = (3, 32, 32)


def write_reach_dataset(root: Path, lengths: list[int], with_image: bool = False, seed: int = 0) -> LeRobotDataset:
    """A reaching task: the arm (state) moves toward a goal shown in the environment state only at t = 0;
    the action is the next commanded position. Different episode lengths are allowed."""
    rng = np.random.default_rng(seed)
    features = {
        "observation.state": {"dtype": "float32", "shape": (STATE_DIM,), "names": None},
        "observation.environment_state": {"dtype": "float32", "shape": (ENV_DIM,), "names": None},
        "action": {"dtype": "float32", "shape": (ACTION_DIM,), "names": None},
    }
    if with_image:
        features["observation.images.top"] = {
            "dtype": "image",
            "shape": (IMAGE_SHAPE[1], IMAGE_SHAPE[2], IMAGE_SHAPE[0]),
            "names": ["height", "width", "channels"],
        }
    dataset = LeRobotDataset.create(repo_id="local/reach", fps=FPS, features=features, root=root, use_videos=False)
    for length in lengths:
        goal = rng.uniform(-1, 1, size=ENV_DIM).astype(np.float32)
        position = np.zeros(STATE_DIM, dtype=np.float32)
        for t in range(length):
            target = np.append(goal, 0.5).astype(np.float32)
            action = (position + 0.2 * (target - position)).astype(np.float32)
            frame = {
                "observation.state": position.copy(),
                "observation.environment_state": goal if t == 0 else np.zeros(ENV_DIM, dtype=np.float32),
                "action": action,
                "task": "reach the goal seen at the start",
            }
            if with_image:
                frame["observation.images.top"] = rng.integers(0, 255, size=(32, 32, 3), dtype=np.uint8)
            dataset.add_frame(frame)
            position = action
        dataset.save_episode()
    dataset.finalize()
    return dataset


@pytest.fixture(scope="session")
def reach_dataset_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("data") / "reach"
    write_reach_dataset(root, lengths=[12, 16, 20, 9, 14, 18])
    return root


@pytest.fixture(scope="session")
def reach_image_dataset_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("data") / "reach_image"
    write_reach_dataset(root, lengths=[6, 8], with_image=True)
    return root


TINY = dict(
    max_episode_length=24,
    chunk_size=4,
    token_dim=32,
    proprio_dim=16,
    ssm_layers=2,
    ssm_state_dim=8,
    ssm_head_dim=16,
    ssm_scan_chunk_size=8,
    condition_dim=32,
    imle_samples=3,
    generator_dim=16,
    generator_blocks=1,
    bridge_hidden_dim=16,
    pointnet_dims=(8, 16),
    pretrained_backbone_weights=None,
    backbone_image_size=(32, 32),
    device="cpu",
)


def tiny_cli_flags() -> list[str]:
    """The TINY config as lerobot-train flags."""
    flags = []
    for key, value in TINY.items():
        if isinstance(value, tuple):
            value = "[" + ",".join(map(str, value)) + "]"
        flags.append(f"--policy.{key}={'null' if value is None else value}")
    return flags


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
