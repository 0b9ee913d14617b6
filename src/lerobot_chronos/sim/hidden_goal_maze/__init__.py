"""The hidden-goal maze (``hidden_goal_maze``): the goal is shown for the first steps only, then must be remembered.

A gymnasium-robotics PointMaze (a force-driven ball, 100 Hz) on a cross-shaped maze: the ball
starts at the bottom of a corridor that ends in a junction with three arms, left, up and right.
One arm's end is the goal. For the first ``GOAL_VISIBLE_STEPS`` steps the observation shows it;
afterwards it is zeroed (and its marker is hidden in rendered images). Leaving the junction into
a wrong arm ends the episode as a failure, so the choice is made once. Chance level of the
remembered choice: 1/3.

- ``env``: ``HiddenGoalMazeEnv``, the gymnasium env (its observations, actions and episodes);
  ``--env.type=hidden_goal_maze`` evaluates a policy on it with ``lerobot-eval`` (``sim/env_configs.py``).
- ``expert``: the scripted expert ``HiddenGoalMazeExpert`` and its rollouts, ``expert_episode``.
- ``record``: ``lerobot-chronos-record-hidden-goal-maze``, expert episodes as a LeRobotDataset v3.

The expert knows the true goal: it steers to the junction, then to the goal. Its actions do not
depend on the goal until the ball reaches the junction, 120-130 steps after the goal was hidden:
there, episodes with different goals have identical observations and different expert actions
(memory-dependent by construction; ``tests/test_memory_tasks.py`` checks it). Needs
``gymnasium-robotics``, imported when an env is built.
"""
