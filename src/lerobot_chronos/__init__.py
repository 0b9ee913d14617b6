"""Chronos as a LeRobot plugin: importing this package registers ``--policy.type=chronos`` and
``--env.type=chronos_aloha`` (the env config module loads no simulator)."""

import lerobot_chronos.sim.env_configs  # noqa: F401  registers the env configs for lerobot-eval
from lerobot_chronos.configuration_chronos import ChronosConfig

__all__ = ["ChronosConfig"]
