"""eq. feature_standardisation without a feature cache: lerobot-train on a camera dataset estimates the statistics
from a fixed sample of its frames when the policy is created, keeps them in the checkpoint and loads them on
--resume; the same seed gives the same statistics; a dataset too small for the estimate is refused with the cache
command, which works."""

import re
import shlex
from pathlib import Path

import pytest
import torch
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from safetensors.torch import load_file

from lerobot_chronos import feature_cache
from lerobot_chronos.feature_cache import STATISTICS_MIN_FRAMES, build_feature_cache, feature_statistics, main
from lerobot_chronos.modeling_chronos import ChronosPolicy
from tests.conftest import write_reach_dataset
from tests.helpers import LEROBOT_TRAIN, config_for, lerobot_train_flags, run_command

CAMERA = "observation.images.top"
ESTIMATED = re.compile(r"estimated from (\d+) of (\d+) frames")


@pytest.fixture(scope="module")
def camera_root(tmp_path_factory) -> Path:
    """A camera dataset of 120 frames in 6 episodes, above STATISTICS_MIN_FRAMES."""
    root = tmp_path_factory.mktemp("data") / "reach_camera"
    write_reach_dataset(root, lengths=[20] * 6, with_image=True)
    assert STATISTICS_MIN_FRAMES <= 120
    return root


def meta_of(root: Path) -> LeRobotDatasetMetadata:
    return LeRobotDatasetMetadata("local/reach", root=root)


def statistics_of(policy: ChronosPolicy) -> dict[str, torch.Tensor]:
    """The adapter's buffers of eq. feature_standardisation: feature_mean, feature_std, statistics_frames."""
    return dict(policy.model.tokenizer.image_adapter(CAMERA).named_buffers())


