"""The recorder: a LeRobotDataset v3 that round-trips, crash safety, the CLI."""

import dataclasses
import json

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from lerobot.datasets import LeRobotDataset
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from lerobot_chronos.sim import aloha_scripted, dataset_writer, record
from lerobot_chronos.sim.act_tasks import TRANSFER_CUBE
from lerobot_chronos.sim.rendering import CameraRig
from lerobot_chronos.sim.task_types import FPS, MOTOR_NAMES, stateless

T = TRANSFER_CUBE.episode_length
TOP = "observation.images.top"
# LeRobot's hub datasets lerobot/aloha_sim_{transfer_cube,insertion}_{human,scripted}: (dtype, shape) of every
# observation and action feature (no observation.environment_state), at 50 fps.
HUB_LAYOUT = {TOP: ("video", (480, 640, 3)), OBS_STATE: ("float32", (14,)), ACTION: ("float32", (14,))}
HUB_FPS = 50


def _short_task(name: str):
    """Transfer cube cut to 6 steps that always succeeds: cheap to record; the images are what is checked."""
    return dataclasses.replace(TRANSFER_CUBE, name=name, episode_length=6, make_reward=stateless(lambda physics: 4.0))


def _layout(features: dict) -> dict:
    return {
        key: (feature["dtype"], tuple(feature["shape"]))
        for key, feature in features.items()
        if key.startswith("observation") or key == ACTION
    }


@pytest.fixture(scope="module")
def state_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec") / "transfer_cube"
    summary = record.record_dataset("transfer_cube", root, num_episodes=2, start_seed=3, progress=False)
    return root, summary


def test_dataset_round_trips_through_lerobot_dataset(state_dataset):
    root, summary = state_dataset
    assert summary.seeds == [3, 4] and summary.failed_seeds == [] and summary.num_frames == 2 * T
    ds = LeRobotDataset(summary.repo_id, root=root)
    assert ds.fps == 50 and ds.num_episodes == 2 and len(ds) == 2 * T
    assert ds.meta.robot_type == "aloha"
    assert set(ds.meta.features) >= {OBS_STATE, ACTION, OBS_ENV_STATE}
    assert not ds.meta.camera_keys
    assert ds.meta.features[OBS_STATE]["names"] == MOTOR_NAMES
    assert tuple(ds.meta.features[OBS_ENV_STATE]["shape"]) == (7,)
    first, last = ds[0], ds[2 * T - 1]
    assert first[OBS_STATE].shape == first[ACTION].shape == (14,) and first[OBS_ENV_STATE].shape == (7,)
    assert (first["episode_index"].item(), first["frame_index"].item()) == (0, 0)
    assert (last["episode_index"].item(), last["frame_index"].item()) == (1, T - 1)
    assert first["task"] == TRANSFER_CUBE.description
    # The stored frames are the replay of seed 3, to float32 precision.
    episode = aloha_scripted.scripted_episode(TRANSFER_CUBE, 3)
    stored = ds.hf_dataset.with_format("numpy")[:T]
    np.testing.assert_allclose(np.stack(stored[OBS_STATE]), episode.replay.states, atol=1e-6)
    np.testing.assert_allclose(np.stack(stored[ACTION]), episode.replay.actions, atol=1e-6)
    np.testing.assert_allclose(np.stack(stored[OBS_ENV_STATE]), episode.replay.env_states, atol=1e-6)
    sidecar = json.loads((root / dataset_writer.SIDECAR).read_text())
    assert sidecar["seeds"] == [3, 4] and sidecar["task"] == "transfer_cube" and sidecar["cameras"] == []


def test_existing_root_is_refused_and_left_alone(state_dataset):
    root, _ = state_dataset
    before = sorted(p.relative_to(root) for p in root.rglob("*"))
    with pytest.raises(FileExistsError, match="--overwrite"):
        record.record_dataset("transfer_cube", root, num_episodes=1, progress=False)
    assert sorted(p.relative_to(root) for p in root.rglob("*")) == before


def test_overwrite_replaces_once_complete(tmp_path):
    root = tmp_path / "ds"
    record.record_dataset("transfer_cube", root, num_episodes=1, start_seed=0, progress=False)
    kwargs = dict(num_episodes=1, start_seed=7, environment_state=False, progress=False)
    summary = record.record_dataset("transfer_cube", root, overwrite=True, **kwargs)
    ds = LeRobotDataset(summary.repo_id, root=root)
    assert ds.num_episodes == 1 and OBS_ENV_STATE not in ds.meta.features
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]  # no staging folder left behind


