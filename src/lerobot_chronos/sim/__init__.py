"""Simulation side of lerobot-chronos: scripted ALOHA demonstrations, their recorder, and eval envs.

- ``aloha_tasks``: what a task is (scene, object poses, waypoint script, reward) and the catalogue.
- ``aloha_scripted``: end-effector experts, joint-space replay, the MuJoCo 3 fixes.
- ``rendering``: camera images at the ``stock`` or ``fast`` render quality.
- ``record``: ``lerobot-chronos-record``, a LeRobotDataset v3 of scripted episodes.
- ``gym_env`` / ``env_configs``: ``--env.type=chronos_aloha`` for ``lerobot-eval``.

dm_control chooses its OpenGL backend when it is first imported, and its default (GLFW) needs a
display. On a Linux machine without ``DISPLAY`` and without ``MUJOCO_GL`` set, importing this
package sets ``MUJOCO_GL=egl``; set ``MUJOCO_GL`` yourself (e.g. ``osmesa``) to choose otherwise.
"""

import os
import sys

if sys.platform.startswith("linux") and "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"
