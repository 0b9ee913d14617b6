"""Chronos as a LeRobot policy plugin: importing this package registers ``--policy.type=chronos``."""

from lerobot_chronos.configuration_chronos import ChronosConfig

__all__ = ["ChronosConfig"]
