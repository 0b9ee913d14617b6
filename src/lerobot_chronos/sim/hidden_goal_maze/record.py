"""Record scripted hidden-goal maze episodes as a LeRobotDataset v3: ``lerobot-chronos-record-hidden-goal-maze``.

Examples::

    # state only (no rendering)
    lerobot-chronos-record-hidden-goal-maze --num-episodes 50 --root data/hidden_goal_maze

    # with the top camera at 240x240
    lerobot-chronos-record-hidden-goal-maze --num-episodes 50 --root data/hidden_goal_maze_top --cameras top

    # the hub format: the camera as AV1 video and the ball, no goal (seen only in the first frames' images)
    lerobot-chronos-record-hidden-goal-maze --num-episodes 50 --root data/hidden_goal_maze_video \
        --cameras top --video --no-environment-state

Seeds ``start_seed, start_seed + 1, ...`` are tried in order and an expert episode is kept if it
reaches the goal. Episodes end at success, so their lengths differ. Features:
``observation.state`` (x, y, vx, vy), ``observation.environment_state`` (goal x, goal y, shown) unless
``--no-environment-state``, ``action`` (force x, force y), float32, and ``observation.images.top`` with
``--cameras top``, as PNG or with ``--video`` as video (LeRobot's encoder, AV1).
Crash safety, ``meta/chronos_sim.json`` and the summary are ``dataset_writer.record_episodes``'s.
``lerobot-chronos-record-maze`` is a deprecated name of this command.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Iterator, Sequence
from importlib.metadata import version
from pathlib import Path

import numpy as np
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_chronos.sim.dataset_writer import (
    RecordSummary,
    add_recorder_arguments,
    camera_features,
    check_video,
    record_episodes,
    recorder_kwargs,
    run_recorder_cli,
)
from lerobot_chronos.sim.hidden_goal_maze.env import (
    CAMERA,
    EPISODE_LENGTH,
    FPS,
    TASK_DESCRIPTION,
    TASK_NAME,
    HiddenGoalMazeEnv,
)
from lerobot_chronos.sim.hidden_goal_maze.expert import HiddenGoalMazeEpisode, expert_episode

PROG = "lerobot-chronos-record-hidden-goal-maze"
DEFAULT_REPO_ID = "local/hidden_goal_maze_scripted"
STATE_NAMES = ["x", "y", "vx", "vy"]
ENV_STATE_NAMES = ["goal_x", "goal_y", "goal_visible"]
ACTION_NAMES = ["force_x", "force_y"]


def dataset_features(
    cameras: Sequence[str] = (),
    image_height: int = 240,
    image_width: int = 240,
    environment_state: bool = True,
    video: bool = False,
) -> dict[str, dict]:
    """LeRobotDataset features of a recording; images as PNG, or as video if ``video``."""
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (4,), "names": list(STATE_NAMES)},
        ACTION: {"dtype": "float32", "shape": (2,), "names": list(ACTION_NAMES)},
    }
    if environment_state:
        features[OBS_ENV_STATE] = {"dtype": "float32", "shape": (3,), "names": list(ENV_STATE_NAMES)}
    return {**features, **camera_features(cameras, image_height, image_width, video)}


def record_dataset(
    root: str | Path,
    repo_id: str | None = None,
    num_episodes: int = 50,
    start_seed: int = 0,
    max_attempts: int | None = None,
    cameras: Sequence[str] = (),
    image_height: int = 240,
    image_width: int = 240,
    environment_state: bool = True,
    video: bool = False,
    overwrite: bool = False,
    progress: bool = True,
) -> RecordSummary:
    """Record ``num_episodes`` successful expert episodes (seeds from ``start_seed``) into a new dataset at ``root``.

    Episodes end at success, so their lengths differ. ``repo_id`` defaults to ``DEFAULT_REPO_ID``.
    ``environment_state``: record the shown goal; ``video``: the camera as video (needs ``cameras``).
    """
    check_video(video, cameras)
    env = HiddenGoalMazeEnv(cameras=cameras, observation_height=image_height, observation_width=image_width)

    def episode_frames(seed: int) -> Iterator[dict] | None:
        episode = expert_episode(seed, env)
        return _frames(episode, environment_state) if episode.success else None

    def sidecar(kept: list[int], failed: list[int]) -> dict:
        return {
            "task": TASK_NAME,
            "description": TASK_DESCRIPTION,
            "seeds": kept,
            "failed_seeds": failed,
            "max_episode_length": EPISODE_LENGTH,
            "goal_visible_steps": env.goal_visible_steps,
            "fps": FPS,
            "cameras": list(cameras),
            "image_height": image_height if cameras else None,
            "image_width": image_width if cameras else None,
            "environment_state": environment_state,
            "versions": {name: version(name) for name in ("lerobot", "gymnasium-robotics", "mujoco")},
        }

    try:
        return record_episodes(
            TASK_NAME,
            root,
            repo_id or DEFAULT_REPO_ID,
            FPS,
            dataset_features(cameras, image_height, image_width, environment_state, video),
            "point_maze",
            episode_frames,
            sidecar,
            num_episodes=num_episodes,
            start_seed=start_seed,
            max_attempts=max_attempts,
            overwrite=overwrite,
            progress=progress,
        )
    finally:
        env.close()


def _frames(episode: HiddenGoalMazeEpisode, environment_state: bool) -> Iterator[dict]:
    for t in range(len(episode.actions)):
        frame = {
            OBS_STATE: episode.states[t].astype(np.float32),
            ACTION: episode.actions[t].astype(np.float32),
            "task": TASK_DESCRIPTION,
        }
        if environment_state:
            frame[OBS_ENV_STATE] = episode.env_states[t].astype(np.float32)
        if episode.images is not None:
            frame[f"{OBS_IMAGES}.{CAMERA}"] = episode.images[t]
        yield frame


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Record scripted hidden-goal maze episodes as a LeRobotDataset v3."
    )
    add_recorder_arguments(parser, f"repo id in the metadata (default: {DEFAULT_REPO_ID})", (240, 240))
    args = parser.parse_args(argv)
    return run_recorder_cli(PROG, args.root, lambda: record_dataset(**recorder_kwargs(args)))


def deprecated_main(argv: Sequence[str] | None = None) -> int:
    """``lerobot-chronos-record-maze``, the former name of this command: warns, then runs ``main``."""
    warnings.warn(f"lerobot-chronos-record-maze is deprecated; use {PROG}.", FutureWarning, stacklevel=2)
    return main(argv)


if __name__ == "__main__":
    sys.exit(main())
