"""The scripted expert of the hidden-goal maze, and its rollouts.

``HiddenGoalMazeExpert`` knows the true goal: a PD law on the ball's position steers it to the
junction, then into the goal's arm. ``expert_episode`` rolls it out; from the scene of any seed the
expert steers to the goal from step 131-140, reaches it in 179-195, and succeeded on 200/200 seeds
(0-199, ``expert_episode(seed).success``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from lerobot_chronos.sim.hidden_goal_maze.env import CAMERA, EPISODE_LENGTH, HiddenGoalMazeEnv


class HiddenGoalMazeExpert:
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


class HiddenGoalMazeEpisode(NamedTuple):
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
) -> HiddenGoalMazeEpisode:
    """Roll out ``HiddenGoalMazeExpert`` from the scene of ``seed`` (goal arm forced if ``goal`` is given).

    The episode ends at success, in a wrong arm, or after ``max_steps``.
    """
    env = env if env is not None else HiddenGoalMazeEnv()
    observation, _ = env.reset(seed=seed, options={"goal": goal})
    expert = HiddenGoalMazeExpert(env.junction_xy, env.goal)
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
    return HiddenGoalMazeEpisode(
        seed=seed,
        goal=env.goal_arm,
        states=np.stack(states),
        env_states=np.stack(env_states),
        actions=np.stack(actions),
        images=images or None,
        switch_step=switch_step,
        success=bool(success),
    )

