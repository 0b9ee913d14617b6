"""The env configs and gymnasium ids of this package, for ``lerobot-eval`` and ``lerobot-train``.

Importing this module registers, and loads no simulator (MuJoCo, dm_control, gym-aloha and
gymnasium-robotics are imported when an env is built; the gym ids' entry points are strings):

- ``--env.type=chronos_aloha``: the scripted ALOHA tasks of ``aloha_tasks.TASKS``
  (``--env.task=transfer_cube``, ``insertion``, ``put_back``, ``put_back_long``, ``swap``), gym id
  ``GYM_ID``, and the memory tasks also as ``ALOHA_GYM_IDS`` (capped at their episode lengths, 390, 570
  and 630 steps);
- ``--env.type=hidden_goal_maze``: the hidden-goal maze (``sim/hidden_goal_maze``), gym id
  ``HIDDEN_GOAL_MAZE_GYM_ID``, capped at 250 steps. ``--env.type=chronos_maze`` is its deprecated name.

``lerobot_chronos/__init__.py`` imports this module, and LeRobot's CLIs import ``lerobot_chronos``
through the ``lerobot_policy_chronos`` distribution (``register_third_party_plugins``), so the
choices are there in every LeRobot CLI; ``lerobot-eval`` imports ``package_name`` (this module) if a
gym id is missing. The stock ``--env.type=aloha`` is untouched.

Observations match the recorders' features (``lerobot-chronos-record``,
``lerobot-chronos-record-hidden-goal-maze``), so the same flags describe a dataset and its env::

    state only (no rendering)    --env.type=chronos_aloha --env.task=transfer_cube
    top camera, no object poses  --env.type=chronos_aloha --env.task=insertion \\
                                 --env.cameras='[top]' --env.environment_state=false \\
                                 --env.observation_height=240 --env.observation_width=320
    the maze, state only         --env.type=hidden_goal_maze
    the maze, top camera         --env.type=hidden_goal_maze --env.cameras='[top]' \\
                                 --env.observation_height=240 --env.observation_width=240
    the maze, hub format         the same and --env.environment_state=false
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_chronos.sim.aloha_tasks import get_task
from lerobot_chronos.sim.hidden_goal_maze import env as hidden_goal_maze
from lerobot_chronos.sim.memory_tasks import PUT_BACK, PUT_BACK_LONG, SWAP
from lerobot_chronos.sim.rendering import RENDER_QUALITIES
from lerobot_chronos.sim.task_types import EPISODE_LENGTH, FPS

GYM_ID = "lerobot_chronos/Aloha-v0"
ALOHA_GYM_IDS = {
    "put_back": "lerobot_chronos/AlohaPutBack-v0",
    "put_back_long": "lerobot_chronos/AlohaPutBackLong-v0",
    "swap": "lerobot_chronos/AlohaSwap-v0",
}
HIDDEN_GOAL_MAZE_GYM_ID = "lerobot_chronos/HiddenGoalMaze-v0"

# Success rate of the best policy that cannot remember the choice (origin pad / phase / goal arm):
# one of 3 origin pads, one of 2 swap layouts, one of 3 maze arms.
CHANCE_LEVELS = {"put_back": 1 / 3, "put_back_long": 1 / 3, "swap": 1 / 2, hidden_goal_maze.TASK_NAME: 1 / 3}


def _register(gym_id: str, entry_point: str, max_episode_steps: int, **kwargs) -> None:
    if gym_id not in gym.registry:
        gym.register(id=gym_id, entry_point=entry_point, max_episode_steps=max_episode_steps, kwargs=kwargs)


_register(GYM_ID, "lerobot_chronos.sim.gym_env:ChronosAlohaEnv", EPISODE_LENGTH)
for _task in (PUT_BACK, PUT_BACK_LONG, SWAP):
    _register(
        ALOHA_GYM_IDS[_task.name], "lerobot_chronos.sim.gym_env:ChronosAlohaEnv", _task.episode_length, task=_task.name
    )
_register(
    HIDDEN_GOAL_MAZE_GYM_ID,
    "lerobot_chronos.sim.hidden_goal_maze.env:HiddenGoalMazeEnv",
    hidden_goal_maze.EPISODE_LENGTH,
)


def check_sizes(config: EnvConfig) -> None:
    """Raise unless the config's observation and visualization sizes are positive."""
    for size in ("observation_height", "observation_width", "visualization_height", "visualization_width"):
        if getattr(config, size) < 1:
            raise ValueError(f"{size} must be positive, got {getattr(config, size)}.")


