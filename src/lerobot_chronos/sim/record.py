"""Record scripted ALOHA demonstrations as a LeRobotDataset v3: ``lerobot-chronos-record``.

Examples::

    # state only (no rendering, about a second per episode on a 2-core CPU)
    lerobot-chronos-record --task transfer_cube --num-episodes 50 --root data/transfer_cube

    # with the top camera at 240x320, fast render quality, without object poses
    lerobot-chronos-record --task insertion --num-episodes 50 --root data/insertion_top \\
        --cameras top --image-size 240 320 --no-environment-state

    # the layout of LeRobot's hub datasets (lerobot/aloha_sim_transfer_cube_human and the like):
    # the top camera at 480x640 as AV1 video, no object poses (rendering and encoding took 31 s
    # per 400-frame episode on 2 cores of an Intel Xeon at a load average of about 2)
    lerobot-chronos-record --task transfer_cube --num-episodes 50 --root data/transfer_cube_video \\
        --cameras top --video --no-environment-state

Episodes come from ``aloha_scripted.scripted_episode``: seeds ``start_seed, start_seed + 1, ...``
are tried in order and an episode is kept only if its joint-space replay reaches the task's
maximum reward, until ``num_episodes`` are kept (or ``max_attempts`` seeds were tried, which is
an error). Seed ``s`` is the scene ``reset(seed=s)`` builds in ``--env.type=chronos_aloha`` and in
gym-aloha, so evaluate on seeds the recording did not use.

Features use the names of LeRobot's ALOHA datasets, so one training command serves both:
``observation.state`` (14,) and ``action`` (14,) float32, ``observation.images.<camera>``
(H, W, 3), plus ``observation.environment_state`` (7 x n_objects,) float32 unless
``--no-environment-state``. Images are stored as PNG (``dtype: image``, no video codec), or with
``--video`` as video (``dtype: video``) by LeRobot's own encoder at its defaults (AV1 through
pyav's libsvtav1), as the hub datasets are. Reading a video back decodes it with torchcodec, which
needs the system's FFmpeg libraries; without them LeRobot falls back to pyav by itself. The hub
datasets were rendered by gym-aloha: ``--render-quality stock`` renders as it does.
``meta/chronos_sim.json`` records how the dataset was made (task, kept and skipped seeds,
cameras, image size, render quality, versions).

Crash safety and the summary are ``dataset_writer.record_episodes``'s: ``root`` either holds a complete
dataset or does not exist; an existing ``root`` is refused unless ``--overwrite``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator, Sequence
from importlib.metadata import version
from pathlib import Path

import numpy as np
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_chronos.sim.aloha_scripted import (
    WELD_TORQUESCALE,
    Replay,
    joint_environment,
    load_physics,
    mocap_environment,
    scripted_episode,
    set_configuration,
)
from lerobot_chronos.sim.aloha_tasks import TASKS, get_task
from lerobot_chronos.sim.dataset_writer import (
    RecordSummary,
    add_recorder_arguments,
    camera_features,
    check_video,
    record_episodes,
    recorder_kwargs,
    run_recorder_cli,
)
from lerobot_chronos.sim.rendering import RENDER_QUALITIES, CameraRig, RenderQuality
from lerobot_chronos.sim.task_types import FPS, MOTOR_NAMES, AlohaTask

ROBOT_TYPE = "aloha"


def dataset_features(
    task: AlohaTask,
    cameras: Sequence[str] = (),
    image_height: int = 480,
    image_width: int = 640,
    environment_state: bool = True,
    video: bool = False,
) -> dict[str, dict]:
    """LeRobotDataset features of a recording (LeRobot's ALOHA names); images as PNG, or as video if ``video``."""
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (14,), "names": list(MOTOR_NAMES)},
        ACTION: {"dtype": "float32", "shape": (14,), "names": list(MOTOR_NAMES)},
    }
    if environment_state:
        features[OBS_ENV_STATE] = {
            "dtype": "float32",
            "shape": (task.env_state_dim,),
            "names": task.env_state_names,
        }
    return {**features, **camera_features(cameras, image_height, image_width, video)}


