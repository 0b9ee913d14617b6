"""Chronos through LeRobot's own entry points: plugin discovery, lerobot-train, loading a checkpoint with
LeRobot's factories, and push_to_hub (offline, capturing what would be uploaded)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets import LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE
from lerobot.utils.import_utils import register_third_party_plugins

from lerobot_chronos.modeling_chronos import ChronosPolicy
from tests.conftest import tiny_cli_flags

LEROBOT_TRAIN = Path(sys.executable).parent / "lerobot-train"


def test_plugin_is_discovered_by_lerobot():
    register_third_party_plugins()
    assert "chronos" in PreTrainedConfig.get_known_choices()


@pytest.fixture(scope="module")
def trained_checkpoint(reach_dataset_root, tmp_path_factory) -> tuple[Path, str]:
    output_dir = tmp_path_factory.mktemp("train") / "run"
    cmd = [
        str(LEROBOT_TRAIN),
        "--policy.type=chronos",
        "--dataset.repo_id=local/reach",
        f"--dataset.root={reach_dataset_root}",
        "--policy.push_to_hub=false",
        *tiny_cli_flags(),
        "--policy.optimizer_lr=3e-3",
        "--steps=60",
        "--batch_size=4",
        "--log_freq=5",
        "--save_freq=60",
        "--num_workers=0",
        f"--output_dir={output_dir}",
        "--wandb.enable=false",
    ]
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    result = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stderr[-4000:]
    return output_dir / "checkpoints" / "last" / "pretrained_model", result.stdout + result.stderr


def test_training_cost_benchmark_reads_each_logged_step_of_lerobot_train(trained_checkpoint):
    from benchmarks.training_cost import STEP_LINE

    steps = [(int(step), float(update) + float(data)) for step, update, data in STEP_LINE.findall(trained_checkpoint[1])]
    assert [s for s, _ in steps] == list(range(5, 61, 5)) and all(t > 0 for _, t in steps)


def test_lerobot_train_loss_falls_and_writes_a_checkpoint(trained_checkpoint):
    checkpoint, log = trained_checkpoint
    losses = [float(x) for x in re.findall(r"step:\d+ .*? loss:([0-9.]+)", log)]
    assert len(losses) == 12, log[-2000:]
    assert sum(losses[-3:]) / 3 < 0.8 * sum(losses[:3]) / 3, losses
    for name in ("config.json", "model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"):
        assert (checkpoint / name).is_file()


def _rollout(policy, preprocessor, postprocessor, steps: int = 5) -> torch.Tensor:
    generator = torch.Generator().manual_seed(0)
    torch.manual_seed(0)  # the initial AR(2) latent is drawn from the global generator
    policy.reset()
    actions = []
    for _ in range(steps):
        obs = {OBS_STATE: torch.rand(3, generator=generator), OBS_ENV_STATE: torch.rand(2, generator=generator)}
        noise = torch.randn(1, policy.config.chunk_size, 3, generator=generator)
        actions.append(postprocessor(policy.select_action(preprocessor(obs), noise=noise)))
    return torch.stack(actions)


def test_checkpoint_loads_through_lerobot_factories_with_the_same_actions(trained_checkpoint, reach_dataset_root):
    checkpoint, _ = trained_checkpoint
    direct = ChronosPolicy.from_pretrained(checkpoint)
    pre, post = make_pre_post_processors(direct.config, pretrained_path=str(checkpoint))
    cfg = PreTrainedConfig.from_pretrained(checkpoint)
    cfg.pretrained_path = checkpoint
    via_factory = make_policy(cfg, ds_meta=LeRobotDatasetMetadata("local/reach", root=reach_dataset_root))
    assert isinstance(via_factory, ChronosPolicy)
    a = _rollout(direct, pre, post)
    b = _rollout(via_factory, pre, post)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    # Unnormalised actions are in the dataset's range (targets lie in [-1, 1] x [-1, 1] x [0, 0.5]).
    assert a.shape == (5, 1, 3) and a.abs().max() < 5


def test_push_to_hub_uploads_what_lerobot_train_would(trained_checkpoint, monkeypatch):
    """The calls lerobot-train makes at the end of a run with push_to_hub=true, with the network replaced."""
    from huggingface_hub import HfApi, RepoCard
    from lerobot.configs.train import TrainPipelineConfig

    uploads: dict[str, dict[str, bytes]] = {}

    class RepoUrl(str):
        def __new__(cls, repo_id):
            url = super().__new__(cls, f"https://huggingface.co/{repo_id}")
            url.repo_id, url.url = repo_id, str(url)
            return url

    def fake_create_repo(self, repo_id, **kwargs):
        return RepoUrl(repo_id)

    def fake_upload_folder(self, *, folder_path, repo_id, **kwargs):
        files = uploads.setdefault(repo_id, {})
        files.update({p.name: p.read_bytes() for p in Path(folder_path).iterdir() if p.is_file()})
        return type("CommitInfo", (), {"repo_url": RepoUrl(repo_id)})()

    monkeypatch.setattr(HfApi, "create_repo", fake_create_repo)
    monkeypatch.setattr(HfApi, "upload_folder", fake_upload_folder)
    monkeypatch.setattr(RepoCard, "validate", lambda self, repo_type=None: None)  # a POST to the hub's YAML check
    checkpoint, _ = trained_checkpoint
    policy = ChronosPolicy.from_pretrained(checkpoint)
    policy.config.repo_id = "someone/chronos-reach"
    cfg = TrainPipelineConfig.from_pretrained(checkpoint)
    cfg.policy = policy.config
    policy.push_model_to_hub(cfg)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    pre.push_to_hub(policy.config.repo_id)
    post.push_to_hub(policy.config.repo_id)

    files = uploads["someone/chronos-reach"]
    assert {"config.json", "model.safetensors", "train_config.json", "README.md"} <= set(files)
    assert {"policy_preprocessor.json", "policy_postprocessor.json"} <= set(files)
    assert b"chronos" in files["README.md"]
    assert b'"type": "chronos"' in files["config.json"]
