"""The frozen image-feature cache: built once with lerobot-chronos-cache-features, trained on through lerobot-train,
refused when it does not match, and deployed on raw images with the same tokens and actions. The command's backbone
defaults are the policy's, and offline both refuse pretrained weights they cannot load with the same one-flag fix."""

import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from lerobot.configs.types import FeatureType
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from safetensors.torch import load_file
from torchvision.models import ResNet18_Weights, resnet18

from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.feature_cache import (
    CACHE_DIR,
    FEATURE_STD_FLOOR,
    CacheManifest,
    build_feature_cache,
    feature_statistics,
    main,
)
from lerobot_chronos.latent import init_latent, latent_ar2_step
from lerobot_chronos.modeling_chronos import ChronosPolicy, episodes_from_windows
from lerobot_chronos.staging import staged_directory
from tests.conftest import TINY, tiny_cli_flags
from tests.helpers import LEROBOT_TRAIN, config_for, episode_dataset, first_frames_batch, run_command

CAMERA = "observation.images.top"
IMAGE_SIZE = TINY["backbone_image_size"]
# F_t is stored in float16 (half the disk and memory of float32): its relative rounding is at most 2^-11, and
# through the adapter, fusion and LayerNorm the tokens then differ from the float32 raw path by less than this.
TOKEN_ATOL = 2e-2


