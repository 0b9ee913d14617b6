"""Chronos through LeRobot's own entry points: plugin discovery, lerobot-train, loading a checkpoint with
LeRobot's factories, and push_to_hub (offline, capturing what would be uploaded)."""

import json
import re
from importlib.metadata import version
from pathlib import Path

import pytest
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets import LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy, make_pre_post_processors
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE
from lerobot.utils.import_utils import register_third_party_plugins
from safetensors.torch import load_file

from lerobot_chronos.modeling_chronos import ChronosPolicy
from tests.helpers import LEROBOT_TRAIN, lerobot_train_flags, run_command


def test_plugin_is_discovered_by_lerobot():
    register_third_party_plugins()
    assert "chronos" in PreTrainedConfig.get_known_choices()


@pytest.fixture(scope="module")
def trained_checkpoint(reach_dataset_root, tmp_path_factory) -> tuple[Path, str]:
    output_dir = tmp_path_factory.mktemp("train") / "run"
    flags = ["--policy.optimizer_lr=3e-3", "--steps=60", "--batch_size=4", "--log_freq=5", "--save_freq=20"]
    log = run_command([LEROBOT_TRAIN, *lerobot_train_flags(reach_dataset_root, output_dir), *flags])
    return output_dir / "checkpoints" / "last" / "pretrained_model", log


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


def test_a_run_resumed_from_a_checkpoint_ends_bit_identical_to_the_uninterrupted_run(trained_checkpoint, tmp_path):
    """The run stopped after step 20 (its checkpoint is what an interruption leaves) and resumed with --resume to the
    same --steps: at step 60 the weights and the optimizer state equal the uninterrupted run's, to the bit, across
    two epoch boundaries (23 batches an epoch). LeRobot restores the weights, optimizer, scheduler, global RNGs and
    the sampler's position; Chronos's own draws follow the saved (seed, step) (training_noise.py), because the
    DataLoader draws from the global torch RNG after the restore. The checkpoint lies in the first epoch: from a
    later one, LeRobot 0.6.1 resumes the data order in the wrong epoch (accelerate's prepared loader sets the
    sampler's epoch back to 0; huggingface/lerobot pull request 4692)."""
    checkpoints = trained_checkpoint[0].parents[1]
    config = checkpoints / "000020" / "pretrained_model" / "train_config.json"
    resumed = tmp_path / "resumed"
    log = run_command([LEROBOT_TRAIN, "--resume=true", f"--config_path={config}", "--steps=60", f"--output_dir={resumed}"])
    assert "Resuming data order at epoch 0, sample 80" in log
    for name in ("pretrained_model/model.safetensors", "training_state/optimizer_state.safetensors"):
        uninterrupted = load_file(checkpoints / "000060" / name)
        again = load_file(resumed / "checkpoints" / "000060" / name)
        assert uninterrupted.keys() == again.keys()
        for key, value in uninterrupted.items():
            assert torch.equal(value, again[key]), (name, key)
    key = "model.condition.proj.weight"
    weights = [load_file(checkpoints / step / "pretrained_model" / "model.safetensors")[key] for step in ("000020", "000060")]
    assert not torch.equal(*weights)  # the resumed stretch did train


def test_a_run_with_sampled_head_losses_resumes_bit_identical(reach_dataset_root, tmp_path):
    """--policy.head_loss_steps=5 (episodes of 9-20 steps): the subsets come from the keyed draws, so a run resumed
    from its step-10 checkpoint to the same --steps=30 ends with the uninterrupted run's weights, to the bit."""
    flags = ["--policy.head_loss_steps=5", "--steps=30", "--batch_size=4", "--save_freq=10"]
    run_command([LEROBOT_TRAIN, *lerobot_train_flags(reach_dataset_root, tmp_path / "run"), *flags])
    checkpoints = tmp_path / "run" / "checkpoints"
    config = checkpoints / "000010" / "pretrained_model" / "train_config.json"
    resumed = tmp_path / "resumed"
    run_command([LEROBOT_TRAIN, "--resume=true", f"--config_path={config}", "--steps=30", f"--output_dir={resumed}"])
    name = "pretrained_model/model.safetensors"
    uninterrupted, again = load_file(checkpoints / "000030" / name), load_file(resumed / "checkpoints" / "000030" / name)
    assert uninterrupted.keys() == again.keys() and all(torch.equal(v, again[k]) for k, v in uninterrupted.items())
    assert json.loads((checkpoints / "000030" / "pretrained_model" / "config.json").read_text())["head_loss_steps"] == 5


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


def test_push_to_hub_uploads_what_lerobot_train_would(trained_checkpoint, reach_dataset_root, monkeypatch, tmp_path):
    """The calls lerobot-train makes at the end of a run with push_to_hub=true, with the network replaced: the card
    is Chronos's (hub_card.py) and the uploaded folder loads and acts as the checkpoint does."""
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
    policy.push_model_to_hub(cfg, dataset_meta=LeRobotDatasetMetadata("local/reach", root=reach_dataset_root))
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    pre.push_to_hub(policy.config.repo_id)
    post.push_to_hub(policy.config.repo_id)

    files = uploads["someone/chronos-reach"]
    assert {"config.json", "model.safetensors", "train_config.json", "README.md"} <= set(files)
    assert {"policy_preprocessor.json", "policy_postprocessor.json"} <= set(files)
    assert b'"type": "chronos"' in files["config.json"]

    card = RepoCard(files["README.md"].decode())
    assert card.data.library_name == "lerobot" and card.data.pipeline_tag == "robotics"
    assert card.data.license == "apache-2.0" and {"chronos", "lerobot", "robotics"} <= set(card.data.tags)
    assert card.data.get("datasets") is None  # local/reach has no Hub page
    head = card.text.strip().splitlines()[:5]
    assert f"`pip install lerobot_policy_chronos=={version('lerobot_policy_chronos')}`" in " ".join(head)
    text = " ".join(card.text.split())
    assert "*Chronos: A Physics-Informed Full-History Framework for Non-Markovian Long-Horizon Manipulation*" in text
    assert "Yulin Zhou" in text and "@misc{zhou_chronos," in text
    assert "`local/reach`, local: read from a folder on the training machine, not from the Hugging Face Hub" in text
    assert "huggingface.co/datasets/local" not in text and "**Episodes:** 6" in text
    parameters = sum(p.numel() for p in policy.parameters())
    assert f"**Parameters:** {parameters:,} (" in text and "frozen image backbone" not in text
    assert "**Configuration:** custom, with `backbone_image_size=(32, 32)`, `bridge_hidden_dim=16`," in text
    assert "**Image backbone:** none (no camera inputs)" in text
    assert "lerobot-eval --policy.path=someone/chronos-reach --env.type=<env>" in text

    downloaded = tmp_path / "someone" / "chronos-reach"
    downloaded.mkdir(parents=True)
    for name, content in files.items():
        (downloaded / name).write_bytes(content)
    again = ChronosPolicy.from_pretrained(downloaded)
    pre_again, post_again = make_pre_post_processors(again.config, pretrained_path=str(downloaded))
    torch.testing.assert_close(_rollout(again, pre_again, post_again), _rollout(policy, pre, post), rtol=0, atol=0)
