"""Discovery shim: LeRobot imports every installed ``lerobot_policy_*`` distribution; this one loads Chronos.

LeRobot's commands import it before they parse their flags and open a dataset, so it is also where a machine
without FFmpeg's shared libraries gets one line instead of torchcodec's tracebacks (lerobot_chronos.video_backend).
"""

import lerobot_chronos  # noqa: F401
from lerobot_chronos.video_backend import quiet_lerobot_fallback

quiet_lerobot_fallback()