@pytest.fixture(scope="module")
def cache_root(reach_image_dataset_root, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cache") / "reach_features"
    build_feature_cache("local/reach", reach_image_dataset_root, root, pretrained_backbone_weights=None,
                        backbone_image_size=IMAGE_SIZE, num_workers=0, progress=False)
    return root


def cache_policy(cache_root: Path, **overrides) -> tuple[ChronosPolicy, LeRobotDatasetMetadata]:
    meta = LeRobotDatasetMetadata("local/reach_image_features", root=cache_root)
    return ChronosPolicy(config_for(cache_root, **overrides), dataset_meta=meta), meta


def test_cache_is_a_copy_without_cameras_plus_one_feature_row_per_frame(reach_image_dataset_root, cache_root):
    source = LeRobotDataset("local/reach", root=reach_image_dataset_root)
    cached = LeRobotDataset("local/reach_image_features", root=cache_root)
    assert CAMERA in source.meta.features and CAMERA not in cached.meta.features
    assert cached.meta.total_frames == source.meta.total_frames == 14
    assert [int(i) for i in cached.hf_dataset["index"]] == list(range(14))
    manifest = json.loads((cache_root / CACHE_DIR / "manifest.json").read_text())
    assert manifest["cameras"] == {CAMERA: [3, 32, 32]} and manifest["episode_lengths"] == [6, 8]
    features = load_file(cache_root / CACHE_DIR / f"{CAMERA}.safetensors")["features"]
    assert features.shape == (14, 1, 512) and features.dtype == torch.float16
    # Row i is E_img of frame i, computed by the backbone stored beside it.
    policy, _ = cache_policy(cache_root)
    frames = torch.stack([source[i][CAMERA] for i in (0, 9)])
    torch.testing.assert_close(features[[0, 9]], policy.model.tokenizer.backbone(frames).half(), rtol=0, atol=0)


def test_policy_on_a_cache_declares_the_camera_and_takes_the_backbone_from_it(cache_root):
    policy, _ = cache_policy(cache_root)
    feature = policy.config.input_features[CAMERA]
    assert feature.type is FeatureType.VISUAL and tuple(feature.shape) == (3, 32, 32)
    stored = load_file(cache_root / CACHE_DIR / "backbone.safetensors")
    for name, value in policy.model.tokenizer.backbone.trunk.state_dict().items():
        torch.testing.assert_close(value, stored[name], rtol=0, atol=0, msg=name)


def test_feature_statistics_are_the_population_moments_with_a_floored_deviation():
    torch.manual_seed(0)
    frames = torch.randn(50, 3, 4) * torch.tensor([1.0, 3.0, 0.5, 2.0]) + 5
    frames[:, 1, 2] = 0.7  # a channel constant on every frame (a dead ReLU): its deviation is floored
    mean, std = feature_statistics(frames.split(16))  # summed chunk by chunk
    torch.testing.assert_close(mean, frames.mean(0), rtol=0, atol=1e-5)
    expected = frames.double().std(0, unbiased=False).clamp_min(FEATURE_STD_FLOOR).float()
    torch.testing.assert_close(std, expected, rtol=1e-5, atol=1e-6)
    assert std[1, 2] == FEATURE_STD_FLOOR


def test_policy_on_a_cache_standardises_with_the_statistics_of_every_cached_frame(cache_root):
    """eq. feature_standardisation: the adapter's buffers are the moments of the cached F_t, so the standardised
    cached features have mean 0 and deviation 1 per location and channel (those above the floor)."""
    features = load_file(cache_root / CACHE_DIR / f"{CAMERA}.safetensors")["features"].float()  # (14, M, d_f)
    adapter = cache_policy(cache_root)[0].model.tokenizer.image_adapter(CAMERA)
    assert int(adapter.statistics_frames) == 14
    standardised = (features - adapter.feature_mean) / adapter.feature_std
    live = features.std(0, unbiased=False) > FEATURE_STD_FLOOR
    assert live.float().mean() > 0.3  # the check is about most channels, not a handful
    torch.testing.assert_close(standardised.mean(0), torch.zeros_like(adapter.feature_mean), rtol=0, atol=1e-3)
    torch.testing.assert_close(standardised.std(0, unbiased=False)[live], torch.ones(int(live.sum())), rtol=0, atol=1e-3)
    unstandardised = cache_policy(cache_root, standardize_image_features=False)[0].model.tokenizer.image_adapter(CAMERA)
    assert int(unstandardised.statistics_frames) == 0 and bool((unstandardised.feature_std == 1).all())


def test_cached_and_raw_paths_give_the_same_tokens_and_actions(reach_image_dataset_root, cache_root):
    """Training reads F_t from the cache; deployment encodes the recorded frames: same x_t (to TOKEN_ATOL), and the
    same action chunks for the same latent noise."""
    policy, _ = cache_policy(cache_root)
    policy.eval()
    cfg = policy.config
    raw_batch = first_frames_batch(episode_dataset(reach_image_dataset_root, cfg), [1])
    keys = list(cfg.input_features)
    raw, _, valid = episodes_from_windows(raw_batch, keys, cfg.max_episode_length)
    length = int(valid.sum())
    cached = policy.feature_cache.episode_features(raw_batch["episode_index"], cfg.max_episode_length)
    vectors = {k: v for k, v in raw.items() if k != CAMERA}
    with torch.no_grad():
        x_cached = policy.model.tokenizer(vectors, cached)[:, :length]
        x_raw = policy.model.tokenizer(raw)[:, :length]
        torch.testing.assert_close(x_cached, x_raw, rtol=0, atol=TOKEN_ATOL)
        assert (x_cached - x_raw).abs().max() > 0  # float16 storage is visible, and bounded

        # Training path on the cache: parallel SSM over the episode, the AR(2) latent drawn as at deployment.
        y = policy.model.context(x_cached)
        shape = (1, cfg.chunk_size, cfg.action_feature.shape[0])
        noise = torch.randn(length, *shape)
        torch.manual_seed(7)
        latent = init_latent(shape)
        expected = []
        for t in range(length):
            latent = latent_ar2_step(latent, cfg.latent_alpha, cfg.latent_theta, noise=noise[t])
            q0 = policy.model.generator(latent.z, policy.model.condition(y[:, t], x_cached[:, t]))
            expected.append(policy.model.refine(q0, x_cached[:, t]))

    policy.reset()
    torch.manual_seed(7)
    for t in range(length):
        chunk = policy.predict_action_chunk({k: raw[k][:, t] for k in keys}, noise=noise[t])
        torch.testing.assert_close(chunk, expected[t], rtol=0, atol=5 * TOKEN_ATOL)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"backbone_image_size": (64, 64)}, "was built with backbone=resnet18, weights=None, image size=\\[32, 32\\]"),
        ({"pretrained_backbone_weights": "DEFAULT"}, "--policy.pretrained_backbone_weights=null"),
        ({"vision_backbone": "dinov2_vits14", "backbone_image_size": (28, 28)}, "--policy.vision_backbone=resnet18"),
    ],
)
def test_cache_for_another_backbone_or_image_size_is_refused(cache_root, overrides, message):
    with pytest.raises(ValueError, match=message):
        cache_policy(cache_root, **overrides)


