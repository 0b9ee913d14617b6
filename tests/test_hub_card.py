"""The Hub card of a Chronos checkpoint (hub_card.py): the dataset linked or named as local, the configuration
named, the backbone and the feature cache, and a lerobot-eval command for the env the policy fits. The push
itself, offline, is tested in test_lerobot_entry_points.py."""

import pytest
from huggingface_hub import RepoCard
from lerobot.configs.default import DatasetConfig
from lerobot.configs.train import TrainPipelineConfig
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.datasets import LeRobotDatasetMetadata
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.feature_cache import build_feature_cache
from lerobot_chronos.hub_card import STOCK_ALOHA_TASKS, configuration, eval_command
from lerobot_chronos.modeling_chronos import ChronosPolicy
from lerobot_chronos.presets import CPU_PRESET
from lerobot_chronos.sim.aloha_tasks import TASKS
from tests.conftest import TINY
from tests.helpers import config_for

TOP = "observation.images.top"
STATE = {OBS_STATE: PolicyFeature(FeatureType.STATE, (14,))}
POSES = {OBS_ENV_STATE: PolicyFeature(FeatureType.ENV, (7,))}
CAMERA = {TOP: PolicyFeature(FeatureType.VISUAL, (3, 240, 320))}


@pytest.fixture(autouse=True)
def _offline_validate(monkeypatch):
    monkeypatch.setattr(RepoCard, "validate", lambda self, repo_type=None: None)  # a POST to the hub's YAML check


def tiny_config(inputs: dict, **overrides) -> ChronosConfig:
    config = ChronosConfig(**{**TINY, **overrides})
    config.input_features = dict(inputs)
    config.output_features = {ACTION: PolicyFeature(FeatureType.ACTION, (14,))}
    config.repo_id = "someone/chronos"
    return config


def train_config(repo_id: str, root: str | None, policy: ChronosConfig) -> TrainPipelineConfig:
    return TrainPipelineConfig(dataset=DatasetConfig(repo_id=repo_id, root=root, video_backend="pyav"), policy=policy)


def card_text(policy: ChronosPolicy, cfg: TrainPipelineConfig, dataset_meta=None) -> tuple[RepoCard, str]:
    card = policy.generate_model_card(cfg.dataset.repo_id, "chronos", None, None, cfg=cfg, dataset_meta=dataset_meta)
    return card, " ".join(card.text.split())


@pytest.mark.parametrize(
    ("repo_id", "root"), [("local/aloha_sim_transfer_cube_scripted", None), ("someone/recording", "/data/recording")]
)
def test_a_local_dataset_is_named_as_local_and_not_linked(repo_id, root):
    """A ``local/`` repo id or a ``--dataset.root``: no Hub dataset link, in the text or in the YAML metadata."""
    policy = ChronosPolicy(tiny_config(STATE))
    card, text = card_text(policy, train_config(repo_id, root, policy.config))
    assert f"**Dataset:** `{repo_id}`, local: read from a folder on the training machine, not from the Hugging " in text
    assert "huggingface.co/datasets" not in text and "visualize_dataset" not in text
    assert card.data.get("datasets") is None


def test_a_hub_dataset_is_linked_and_listed_in_the_metadata():
    policy = ChronosPolicy(tiny_config(STATE))
    repo_id = "lerobot/aloha_sim_transfer_cube_human"
    card, text = card_text(policy, train_config(repo_id, None, policy.config))
    assert f"**Repository:** [{repo_id}](https://huggingface.co/datasets/{repo_id})" in text
    assert card.data.datasets == [repo_id]
    assert {"robotics", "lerobot", "chronos", "lerobot_policy_chronos"} <= set(card.data.tags)


