"""Hidden-goal PointMaze: the goal is shown for the first steps only, then must be remembered.

A gymnasium-robotics PointMaze (a force-driven ball, 100 Hz) on a cross-shaped maze: the ball
starts at the bottom of a corridor that ends in a junction with three arms, left, up and right.
One arm's end is the goal. For the first ``GOAL_VISIBLE_STEPS`` steps the observation shows it;
afterwards it is zeroed (and its marker is hidden in rendered images). Leaving the junction into
a wrong arm ends the episode as a failure, so the choice is made once. Chance level of the
remembered choice: 1/3.

The scripted expert (``HiddenGoalExpert``) knows the true goal: it steers to the junction, then
to the goal, with a PD law on the ball's position. Its actions do not depend on the goal until
the ball reaches the junction, 120-130 steps after the goal was hidden: there, episodes with
different goals have identical observations and different expert actions (memory-dependent by
construction; ``tests/test_memory_tasks.py`` checks it). Entering a wrong arm ends the episode.

Observations (LeRobot's names after ``preprocess_observation``):

- ``agent_pos`` -> ``observation.state``: the ball's (x, y, vx, vy);
- ``environment_state`` -> ``observation.environment_state``: (goal x, goal y, 1) while the goal is
  shown, (0, 0, 0) afterwards; no goal lies at the origin;
- ``pixels`` {"top": (H, W, 3) uint8} -> ``observation.images.top``, only if asked for.

Actions: the force on the ball, (2,) in [-1, 1].

Episodes are at most ``EPISODE_LENGTH`` steps; the expert steers to the goal from step 131-140,
reaches it in 179-195, and succeeded on 200/200 seeds (0-199, ``expert_episode(seed).success``).
``record_dataset`` (``lerobot-chronos-record-maze``) writes expert episodes as a LeRobotDataset,
with the crash safety of ``dataset_writer.py``; ``--env.type=chronos_maze`` evaluates a policy with
``lerobot-eval`` (``memory_envs.py``). Needs ``gymnasium-robotics``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
from collections.abc import Iterator, Sequence
from importlib.metadata import version
from pathlib import Path
from typing import NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_chronos.sim.dataset_writer import (
    RecordSummary,
    add_recorder_arguments,
    record_episodes,
    recorder_kwargs,
    run_recorder_cli,
)

# The corridor is long enough that the ball reaches the junction more than 100 steps after the
# goal was hidden: ACT's default chunk (100 actions, planned while the goal is shown) cannot cover
# the choice, so the chunk that does is planned from an observation without the goal.
CORRIDOR_CELLS = 6
# The maze: 1 wall, 0 free; rows from the top (+y), columns from the left (-x), 1 m cells.
MAZE_MAP = [
    [1, 1, 1, 1, 1, 1, 1],
    [1, 1, 1, 0, 1, 1, 1],
    [1, 1, 1, 0, 1, 1, 1],
    [1, 0, 0, 0, 0, 0, 1],
    *[[1, 1, 1, 0, 1, 1, 1] for _ in range(CORRIDOR_CELLS)],
    [1, 1, 1, 1, 1, 1, 1],
]
START_CELL = (3 + CORRIDOR_CELLS, 3)
JUNCTION_CELL = (3, 3)
GOAL_CELLS = ((3, 1), (1, 3), (3, 5))  # left, up, right
ARM_CELLS = (((3, 1), (3, 2)), ((1, 3), (2, 3)), ((3, 4), (3, 5)))  # each arm beyond the junction
GOAL_NAMES = ("left", "up", "right")
GOAL_RADIUS = 0.45  # PointMaze's success distance
GOAL_VISIBLE_STEPS = 10
EPISODE_LENGTH = 250
FPS = 100  # PointMaze's control rate (timestep 0.01 s, one physics step per control step)
STATE_NAMES = ["x", "y", "vx", "vy"]
ENV_STATE_NAMES = ["goal_x", "goal_y", "goal_visible"]
ACTION_NAMES = ["force_x", "force_y"]
TASK_DESCRIPTION = "Go to the end of the maze arm that was shown as the goal at the start."
CAMERA = "top"
DEFAULT_REPO_ID = "local/point_maze_hidden_goal_scripted"


def _point_maze_env_class():
    """gymnasium-robotics' PointMazeEnv, imported quietly (its import prints a notice about Adroit envs)."""
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            from gymnasium_robotics.envs.maze.point_maze import PointMazeEnv
    except ImportError as err:
        raise ImportError(
            "The hidden-goal maze needs gymnasium-robotics: pip install 'gymnasium-robotics>=1.4'."
        ) from err
    return PointMazeEnv