def test_cache_of_another_dataset_is_refused(cache_root, tmp_path):
    edited = tmp_path / "edited"
    shutil.copytree(cache_root, edited)
    manifest_path = edited / CACHE_DIR / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["episode_lengths"] = [8, 6]
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="built for 14 frames in 2 episodes .* Rebuild the cache"):
        cache_policy(edited)


def test_cli_refuses_existing_output_and_datasets_without_cameras(
    cache_root, reach_dataset_root, reach_image_dataset_root, tmp_path, capsys
):
    before = sorted(p.name for p in cache_root.parent.iterdir())
    args = ["--repo-id", "local/reach", "--image-size", "32", "32", "--num-workers", "0"]
    assert main([*args, "--root", str(reach_dataset_root), "--output-root", str(tmp_path / "out")]) == 1
    assert "has no camera features" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    assert main([*args, "--root", str(reach_image_dataset_root), "--output-root", str(cache_root)]) == 1
    assert "already exists" in capsys.readouterr().err
    assert sorted(p.name for p in cache_root.parent.iterdir()) == before  # no partial folder left behind


def test_staged_directory_writes_nothing_on_failure_and_keeps_the_old_copy(tmp_path):
    root = tmp_path / "out"
    root.mkdir()
    (root / "old").write_text("kept")
    with pytest.raises(RuntimeError, match="boom"), staged_directory(root, overwrite=True) as staging:
        staging.mkdir()
        (staging / "new").write_text("half")
        raise RuntimeError("boom")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"] and (root / "old").read_text() == "kept"
    with staged_directory(root, overwrite=True) as staging:
        staging.mkdir()
        (staging / "new").write_text("whole")
    assert [p.name for p in root.iterdir()] == ["new"] and sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_lerobot_train_on_the_cache_deploys_on_raw_images(reach_image_dataset_root, cache_root, tmp_path):
    output_dir = tmp_path / "run"
    cmd = [
        str(Path(sys.executable).parent / "lerobot-train"), "--policy.type=chronos",
        "--dataset.repo_id=local/reach_image_features", f"--dataset.root={cache_root}", "--policy.push_to_hub=false",
        *tiny_cli_flags(), "--steps=3", "--batch_size=2", "--save_freq=3", "--num_workers=0",
        f"--output_dir={output_dir}", "--wandb.enable=false",
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"}, timeout=300)
    assert result.returncode == 0, result.stderr[-4000:]
    checkpoint = output_dir / "checkpoints" / "last" / "pretrained_model"
    config = json.loads((checkpoint / "config.json").read_text())
    assert config["input_features"][CAMERA] == {"type": "VISUAL", "shape": [3, 32, 32]}
    policy = ChronosPolicy.from_pretrained(checkpoint)
    stored = load_file(cache_root / CACHE_DIR / "backbone.safetensors")
    torch.testing.assert_close(policy.model.tokenizer.backbone.trunk.state_dict()["0.weight"], stored["0.weight"])
    trained_on = cache_policy(cache_root)[0].model.tokenizer.image_adapter(CAMERA)  # the checkpoint keeps its statistics
    for name, value in policy.model.tokenizer.image_adapter(CAMERA).named_buffers():
        torch.testing.assert_close(value, trained_on.get_buffer(name), rtol=0, atol=0, msg=name)
    frame = LeRobotDataset("local/reach", root=reach_image_dataset_root)[0]
    observation = {k: frame[k][None] for k in ("observation.state", "observation.environment_state", CAMERA)}
    assert policy.select_action(observation).shape == (1, 3)
    with pytest.raises(KeyError, match="trained with the cameras \\['observation.images.top'\\]"):
        policy.select_action({k: v for k, v in observation.items() if k != CAMERA})
    hwc = {**observation, CAMERA: observation[CAMERA].permute(0, 2, 3, 1).contiguous()}
    with pytest.raises(ValueError, match="channel-last \\(HWC\\): permute it to CHW"):
        policy.select_action(hwc)
    with pytest.raises(ValueError, match="expected float images in \\[0, 1\\]"):
        policy.select_action({**observation, CAMERA: (observation[CAMERA] * 255).to(torch.uint8)})


# --- Defaults shared with the policy, and pretrained weights that cannot be loaded ----------------------------------

BACKBONE_FLAGS = ("--policy.vision_backbone", "--policy.pretrained_backbone_weights", "--policy.backbone_image_size")


def sizes_without_backbone_flags() -> list[str]:
    """The TINY config's lerobot-train flags, less those that choose the backbone, its weights and image size."""
    return [flag for flag in tiny_cli_flags() if not flag.startswith(BACKBONE_FLAGS)]


def test_the_cache_command_builds_what_the_policy_asks_for_and_its_train_command_trains(
    reach_image_dataset_root, tmp_path, monkeypatch, capsys
):
    """No backbone flag on either command: the cache is built with ChronosConfig's backbone, weights and image size,
    and the lerobot-train command it prints trains on it. The pretrained weights come from a local copy: a stand-in
    file where torchvision keeps its download (torch.hub checks a file's hash only when it downloads it)."""
    weights_file = tmp_path / "torch" / "hub" / "checkpoints" / Path(ResNet18_Weights.DEFAULT.url).name
    weights_file.parent.mkdir(parents=True)
    torch.save(resnet18().state_dict(), weights_file)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    cache = tmp_path / "cache"
    args = ["--repo-id", "local/reach", "--root", str(reach_image_dataset_root), "--output-root", str(cache)]
    assert main([*args, "--num-workers", "0"]) == 0
    manifest = CacheManifest.read(cache / CACHE_DIR / "manifest.json")
    defaults = ChronosConfig()
    assert (manifest.backbone, manifest.pretrained_backbone_weights, manifest.backbone_image_size) == (
        defaults.vision_backbone, defaults.pretrained_backbone_weights, defaults.backbone_image_size
    ) == ("resnet18", "DEFAULT", (240, 320))
    command = shlex.split(capsys.readouterr().out.splitlines()[-1])
    assert command == ["lerobot-train", "--policy.type=chronos", "--dataset.repo_id=local/reach_image_features",
                       f"--dataset.root={cache}", "--policy.push_to_hub=false"]
    output_dir = tmp_path / "run"
    run_command([LEROBOT_TRAIN, *command[1:], *sizes_without_backbone_flags(), "--steps=2", "--batch_size=2",
                 "--num_workers=0", f"--output_dir={output_dir}", "--wandb.enable=false"])
    config = json.loads((output_dir / "checkpoints" / "last" / "pretrained_model" / "config.json").read_text())
    assert (config["pretrained_backbone_weights"], config["backbone_image_size"]) == ("DEFAULT", [240, 320])


def test_offline_both_commands_refuse_pretrained_weights_with_the_one_flag_fix(
    reach_image_dataset_root, tmp_path, monkeypatch, capsys
):
    """No network (a proxy that refuses every connection) and no local copy: the cache command and lerobot-train each
    refuse the default pretrained weights with the flag that selects a random frozen backbone, without the download's
    traceback."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    for name in ("https_proxy", "HTTPS_PROXY", "http_proxy", "HTTP_PROXY"):
        monkeypatch.setenv(name, "http://127.0.0.1:9")
    for name in ("no_proxy", "NO_PROXY"):
        monkeypatch.delenv(name, raising=False)
    refusal = "Could not load the pretrained weights 'DEFAULT' of the resnet18 backbone"
    fix = "Use a random frozen initialisation instead: {}=null."

    args = ["--repo-id", "local/reach", "--root", str(reach_image_dataset_root), "--output-root", str(tmp_path / "c")]
    assert main([*args, "--num-workers", "0"]) == 1
    err = capsys.readouterr().err
    assert refusal in err and fix.format("--pretrained-backbone-weights") in err and "Traceback" not in err
    assert not (tmp_path / "c").exists()

    cmd = [LEROBOT_TRAIN, "--policy.type=chronos", "--dataset.repo_id=local/reach",
           f"--dataset.root={reach_image_dataset_root}", "--policy.push_to_hub=false", *sizes_without_backbone_flags(),
           "--policy.backbone_image_size=[32,32]", "--steps=1", "--num_workers=0", f"--output_dir={tmp_path / 'run'}",
           "--wandb.enable=false"]
    result = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=300,
                            env={**os.environ, "HF_HUB_OFFLINE": "1"})
    assert result.returncode != 0
    assert f"RuntimeError: {refusal}" in result.stderr, result.stderr[-3000:]
    assert fix.format("--policy.pretrained_backbone_weights") in result.stderr
    assert "urllib" not in result.stderr and "torch/hub.py" not in result.stderr  # the download's traceback is dropped
