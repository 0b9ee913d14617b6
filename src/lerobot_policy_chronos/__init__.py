"""Discovery shim: LeRobot imports every installed ``lerobot_policy_*`` distribution; this one loads Chronos."""

import lerobot_chronos  # noqa: F401
