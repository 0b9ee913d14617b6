"""Chronos as a LeRobot plugin: importing this package registers ``--policy.type=chronos``, and
``--env.type=chronos_aloha`` and ``--env.type=hidden_goal_maze`` with their gym ids. It loads no
simulator: MuJoCo, dm_control, gym-aloha and gymnasium-robotics are imported when an env is built."""

import lerobot_chronos.sim.env_configs  # noqa: F401  registers the env configs and gym ids for lerobot-eval
from lerobot_chronos.configuration_chronos import ChronosConfig

__all__ = ["ChronosConfig"]
