"""``HiddenGoalMazeEnv``: PointMaze on a cross-shaped maze whose goal is observed for the first steps only.

Observations (LeRobot's names after ``preprocess_observation``):

- ``agent_pos`` -> ``observation.state``: the ball's (x, y, vx, vy);
- ``environment_state`` -> ``observation.environment_state``: (goal x, goal y, 1) while the goal is
  shown, (0, 0, 0) afterwards; no goal lies at the origin; not observed with ``environment_state=False``
  (the hub format: the camera, whose goal marker is hidden at the same step, and the ball);
- ``pixels`` {"top": (H, W, 3) uint8} -> ``observation.images.top``, only if asked for.

Actions: the force on the ball, (2,) in [-1, 1]. Episodes are at most ``EPISODE_LENGTH`` steps; they
terminate at success or in a wrong arm. Importing this module loads no simulator: gymnasium-robotics
(and MuJoCo with it) is imported when an env is built.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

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
TASK_NAME = "hidden_goal_maze"
TASK_DESCRIPTION = "Go to the end of the maze arm that was shown as the goal at the start."
CAMERA = "top"


def _point_maze_env_class():
    """gymnasium-robotics' PointMazeEnv, imported quietly (its import prints a notice about Adroit envs)."""
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            from gymnasium_robotics.envs.maze.point_maze import PointMazeEnv
    except ImportError as err:
        raise ImportError(
            "The hidden_goal_maze env needs gymnasium-robotics: pip install 'gymnasium-robotics>=1.4'."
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
        environment_state: bool = True,
        render_mode: str = "rgb_array",
    ):
        super().__init__()
        if render_mode != "rgb_array":
            raise ValueError(f"Only render_mode='rgb_array' is supported, got {render_mode!r}.")
        if any(camera != CAMERA for camera in cameras):
            raise ValueError(f"The maze has one camera, {CAMERA!r}; got {list(cameras)}.")
        if goal_visible_steps < 1:
            raise ValueError(f"goal_visible_steps must be at least 1, got {goal_visible_steps}.")
        if not environment_state and not cameras:
            raise ValueError("Without environment_state the goal is only seen through the camera: give cameras=['top'].")
        self.cameras = list(cameras)
        self.goal_visible_steps = goal_visible_steps
        self.environment_state = environment_state
        self.render_mode = render_mode
        self.task = TASK_NAME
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

        observation = {"agent_pos": spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64)}
        if environment_state:
            observation["environment_state"] = spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float64)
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
        observation = {"agent_pos": self._ball.copy()}
        if self.environment_state:
            observation["environment_state"] = np.r_[self.goal, 1.0] if self.goal_visible else np.zeros(3)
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