def test_interrupted_recording_leaves_nothing(tmp_path, monkeypatch):
    calls = []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return aloha_scripted.scripted_episode(*args, **kwargs)

    monkeypatch.setattr(record, "scripted_episode", interrupted)
    with pytest.raises(KeyboardInterrupt):
        record.record_dataset("transfer_cube", tmp_path / "ds", num_episodes=3, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_failed_replays_are_skipped_and_exhaustion_raises(tmp_path):
    never = dataclasses.replace(
        TRANSFER_CUBE, name="never", episode_length=5, make_reward=stateless(lambda physics: 0.0)
    )
    with pytest.raises(RuntimeError, match="Only 0 of 1 episodes succeeded in 3 seeds"):
        record.record_dataset(never, tmp_path / "ds", num_episodes=1, max_attempts=3, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_images_are_pngs_matching_the_render(tmp_path):
    short = _short_task("short")
    kwargs = dict(num_episodes=1, cameras=["top"], image_height=48, image_width=64, progress=False)
    summary = record.record_dataset(short, tmp_path / "img", **kwargs)
    ds = LeRobotDataset(summary.repo_id, root=tmp_path / "img")
    key = TOP
    assert ds.meta.features[key]["dtype"] == "image" and ds.meta.camera_keys == [key]
    parquet = pq.read_table(tmp_path / "img" / "data" / "chunk-000" / "file-000.parquet")
    assert parquet.column(key)[0].as_py()["bytes"].startswith(b"\x89PNG")
    # Frame t is the render of the replay's configuration at t, losslessly.
    episode = aloha_scripted.scripted_episode(short, 0)
    physics = aloha_scripted.load_physics(short.joint_scene, short.asset_dirs)
    rig = CameraRig(physics, ["top"], 48, 64, "fast")
    for t in (0, 5):
        aloha_scripted.set_configuration(physics, episode.replay.qpos[t])
        stored = (ds[t][key].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        np.testing.assert_array_equal(stored, rig.render()["top"])
    sidecar = json.loads((tmp_path / "img" / dataset_writer.SIDECAR).read_text())
    assert sidecar["render_quality"] == "fast" and sidecar["cameras"] == ["top"]
    assert not (tmp_path / "img" / "images").exists()


def test_video_features_mirror_the_hub_datasets():
    """--cameras top --video --no-environment-state at the default size: the hub datasets' features."""
    features = record.dataset_features(TRANSFER_CUBE, ["top"], environment_state=False, video=True)
    assert _layout(features) == HUB_LAYOUT and FPS == HUB_FPS
    assert features[OBS_STATE]["names"] == features[ACTION]["names"] == MOTOR_NAMES


def test_video_recording_reads_back_through_lerobot_dataset(tmp_path):
    """Two short episodes, cameras as AV1 video by LeRobot's encoder; LeRobotDataset decodes the renders."""
    short = _short_task("short_video")
    kwargs = dict(cameras=["top"], image_height=96, image_width=128, environment_state=False, video=True)
    summary = record.record_dataset(short, tmp_path / "vid", num_episodes=2, progress=False, **kwargs)
    ds = LeRobotDataset(summary.repo_id, root=tmp_path / "vid")
    assert ds.fps == HUB_FPS and ds.num_episodes == 2 and len(ds) == 12 and summary.seeds == [0, 1]
    assert _layout(ds.meta.features) == {**HUB_LAYOUT, TOP: ("video", (96, 128, 3))}
    assert ds.meta.video_keys == [TOP] and ds.meta.features[TOP]["info"]["video.codec"] == "av1"
    assert len(list((tmp_path / "vid" / "videos" / TOP).rglob("*.mp4"))) == 1
    assert not (tmp_path / "vid" / "images").exists()
    decoded = [ds[1][TOP], ds[7][TOP]]  # frame 1 of episode 0 (seed 0) and of episode 1 (seed 1)
    for frame in decoded:
        assert frame.shape == (3, 96, 128) and frame.dtype == torch.float32
        assert 0.0 <= frame.min() and frame.max() <= 1.0
    # Lossy (crf 30), but each decoded frame is the render of its own replay's configuration: close to it
    # everywhere, and where the two scenes differ (the cube) far closer to it than to the other scene's.
    physics = aloha_scripted.load_physics(short.joint_scene, short.asset_dirs)
    rig = CameraRig(physics, ["top"], 96, 128, "fast")
    rendered = []
    for seed in (0, 1):
        aloha_scripted.set_configuration(physics, aloha_scripted.scripted_episode(short, seed).replay.qpos[1])
        rendered.append(torch.from_numpy(rig.render()["top"].copy()).permute(2, 0, 1).float() / 255)
    scenes_differ = (rendered[0] - rendered[1]).abs().amax(dim=0) > 0.2
    assert scenes_differ.sum() >= 10
    for own, frame in enumerate(decoded):
        error = [(frame - image).abs().amax(dim=0) for image in rendered]
        assert error[own].mean() < 0.01
        assert error[own][scenes_differ].mean() < 0.5 * error[1 - own][scenes_differ].mean()


def test_video_needs_a_camera(tmp_path, capsys):
    argv = ["--video", "--num-episodes", "1", "--root", str(tmp_path / "ds"), "--no-progress"]
    assert record.main(argv) == 1
    assert "give cameras" in capsys.readouterr().out
    assert list(tmp_path.iterdir()) == []


def test_cli_records_and_refuses(tmp_path, capsys):
    root = tmp_path / "cli"
    argv = ["--task", "transfer_cube", "--num-episodes", "1", "--root", str(root), "--no-progress"]
    assert record.main(argv) == 0
    out = capsys.readouterr().out
    assert "Recorded 1 transfer_cube episodes" in out and "seeds kept: 0" in out
    assert record.main(["--num-episodes", "1", "--root", str(root), "--no-progress"]) == 1
    assert "already exists" in capsys.readouterr().out


def test_unknown_camera_is_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ValueError, match="Unknown camera"):
        record.record_dataset("transfer_cube", tmp_path / "ds", cameras=["wrist"], progress=False)
    assert list(tmp_path.iterdir()) == []