def test_the_configuration_is_named_cpu_preset_paper_or_custom():
    assert configuration(ChronosConfig(**CPU_PRESET)).startswith("`lerobot_chronos.presets.CPU_PRESET`")
    assert configuration(ChronosConfig(**CPU_PRESET, chunk_size=8)).endswith(", with `chunk_size=8`")
    assert configuration(ChronosConfig()) == "the paper's (`ChronosConfig`'s defaults)"
    # The README's paper-size command: the paper's model on 400-step episodes.
    assert configuration(ChronosConfig(max_episode_length=400)) == "custom, with `max_episode_length=400`"
    assert configuration(ChronosConfig(token_dim=64)) == "custom, with `token_dim=64`"


def test_the_card_names_the_cache_its_source_and_the_frozen_backbone(reach_image_dataset_root, tmp_path):
    """Built on a feature cache (as lerobot-train's push is), the card says the features were cached and of which
    dataset; pushed from a loaded checkpoint without its dataset, it says that this is not known."""
    root = tmp_path / "reach_features"
    build_feature_cache("local/reach", reach_image_dataset_root, root, pretrained_backbone_weights=None,
                        backbone_image_size=TINY["backbone_image_size"], num_workers=0, progress=False)
    meta = LeRobotDatasetMetadata("local/reach_image_features", root=root)
    policy = ChronosPolicy(config_for(root), dataset_meta=meta)
    cfg = train_config("local/reach_image_features", str(root), policy.config)
    _, text = card_text(policy, cfg, meta)
    assert "cached: trained on the feature cache (`lerobot-chronos-cache-features`) of `local/reach`" in text
    assert "**Image backbone:** `resnet18`, frozen, random frozen initialisation" in text
    frozen = sum(p.numel() for p in policy.model.tokenizer.backbone.parameters())
    assert f", {frozen:,} of them in the frozen image backbone" in text

    policy.save_pretrained(tmp_path / "checkpoint")
    loaded = ChronosPolicy.from_pretrained(tmp_path / "checkpoint")
    assert "**Frozen image features:** not known: the checkpoint was pushed without its training dataset" in \
        card_text(loaded, cfg)[1]
    assert "cached: trained on the feature cache" in card_text(loaded, cfg, meta)[1]
    source = LeRobotDatasetMetadata("local/reach", root=reach_image_dataset_root)
    raw = ChronosPolicy(config_for(reach_image_dataset_root, standardize_image_features=False), dataset_meta=source)
    assert "computed from the decoded camera frames at every training step" in \
        card_text(raw, train_config("local/reach", str(reach_image_dataset_root), raw.config), source)[1]


@pytest.mark.parametrize(
    ("repo_id", "inputs", "flags"),
    [
        # The top camera and the joints on a precision task: LeRobot's stock gym-aloha env.
        ("lerobot/aloha_sim_insertion_human", {**STATE, **CAMERA},
         "--env.type=aloha --env.task=AlohaInsertion-v0 --eval.n_episodes=50 --eval.batch_size=5 "
         "--eval.use_async_envs=false"),
        # Object poses, which gym-aloha does not give: this plugin's env.
        ("local/aloha_sim_transfer_cube_scripted", {**STATE, **POSES},
         "--env.type=chronos_aloha --env.task=transfer_cube --eval.n_episodes=50 --eval.batch_size=5"),
        ("local/aloha_sim_swap_scripted_image_features", {**STATE, **CAMERA},
         "--env.type=chronos_aloha --env.task=swap --env.cameras='[top]' --env.observation_height=240 "
         "--env.observation_width=320 --env.environment_state=false --eval.n_episodes=50 --eval.batch_size=5"),
        ("local/reach", STATE, "--env.type=<env> --env.task=<task> --eval.n_episodes=50 --eval.batch_size=5"),
    ],
)
def test_the_eval_command_fits_the_env_the_policy_was_trained_for(repo_id, inputs, flags):
    command, _ = eval_command("someone/chronos", tiny_config(inputs), repo_id)
    assert command == f"lerobot-eval --policy.path=someone/chronos {flags}"


def test_the_generic_eval_note_names_every_env_task_of_this_plugin():
    _, note = eval_command("someone/chronos", tiny_config(STATE), "local/reach")
    assert all(f"`{task}`" in note for task in TASKS) and set(STOCK_ALOHA_TASKS) <= set(TASKS)
