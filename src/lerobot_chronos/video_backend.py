"""The video decoder of the LeRobotDatasets this plugin's commands read: torchcodec where it loads, else pyav.

torchcodec installs everywhere but loads only beside FFmpeg's shared libraries (``libavutil.so.56``-``.60``). Without
them LeRobot (``lerobot.utils.import_utils.get_safe_default_video_backend``, called by every ``LeRobotDataset`` opened
without a ``video_backend``) falls back to pyav by itself, but first logs torchcodec's load error: about 110 lines
and ten tracebacks, again at each dataset it opens. ``video_backend`` decides once per process, with a one-line
warning instead, and the commands pass it to the datasets they open. A dataset LeRobot opens inside its own functions
takes no ``video_backend`` (``dataset_tools.remove_feature``'s copy): ``lerobot_fallback_unlogged`` drops LeRobot's
log of that check. The recorders pass ``"pyav"`` outright: LeRobot uses the backend only to read a dataset back,
which a recording never does. LeRobot's own commands (``lerobot-train``, ``lerobot-eval``) open their datasets
themselves, after importing the plugin's discovery shim, which calls ``quiet_lerobot_fallback``.
"""

import contextlib
import functools
import importlib
import logging
from collections.abc import Iterator

logger = logging.getLogger(__name__)


@functools.cache
def video_backend() -> str:
    """``"torchcodec"`` if it loads, else ``"pyav"`` (with one warning saying how to get torchcodec)."""
    try:
        importlib.import_module("torchcodec")
        return "torchcodec"
    except (ImportError, OSError, RuntimeError) as error:  # what LeRobot's own check catches
        logger.warning(
            "torchcodec cannot be loaded (%s; `python -c 'import torchcodec'` shows why, usually missing FFmpeg "
            "shared libraries: apt-get install ffmpeg on Debian/Ubuntu): LeRobot datasets opened here decode video "
            "with pyav.",
            type(error).__name__,
        )
        return "pyav"


def _not_lerobot_backend_check(record: logging.LogRecord) -> bool:
    return record.funcName != "get_safe_default_video_backend"


@contextlib.contextmanager
def lerobot_fallback_unlogged() -> Iterator[None]:
    """Inside the block, LeRobot's own torchcodec check logs nothing (its choice is ``video_backend``'s)."""
    video_backend()  # said once, here or before
    lerobot_logger = logging.getLogger("lerobot.utils.import_utils")
    lerobot_logger.addFilter(_not_lerobot_backend_check)
    try:
        yield
    finally:
        lerobot_logger.removeFilter(_not_lerobot_backend_check)


def quiet_lerobot_fallback() -> None:
    """Where torchcodec cannot load: say so once and drop LeRobot's own log of that check for the rest of the process.
    Only that check's records go (LeRobot's choice of pyav is unchanged); nothing changes where torchcodec loads."""
    if video_backend() == "pyav":
        logging.getLogger("lerobot.utils.import_utils").addFilter(_not_lerobot_backend_check)
