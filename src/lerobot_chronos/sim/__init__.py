"""Simulation side of lerobot-chronos: scripted ALOHA demonstrations, the hidden-goal maze, their
recorders, and eval envs.

- ``task_types``: what an ALOHA task is (scene, object poses, waypoint script, reward).
- ``act_tasks`` / ``memory_tasks``: ACT's transfer_cube and insertion; put_back and swap, whose
  right action depends on the past. ``aloha_tasks``: the registry of all four, ``TASKS``.
- ``aloha_scripted``: end-effector experts, joint-space replay, the MuJoCo 3 fixes.
- ``rendering``: camera images at the ``stock`` or ``fast`` render quality.
- ``record``: ``lerobot-chronos-record``, a LeRobotDataset v3 of scripted ALOHA episodes.
- ``dataset_writer``: what the recorders share (seeds, crash safety, summary, CLI arguments).
- ``gym_env``: the ALOHA tasks as a gymnasium env.
- ``hidden_goal_maze``: the hidden-goal maze's env, scripted expert and recorder
  (``lerobot-chronos-record-hidden-goal-maze``).
- ``env_configs``: ``--env.type=chronos_aloha`` and ``--env.type=hidden_goal_maze`` for ``lerobot-eval``,
  and the gym ids; importing it loads no simulator.

dm_control chooses its OpenGL backend when it is first imported, and its default (GLFW) needs a
display. On a Linux machine without ``DISPLAY`` and without ``MUJOCO_GL`` set, importing this
package sets ``MUJOCO_GL=egl``; set ``MUJOCO_GL`` yourself (e.g. ``osmesa``) to choose otherwise.
"""

import os
import sys

if sys.platform.startswith("linux") and "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"
