"""Gymnasium ids and ``lerobot-eval`` env configs of the memory-dependent tasks.

Importing this module registers (and loads no simulator):

- ``lerobot_chronos/AlohaPutBack-v0`` and ``lerobot_chronos/AlohaSwap-v0``: ``gym_env.ChronosAlohaEnv``
  on the tasks of ``memory_tasks``, capped at their episode lengths (300 and 400 steps). With
  ``lerobot-eval`` use the ALOHA env config: ``--env.type=chronos_aloha --env.task=put_back``
  (or ``swap``); its other flags (cameras, ``environment_state``, sizes) apply unchanged;
- ``lerobot_chronos/HiddenGoalPointMaze-v0``: ``hidden_goal.HiddenGoalMazeEnv``, capped at 250 steps,
  and its env config ``--env.type=chronos_maze``::

      state only (no rendering)   --env.type=chronos_maze
      top camera                  --env.type=chronos_maze --env.cameras='[top]' \\
                                  --env.observation_height=240 --env.observation_width=240
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
from lerobot.envs.configs import EnvConfig

from lerobot_chronos.sim import hidden_goal
from lerobot_chronos.sim.env_configs import check_sizes, observation_features
from lerobot_chronos.sim.memory_tasks import PUT_BACK, SWAP

# Success rate of the best policy that cannot remember the choice (origin pad / phase / goal arm):
# one of 3 origin pads, one of 2 swap layouts, one of 3 maze arms.
CHANCE_LEVELS = {"put_back": 1 / 3, "swap": 1 / 2, "hidden_goal_maze": 1 / 3}

ALOHA_GYM_IDS = {"put_back": "lerobot_chronos/AlohaPutBack-v0", "swap": "lerobot_chronos/AlohaSwap-v0"}
MAZE_GYM_ID = "lerobot_chronos/HiddenGoalPointMaze-v0"

for _task in (PUT_BACK, SWAP):
    if ALOHA_GYM_IDS[_task.name] not in gym.registry:
        gym.register(
            id=ALOHA_GYM_IDS[_task.name],
            entry_point="lerobot_chronos.sim.gym_env:ChronosAlohaEnv",
            kwargs={"task": _task.name},
            max_episode_steps=_task.episode_length,
        )
if MAZE_GYM_ID not in gym.registry:
    gym.register(
        id=MAZE_GYM_ID,
        entry_point="lerobot_chronos.sim.hidden_goal:HiddenGoalMazeEnv",
        max_episode_steps=hidden_goal.EPISODE_LENGTH,
    )


@EnvConfig.register_subclass("chronos_maze")
@dataclass
class ChronosMazeEnvConfig(EnvConfig):
    """The hidden-goal PointMaze (``hidden_goal.py``), observed as ``lerobot-chronos-record-maze`` records it.

    Args:
        task: always ``hidden_goal_maze``.
        fps: control rate; PointMaze runs at 100 Hz.
        episode_length: control steps before truncation.
        goal_visible_steps: steps at the start during which the goal is observed.
        cameras: ``[]`` (state only, no rendering) or ``["top"]``.
        observation_height, observation_width: size of the observed images (and of ``render()``
            frames when a camera is observed).
        visualization_height, visualization_width: size of ``render()`` frames without cameras.
    """

    task: str | None = "hidden_goal_maze"
    fps: int = hidden_goal.FPS
    episode_length: int = hidden_goal.EPISODE_LENGTH
    goal_visible_steps: int = hidden_goal.GOAL_VISIBLE_STEPS
    cameras: list[str] = field(default_factory=list)
    observation_height: int = 240
    observation_width: int = 240
    visualization_height: int = 240
    visualization_width: int = 240

    def __post_init__(self):
        if self.task != "hidden_goal_maze":
            raise ValueError(f"chronos_maze has one task, 'hidden_goal_maze'; got {self.task!r}.")
        if self.fps != hidden_goal.FPS:
            raise ValueError(f"PointMaze runs at {hidden_goal.FPS} Hz; fps={self.fps} is not supported.")
        if self.episode_length < 1 or self.goal_visible_steps < 1:
            raise ValueError(
                f"episode_length and goal_visible_steps must be positive, got {self.episode_length} "
                f"and {self.goal_visible_steps}."
            )
        if any(camera != hidden_goal.CAMERA for camera in self.cameras) or len(self.cameras) > 1:
            raise ValueError(f"cameras must be [] or [{hidden_goal.CAMERA!r}], got {self.cameras}.")
        check_sizes(self)
        # Derived from the fields above, so a config loaded from a checkpoint cannot keep stale keys.
        self.features, self.features_map = observation_features(self, action_dim=2, state_dim=4, env_state_dim=3)

    @property
    def package_name(self) -> str:
        """Module whose import registers ``MAZE_GYM_ID`` (LeRobot imports it if the id is missing)."""
        return __name__

    @property
    def gym_id(self) -> str:
        return MAZE_GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "cameras": list(self.cameras),
            "observation_height": self.observation_height,
            "observation_width": self.observation_width,
            "visualization_height": self.visualization_height,
            "visualization_width": self.visualization_width,
            "goal_visible_steps": self.goal_visible_steps,
            "render_mode": "rgb_array",
            "max_episode_steps": self.episode_length,
        }