def goal_index(seed: int) -> int:
    """The goal arm of episode ``seed``."""
    return int(np.random.default_rng(seed).integers(len(GOAL_CELLS)))


class HiddenGoalMazeEnv(gym.Env):
    """PointMaze whose goal is observed for ``goal_visible_steps`` steps, then zeroed.

    ``reset(seed=s)`` draws the goal arm from ``s`` (``goal_index``) and the start and goal noise
    from PointMaze's generator seeded with ``s``; ``options={"goal": i}`` forces the arm and keeps
    the noise. Terminates on success (``info["is_success"]``) or in a wrong arm.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}

    def __init__(
        self,
        cameras: Sequence[str] = (),
        observation_height: int = 240,
        observation_width: int = 240,
        visualization_height: int = 240,
        visualization_width: int = 240,
        goal_visible_steps: int = GOAL_VISIBLE_STEPS,
        render_mode: str = "rgb_array",
    ):
        super().__init__()
        if render_mode != "rgb_array":
            raise ValueError(f"Only render_mode='rgb_array' is supported, got {render_mode!r}.")
        if any(camera != CAMERA for camera in cameras):
            raise ValueError(f"The maze has one camera, {CAMERA!r}; got {list(cameras)}.")
        if goal_visible_steps < 1:
            raise ValueError(f"goal_visible_steps must be at least 1, got {goal_visible_steps}.")
        self.cameras = list(cameras)
        self.goal_visible_steps = goal_visible_steps
        self.render_mode = render_mode
        self.task = "hidden_goal_maze"
        self.task_description = TASK_DESCRIPTION
        # One renderer serves the observed images and render(), so they share a size.
        size = (observation_height, observation_width) if self.cameras else (visualization_height, visualization_width)
        self._maze_env = _point_maze_env_class()(
            maze_map=MAZE_MAP,
            continuing_task=False,
            render_mode="rgb_array",
            height=size[0],
            width=size[1],
        )
        # Look straight down on the whole maze (PointMaze's default view is oblique).
        self._maze_env.point_env.mujoco_renderer.default_cam_config = {
            "distance": 14.0,
            "elevation": -90.0,
            "azimuth": 90.0,
            "lookat": np.zeros(3),
        }
        maze = self._maze_env.maze
        self.goal_cells_xy = np.stack([maze.cell_rowcol_to_xy(np.array(cell)) for cell in GOAL_CELLS])
        self.junction_xy = maze.cell_rowcol_to_xy(np.array(JUNCTION_CELL))
        model = self._maze_env.point_env.model
        self._target_site = self._maze_env.target_site_id
        self._target_rgba = model.site_rgba[self._target_site].copy()

        observation = {
            "agent_pos": spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64),
            "environment_state": spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float64),
        }
        if self.cameras:
            image = spaces.Box(0, 255, shape=(observation_height, observation_width, 3), dtype=np.uint8)
            observation["pixels"] = spaces.Dict({CAMERA: image})
        self.observation_space = spaces.Dict(observation)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.goal = np.zeros(2)
        self.goal_arm = 0
        self._t = 0
        self._ball = np.zeros(4)

    # The goal is observed while ``_t < goal_visible_steps``, ``_t`` counting the steps taken.
    @property
    def goal_visible(self) -> bool:
        return self._t < self.goal_visible_steps

    def _observation(self) -> dict:
        shown = np.r_[self.goal, 1.0] if self.goal_visible else np.zeros(3)
        observation = {"agent_pos": self._ball.copy(), "environment_state": shown}
        if self.cameras:
            observation["pixels"] = {CAMERA: self._render_frame()}
        return observation

    def _render_frame(self) -> np.ndarray:
        model = self._maze_env.point_env.model
        model.site_rgba[self._target_site] = self._target_rgba if self.goal_visible else 0.0
        return np.ascontiguousarray(self._maze_env.render())

    def reset(self, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        scene_seed = seed if seed is not None else int(self.np_random.integers(2**31 - 1))
        arm = goal_index(scene_seed) if not options or options.get("goal") is None else int(options["goal"])
        if not 0 <= arm < len(GOAL_CELLS):
            raise ValueError(f"goal must be one of 0..{len(GOAL_CELLS) - 1} ({GOAL_NAMES}), got {arm}.")
        observation, _ = self._maze_env.reset(
            seed=scene_seed,
            options={"goal_cell": np.array(GOAL_CELLS[arm]), "reset_cell": np.array(START_CELL)},
        )
        self.goal_arm = arm
        self.goal = observation["desired_goal"].copy()
        self._ball = observation["observation"].copy()
        self._t = 0
        return self._observation(), {"is_success": False}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (2,):
            raise ValueError(f"Expected a (2,) force, got shape {action.shape}.")
        observation, _, _, _, _ = self._maze_env.step(action)
        self._ball = observation["observation"].copy()
        self._t += 1
        success = bool(np.linalg.norm(self._ball[:2] - self.goal) <= GOAL_RADIUS)
        arm = self.current_arm()
        wrong = arm is not None and arm != self.goal_arm
        return self._observation(), float(success), success or wrong, False, {"is_success": success}

    def current_arm(self) -> int | None:
        """The arm the ball is in (an index of ``GOAL_CELLS``), or None outside the arms."""
        cell = tuple(self._maze_env.maze.cell_xy_to_rowcol(self._ball[:2]))
        return next((i for i, arm in enumerate(ARM_CELLS) if cell in arm), None)

    def render(self) -> np.ndarray:
        return self._render_frame()

    def close(self):
        self._maze_env.close()


class HiddenGoalExpert:
    """Scripted expert that knows the goal: PD steering to the junction, then to the goal.

    ``expert(ball)`` maps the ball's (x, y, vx, vy) to a force; it switches from the junction to
    the goal once within ``switch_radius`` of the junction's centre.
    """

    def __init__(
        self, junction: np.ndarray, goal: np.ndarray, kp: float = 2.0, kd: float = 0.6, switch_radius: float = 0.3
    ):
        self.waypoints = [np.asarray(junction, dtype=np.float64), np.asarray(goal, dtype=np.float64)]
        self.kp, self.kd, self.switch_radius = kp, kd, switch_radius
        self.stage = 0

    def __call__(self, ball: np.ndarray) -> np.ndarray:
        position, velocity = ball[:2], ball[2:]
        if self.stage == 0 and np.linalg.norm(self.waypoints[0] - position) < self.switch_radius:
            self.stage = 1
        return np.clip(self.kp * (self.waypoints[self.stage] - position) - self.kd * velocity, -1.0, 1.0)


class MazeEpisode(NamedTuple):
    """One expert episode, a row per frame: the observation before step t and the action at t."""

    seed: int
    goal: int
    states: np.ndarray  # (T, 4)
    env_states: np.ndarray  # (T, 3)
    actions: np.ndarray  # (T, 2)
    images: list[np.ndarray] | None  # T top-camera frames, if the env has the camera
    switch_step: int  # first step at which the expert steers to the goal
    success: bool


def expert_episode(
    seed: int, env: HiddenGoalMazeEnv | None = None, goal: int | None = None, max_steps: int = EPISODE_LENGTH
) -> MazeEpisode:
    """Roll out ``HiddenGoalExpert`` from the scene of ``seed`` (goal arm forced if ``goal`` is given).

    The episode ends at success, in a wrong arm, or after ``max_steps``.
    """
    env = env if env is not None else HiddenGoalMazeEnv()
    observation, _ = env.reset(seed=seed, options={"goal": goal})
    expert = HiddenGoalExpert(env.junction_xy, env.goal)
    states, env_states, actions, images = [], [], [], []
    switch_step, success = -1, False
    for t in range(max_steps):
        action = expert(observation["agent_pos"])
        if expert.stage == 1 and switch_step < 0:
            switch_step = t
        states.append(observation["agent_pos"])
        env_states.append(observation["environment_state"])
        actions.append(action)
        if "pixels" in observation:
            images.append(observation["pixels"][CAMERA])
        observation, _, terminated, _, info = env.step(action)
        success = info["is_success"]
        if terminated:
            break
    return MazeEpisode(
        seed=seed,
        goal=env.goal_arm,
        states=np.stack(states),
        env_states=np.stack(env_states),
        actions=np.stack(actions),
        images=images or None,
        switch_step=switch_step,
        success=bool(success),
    )


# ---------------------------------------------------------------------------------------------
# Recording, with the crash safety and summary of lerobot-chronos-record (dataset_writer.py).


def dataset_features(cameras: Sequence[str] = (), image_height: int = 240, image_width: int = 240) -> dict[str, dict]:
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (4,), "names": list(STATE_NAMES)},
        OBS_ENV_STATE: {"dtype": "float32", "shape": (3,), "names": list(ENV_STATE_NAMES)},
        ACTION: {"dtype": "float32", "shape": (2,), "names": list(ACTION_NAMES)},
    }
    for camera in cameras:
        features[f"{OBS_IMAGES}.{camera}"] = {
            "dtype": "image",
            "shape": (image_height, image_width, 3),
            "names": ["height", "width", "channel"],
        }
    return features


def record_dataset(
    root: str | Path,
    repo_id: str | None = None,
    num_episodes: int = 50,
    start_seed: int = 0,
    max_attempts: int | None = None,
    cameras: Sequence[str] = (),
    image_height: int = 240,
    image_width: int = 240,
    overwrite: bool = False,
    progress: bool = True,
) -> RecordSummary:
    """Record ``num_episodes`` successful expert episodes (seeds from ``start_seed``) into a new dataset at ``root``.

    Episodes end at success, so their lengths differ. ``repo_id`` defaults to ``DEFAULT_REPO_ID``.
    """
    env = HiddenGoalMazeEnv(cameras=cameras, observation_height=image_height, observation_width=image_width)

    def episode_frames(seed: int) -> Iterator[dict] | None:
        episode = expert_episode(seed, env)
        return _frames(episode) if episode.success else None

    def sidecar(kept: list[int], failed: list[int]) -> dict:
        return {
            "task": "hidden_goal_maze",
            "description": TASK_DESCRIPTION,
            "seeds": kept,
            "failed_seeds": failed,
            "max_episode_length": EPISODE_LENGTH,
            "goal_visible_steps": env.goal_visible_steps,
            "fps": FPS,
            "cameras": list(cameras),
            "image_height": image_height if cameras else None,
            "image_width": image_width if cameras else None,
            "versions": {name: version(name) for name in ("lerobot", "gymnasium-robotics", "mujoco")},
        }

    try:
        return record_episodes(
            "hidden_goal_maze",
            root,
            repo_id or DEFAULT_REPO_ID,
            FPS,
            dataset_features(cameras, image_height, image_width),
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


def _frames(episode: MazeEpisode) -> Iterator[dict]:
    for t in range(len(episode.actions)):
        frame = {
            OBS_STATE: episode.states[t].astype(np.float32),
            OBS_ENV_STATE: episode.env_states[t].astype(np.float32),
            ACTION: episode.actions[t].astype(np.float32),
            "task": TASK_DESCRIPTION,
        }
        if episode.images is not None:
            frame[f"{OBS_IMAGES}.{CAMERA}"] = episode.images[t]
        yield frame


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="lerobot-chronos-record-maze",
        description="Record scripted hidden-goal PointMaze episodes as a LeRobotDataset v3.",
    )
    add_recorder_arguments(parser, f"repo id in the metadata (default: {DEFAULT_REPO_ID})", (240, 240))
    args = parser.parse_args(argv)
    return run_recorder_cli("lerobot-chronos-record-maze", args.root, lambda: record_dataset(**recorder_kwargs(args)))


if __name__ == "__main__":
    sys.exit(main())