def assert_equal(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys() and all(torch.equal(v, b[k]) for k, v in a.items())


@pytest.fixture(scope="module")
def run(camera_root, tmp_path_factory) -> tuple[Path, str]:
    """lerobot-train on the camera dataset itself, no cache and no standardisation flag: 4 steps, saved at 2 and 4."""
    output_dir = tmp_path_factory.mktemp("train") / "run"
    flags = ["--steps=4", "--batch_size=2", "--save_freq=2", "--log_freq=1"]
    return output_dir, run_command([LEROBOT_TRAIN, *lerobot_train_flags(camera_root, output_dir), *flags])


def test_lerobot_train_without_a_cache_standardises_saves_reloads_and_acts(run, camera_root):
    output_dir, log = run
    assert ESTIMATED.search(log).groups() == ("120", "120"), log[-3000:]
    policy = ChronosPolicy.from_pretrained(output_dir / "checkpoints" / "last" / "pretrained_model")
    saved = statistics_of(policy)
    assert int(saved["statistics_frames"]) == 120 and not bool((saved["feature_std"] == 1).all())
    # The checkpoint's statistics are those of the training frames under its own frozen backbone.
    statistics, frames = feature_cache.estimated_feature_statistics(
        policy.config, meta_of(camera_root), policy.model.tokenizer.backbone
    )
    assert frames == 120
    torch.testing.assert_close(saved["feature_mean"], statistics[CAMERA][0], rtol=0, atol=0)
    torch.testing.assert_close(saved["feature_std"], statistics[CAMERA][1], rtol=0, atol=0)
    frame = LeRobotDataset("local/reach", root=camera_root)[0]
    observation = {k: frame[k][None] for k in ("observation.state", "observation.environment_state", CAMERA)}
    assert policy.select_action(observation).shape == (1, 3)


def test_a_resumed_run_loads_the_statistics_and_ends_bit_identical(run, tmp_path):
    """Resumed from step 2 to the same --steps, the policy takes the statistics from the checkpoint (no estimate in
    its log) and ends with the uninterrupted run's weights and statistics, to the bit; the resumed checkpoint loads
    (its normaliser, as lerobot-train --resume saves it, lists the camera image it passes through)."""
    checkpoints = run[0] / "checkpoints"
    config = checkpoints / "000002" / "pretrained_model" / "train_config.json"
    resumed = tmp_path / "resumed"
    log = run_command([LEROBOT_TRAIN, "--resume=true", f"--config_path={config}", "--steps=4", f"--output_dir={resumed}"])
    assert "Resuming data order at epoch 0" in log and not ESTIMATED.search(log)
    name = "pretrained_model/model.safetensors"
    uninterrupted, again = load_file(checkpoints / "000004" / name), load_file(resumed / "checkpoints" / "000004" / name)
    assert_equal(uninterrupted, again)
    assert int(again["model.tokenizer.adapters.observation_images_top.statistics_frames"]) == 120
    policy = ChronosPolicy.from_pretrained(resumed / "checkpoints" / "000004" / "pretrained_model")
    assert int(statistics_of(policy)["statistics_frames"]) == 120


def test_the_statistics_are_a_function_of_the_seed_and_draw_nothing(camera_root):
    """The frames are fixed, the random frozen backbone comes from the seed: the same seed gives the same statistics,
    another seed others; and the estimate leaves the global RNG where the policy without it leaves it."""
    policies, states = [], []
    for seed, standardise in ((0, True), (0, True), (1, True), (0, False)):
        torch.manual_seed(seed)
        config = config_for(camera_root, standardize_image_features=standardise)
        policies.append(ChronosPolicy(config, dataset_meta=meta_of(camera_root)))
        states.append(torch.get_rng_state())
    same, again, other, unstandardised = map(statistics_of, policies)
    assert_equal(same, again)
    assert not torch.equal(same["feature_mean"], other["feature_mean"])
    assert int(unstandardised["statistics_frames"]) == 0
    assert torch.equal(states[0], states[3])


def test_the_estimate_reads_evenly_spaced_frames_and_on_a_small_dataset_is_the_cache_statistics(
    camera_root, tmp_path, monkeypatch
):
    """Up to STATISTICS_SAMPLE_FRAMES frames, every frame is read, and the statistics are the cache's (float16 F_t in
    both); above it, that many evenly spaced frames."""
    cache = tmp_path / "cache"
    build_feature_cache("local/reach", camera_root, cache, pretrained_backbone_weights=None,
                        backbone_image_size=(32, 32), num_workers=0, progress=False)
    cache_meta = LeRobotDatasetMetadata("local/reach_image_features", root=cache)
    on_cache = ChronosPolicy(config_for(cache), dataset_meta=cache_meta)
    raw = ChronosPolicy(config_for(camera_root), dataset_meta=meta_of(camera_root))
    raw.model.tokenizer.backbone.load_state_dict(on_cache.model.tokenizer.backbone.state_dict())
    statistics, frames = feature_cache.estimated_feature_statistics(
        raw.config, meta_of(camera_root), raw.model.tokenizer.backbone
    )
    assert frames == 120
    exact = statistics_of(on_cache)
    torch.testing.assert_close(statistics[CAMERA][0], exact["feature_mean"], rtol=0, atol=1e-4)
    torch.testing.assert_close(statistics[CAMERA][1], exact["feature_std"], rtol=0, atol=1e-4)

    monkeypatch.setattr(feature_cache, "STATISTICS_SAMPLE_FRAMES", 50)
    statistics, frames = feature_cache.estimated_feature_statistics(
        raw.config, meta_of(camera_root), raw.model.tokenizer.backbone
    )
    assert frames == 50
    mean, std = statistics[CAMERA]
    picked = [round(i * 119 / 49) for i in range(50)]  # frames 0, 2, 5, ..., 119
    cached = load_file(cache / "image_features" / f"{CAMERA}.safetensors")["features"]
    expected_mean, expected_std = feature_statistics([cached[picked]])
    torch.testing.assert_close(mean, expected_mean, rtol=0, atol=1e-4)
    torch.testing.assert_close(std, expected_std, rtol=0, atol=1e-4)


def test_a_dataset_too_small_for_the_estimate_is_refused_with_the_cache_command(reach_image_dataset_root, tmp_path):
    """14 frames: the refusal names the minimum and a cache command with the policy's backbone settings, which builds
    a cache the policy trains on."""
    config = config_for(reach_image_dataset_root)
    with pytest.raises(ValueError, match=f"from at least {STATISTICS_MIN_FRAMES} frames; local/reach at .* has 14") \
            as caught:
        ChronosPolicy(config, dataset_meta=meta_of(reach_image_dataset_root))
    message = str(caught.value)
    assert "--policy.standardize_image_features=false" in message
    command = shlex.split(message.split("with the cache: ")[1].split(", then train with")[0])
    assert command[0] == "lerobot-chronos-cache-features"
    assert command[command.index("--pretrained-backbone-weights") + 1] == "null"
    output_root = Path(command[command.index("--output-root") + 1])
    command[command.index("--output-root") + 1] = str(tmp_path / output_root.name)  # the dataset's folder stays clean
    assert main([*command[1:], "--num-workers", "0"]) == 0
    cached = LeRobotDatasetMetadata("local/reach_image_features", root=tmp_path / output_root.name)
    policy = ChronosPolicy(config_for(tmp_path / output_root.name), dataset_meta=cached)
    assert int(statistics_of(policy)["statistics_frames"]) == 14
