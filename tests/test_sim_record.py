"""The recorder: a LeRobotDataset v3 that round-trips, crash safety, the CLI."""

import dataclasses
import json

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
import pyarrow.parquet as pq

from lerobot_chronos.sim import aloha_scripted, dataset_writer, record
from lerobot_chronos.sim.aloha_tasks import MOTOR_NAMES, TRANSFER_CUBE, stateless
from lerobot_chronos.sim.rendering import CameraRig

T = TRANSFER_CUBE.episode_length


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
    # A short task that always succeeds keeps this test cheap; the images are what is checked.
    short = dataclasses.replace(
        TRANSFER_CUBE, name="short", episode_length=6, make_reward=stateless(lambda physics: 4.0)
    )
    kwargs = dict(num_episodes=1, cameras=["top"], image_height=48, image_width=64, progress=False)
    summary = record.record_dataset(short, tmp_path / "img", **kwargs)
    ds = LeRobotDataset(summary.repo_id, root=tmp_path / "img")
    key = "observation.images.top"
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