def observation_features(
    config: EnvConfig, action_dim: int, state_dim: int, env_state_dim: int | None
) -> tuple[dict[str, PolicyFeature], dict[str, str]]:
    """LeRobot's ``features`` and ``features_map`` of this package's envs: ``agent_pos``, ``environment_state``
    (when ``env_state_dim``) and ``pixels/<camera>`` for each of ``config.cameras``, at the observation size."""
    features = {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(state_dim,)),
    }
    features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
    if env_state_dim is not None:
        features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(env_state_dim,))
        features_map["environment_state"] = OBS_ENV_STATE
    for camera in config.cameras:
        key = f"pixels/{camera}"
        features[key] = PolicyFeature(
            type=FeatureType.VISUAL, shape=(config.observation_height, config.observation_width, 3)
        )
        features_map[key] = f"{OBS_IMAGES}.{camera}"
    return features, features_map


@EnvConfig.register_subclass("chronos_aloha")
@dataclass
class ChronosAlohaEnvConfig(EnvConfig):
    """Scripted ALOHA task in joint space, observed as the recorder records it.

    Args:
        task: a task of ``lerobot_chronos.sim.aloha_tasks.TASKS`` (``transfer_cube``, ``insertion``,
            ``put_back``, ``put_back_long``, ``swap``).
        fps: control rate; the simulation runs at 50 Hz.
        episode_length: control steps before truncation; None: the task's own length (400 for
            transfer_cube and insertion, where gym-aloha's registered 300 cuts insertion short).
        cameras: scene cameras observed as ``observation.images.<camera>``; empty: no rendering.
        environment_state: observe the object poses as ``observation.environment_state``.
        observation_height, observation_width: size of the observed images.
        render_quality: ``fast`` or ``stock``, as in the recorder (see ``sim/rendering.py``).
        visualization_height, visualization_width: size of ``render()`` frames (eval videos).
    """

    task: str | None = "transfer_cube"
    fps: int = FPS
    episode_length: int | None = None
    cameras: list[str] = field(default_factory=list)
    environment_state: bool = True
    observation_height: int = 480
    observation_width: int = 640
    render_quality: str = "fast"
    visualization_height: int = 480
    visualization_width: int = 640

    def __post_init__(self):
        task = get_task(self.task)  # raises on an unknown name
        if self.fps != FPS:
            raise ValueError(f"The ALOHA simulation runs at {FPS} Hz; fps={self.fps} is not supported.")
        if self.episode_length is not None and self.episode_length < 1:
            raise ValueError(f"episode_length must be positive, got {self.episode_length}.")
        if self.render_quality not in RENDER_QUALITIES:
            raise ValueError(
                f"render_quality must be one of {RENDER_QUALITIES}, got {self.render_quality!r}."
            )
        if len(set(self.cameras)) != len(self.cameras) or not all(self.cameras):
            raise ValueError(f"cameras must be distinct, non-empty names, got {self.cameras}.")
        check_sizes(self)
        # Derived from the fields above, so a config loaded from a checkpoint cannot keep stale keys.
        self.features, self.features_map = observation_features(
            self, action_dim=14, state_dim=14, env_state_dim=task.env_state_dim if self.environment_state else None
        )

    @property
    def max_episode_steps(self) -> int:
        return self.episode_length if self.episode_length is not None else get_task(self.task).episode_length

    @property
    def package_name(self) -> str:
        """Module whose import registers ``GYM_ID`` (LeRobot imports it if the id is missing)."""
        return __name__

    @property
    def gym_id(self) -> str:
        return GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "cameras": list(self.cameras),
            "environment_state": self.environment_state,
            "observation_height": self.observation_height,
            "observation_width": self.observation_width,
            "render_quality": self.render_quality,
            "visualization_height": self.visualization_height,
            "visualization_width": self.visualization_width,
            "render_mode": "rgb_array",
            "max_episode_steps": self.max_episode_steps,
        }


