"""Chronos as a LeRobot plugin: importing this package registers ``--policy.type=chronos``,
``--env.type=chronos_aloha`` and ``--env.type=chronos_maze`` (the env config modules load no simulator)."""

import lerobot_chronos.sim.env_configs  # noqa: F401  registers the env configs for lerobot-eval
import lerobot_chronos.sim.memory_envs  # noqa: F401  the memory tasks' gym ids and --env.type=chronos_maze
from lerobot_chronos.configuration_chronos import ChronosConfig

__all__ = ["ChronosConfig"]