def record_dataset(
    task: str | AlohaTask,
    root: str | Path,
    repo_id: str | None = None,
    num_episodes: int = 50,
    start_seed: int = 0,
    max_attempts: int | None = None,
    cameras: Sequence[str] = (),
    image_height: int = 480,
    image_width: int = 640,
    render_quality: RenderQuality = "fast",
    environment_state: bool = True,
    video: bool = False,
    overwrite: bool = False,
    progress: bool = True,
) -> RecordSummary:
    """Record ``num_episodes`` successful scripted episodes of ``task`` into a new dataset at ``root``.

    Args:
        task: a name of ``aloha_tasks.TASKS``, or an ``AlohaTask``.
        root: dataset folder; must not exist unless ``overwrite``.
        repo_id: LeRobot repo id stored in the metadata; default ``local/aloha_sim_<task>_scripted``.
        num_episodes: episodes to keep.
        start_seed: first seed tried; later seeds follow consecutively.
        max_attempts: seeds tried at most (default ``2 * num_episodes``); reaching it raises.
        cameras: scene cameras to record as ``observation.images.<camera>``; none: no rendering.
        image_height, image_width: image size (at most 480 x 640, the scenes' offscreen buffer).
        render_quality: ``fast`` or ``stock`` (see ``rendering.py``).
        environment_state: record ``observation.environment_state`` (object poses).
        video: store the camera images as video (LeRobot's encoder, AV1) instead of PNG; needs ``cameras``.
        overwrite: replace an existing ``root`` once the new dataset is complete.
        progress: show a progress bar.
    """
    spec = task if isinstance(task, AlohaTask) else get_task(task)
    if render_quality not in RENDER_QUALITIES:
        raise ValueError(f"render quality must be one of {RENDER_QUALITIES}, got {render_quality!r}.")
    cameras = list(cameras)
    check_video(video, cameras)
    render = _image_renderer(spec, cameras, image_height, image_width, render_quality) if cameras else None
    mocap_env, joint_env = mocap_environment(spec), joint_environment(spec)

    def episode_frames(seed: int) -> Iterator[dict] | None:
        episode = scripted_episode(spec, seed, mocap_env=mocap_env, joint_env=joint_env)
        return _frames(spec, episode.replay, render, environment_state) if episode.success else None

    def sidecar(kept: list[int], failed: list[int]) -> dict:
        return {
            "task": spec.name,
            "description": spec.description,
            "seeds": kept,
            "failed_seeds": failed,
            "episode_length": spec.episode_length,
            "fps": FPS,
            "cameras": cameras,
            "image_height": image_height if cameras else None,
            "image_width": image_width if cameras else None,
            "render_quality": render_quality if cameras else None,
            "environment_state": environment_state,
            "sensor_resolution": spec.sensor_resolution._asdict() if spec.sensor_resolution else None,
            "weld_torquescale": WELD_TORQUESCALE,
            "versions": {name: version(name) for name in ("lerobot", "gym-aloha", "mujoco", "dm-control")},
        }

    return record_episodes(
        spec.name,
        root,
        repo_id or f"local/aloha_sim_{spec.name}_scripted",
        FPS,
        dataset_features(spec, cameras, image_height, image_width, environment_state, video),
        ROBOT_TYPE,
        episode_frames,
        sidecar,
        num_episodes=num_episodes,
        start_seed=start_seed,
        max_attempts=max_attempts,
        overwrite=overwrite,
        progress=progress,
    )


def _image_renderer(
    spec: AlohaTask, cameras: list[str], height: int, width: int, quality: RenderQuality
) -> Callable[[np.ndarray], dict[str, np.ndarray]]:
    """qpos -> {camera: image}. Images are rendered after a successful replay, from its configurations."""
    physics = load_physics(spec.joint_scene, spec.asset_dirs)
    rig = CameraRig(physics, cameras, height, width, quality)

    def render(qpos: np.ndarray) -> dict[str, np.ndarray]:
        set_configuration(physics, qpos)
        return rig.render()

    return render


def _frames(
    spec: AlohaTask,
    replay: Replay,
    render: Callable[[np.ndarray], dict[str, np.ndarray]] | None,
    environment_state: bool,
) -> Iterator[dict]:
    """The frames of one replayed episode; ``render(qpos)`` gives their images, or is None for state only."""
    for t in range(len(replay.actions)):
        frame = {
            OBS_STATE: replay.states[t].astype(np.float32),
            ACTION: replay.actions[t].astype(np.float32),
            "task": spec.description,
        }
        if environment_state:
            frame[OBS_ENV_STATE] = replay.env_states[t].astype(np.float32)
        if render is not None:
            for camera, image in render(replay.qpos[t]).items():
                frame[f"{OBS_IMAGES}.{camera}"] = image
        yield frame


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lerobot-chronos-record",
        description=(
            "Record scripted ALOHA demonstrations (ACT's recipe: end-effector waypoints replayed in joint "
            "space, failed replays skipped) as a LeRobotDataset v3. Headless rendering uses MUJOCO_GL=egl "
            "unless MUJOCO_GL is set."
        ),
    )
    parser.add_argument("--task", choices=sorted(TASKS), default="transfer_cube", help="default: transfer_cube")
    add_recorder_arguments(parser, "repo id in the metadata (default: local/aloha_sim_<task>_scripted)", (480, 640))
    parser.add_argument("--render-quality", choices=RENDER_QUALITIES, default="fast", help="default: fast")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_recorder_cli(
        "lerobot-chronos-record",
        args.root,
        lambda: record_dataset(task=args.task, render_quality=args.render_quality, **recorder_kwargs(args)),
    )


if __name__ == "__main__":
    sys.exit(main())