@EnvConfig.register_subclass(hidden_goal_maze.TASK_NAME)
@dataclass
class HiddenGoalMazeEnvConfig(EnvConfig):
    """The hidden-goal maze (``sim/hidden_goal_maze``), observed as ``lerobot-chronos-record-hidden-goal-maze``
    records it.

    Args:
        task: always ``hidden_goal_maze``.
        fps: control rate; PointMaze runs at 100 Hz.
        episode_length: control steps before truncation.
        goal_visible_steps: steps at the start during which the goal is observed.
        cameras: ``[]`` (state only, no rendering) or ``["top"]``.
        environment_state: observe the shown goal as ``observation.environment_state``; ``false`` (with the
            camera) observes as a ``--no-environment-state`` recording, the goal only in the images.
        observation_height, observation_width: size of the observed images (and of ``render()``
            frames when a camera is observed).
        visualization_height, visualization_width: size of ``render()`` frames without cameras.
    """

    task: str | None = hidden_goal_maze.TASK_NAME
    fps: int = hidden_goal_maze.FPS
    episode_length: int = hidden_goal_maze.EPISODE_LENGTH
    goal_visible_steps: int = hidden_goal_maze.GOAL_VISIBLE_STEPS
    cameras: list[str] = field(default_factory=list)
    environment_state: bool = True
    observation_height: int = 240
    observation_width: int = 240
    visualization_height: int = 240
    visualization_width: int = 240

    def __post_init__(self):
        if self.task != hidden_goal_maze.TASK_NAME:
            raise ValueError(f"{self.type} has one task, {hidden_goal_maze.TASK_NAME!r}; got {self.task!r}.")
        if self.fps != hidden_goal_maze.FPS:
            raise ValueError(f"PointMaze runs at {hidden_goal_maze.FPS} Hz; fps={self.fps} is not supported.")
        if self.episode_length < 1 or self.goal_visible_steps < 1:
            raise ValueError(
                f"episode_length and goal_visible_steps must be positive, got {self.episode_length} "
                f"and {self.goal_visible_steps}."
            )
        if any(camera != hidden_goal_maze.CAMERA for camera in self.cameras) or len(self.cameras) > 1:
            raise ValueError(f"cameras must be [] or [{hidden_goal_maze.CAMERA!r}], got {self.cameras}.")
        if not self.environment_state and not self.cameras:
            raise ValueError("environment_state=false observes the goal only through the camera: set cameras=[top].")
        check_sizes(self)
        # Derived from the fields above, so a config loaded from a checkpoint cannot keep stale keys.
        self.features, self.features_map = observation_features(
            self, action_dim=2, state_dim=4, env_state_dim=3 if self.environment_state else None
        )

    @property
    def package_name(self) -> str:
        """Module whose import registers ``HIDDEN_GOAL_MAZE_GYM_ID`` (LeRobot imports it if the id is missing)."""
        return __name__

    @property
    def gym_id(self) -> str:
        return HIDDEN_GOAL_MAZE_GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "cameras": list(self.cameras),
            "observation_height": self.observation_height,
            "observation_width": self.observation_width,
            "visualization_height": self.visualization_height,
            "visualization_width": self.visualization_width,
            "goal_visible_steps": self.goal_visible_steps,
            "environment_state": self.environment_state,
            "render_mode": "rgb_array",
            "max_episode_steps": self.episode_length,
        }


@EnvConfig.register_subclass("chronos_maze")
@dataclass
class ChronosMazeEnvConfig(HiddenGoalMazeEnvConfig):
    """``--env.type=chronos_maze``, the deprecated name of ``--env.type=hidden_goal_maze``: warns, else the same."""

    def __post_init__(self):
        warnings.warn(
            "--env.type=chronos_maze is deprecated; use --env.type=hidden_goal_maze.", FutureWarning, stacklevel=2
        )
        super().__post_init__()
