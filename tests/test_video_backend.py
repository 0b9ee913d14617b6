"""Without FFmpeg's shared libraries torchcodec cannot load, and LeRobot logs its load error (about 110 lines of
tracebacks) at every dataset it opens without a video_backend. The plugin's recorder and feature cache print none
of it (video_backend.py). The absence is simulated the way it shows on such a machine: dlopen of torchcodec's
libraries fails ("libavutil.so.N: cannot open shared object file"), so the test means the same with FFmpeg
installed."""

import os
import subprocess
import sys
import textwrap

LEROBOT_DEFAULT = "--- LeRobot's own default backend ---"

CHILD = textwrap.dedent(
    f"""
    import ctypes, logging, sys
    logging.basicConfig(level=logging.INFO)
    real_cdll = ctypes.CDLL

    def cdll(name, *args, **kwargs):
        if "libtorchcodec" in str(name):  # what dlopen says when FFmpeg's libraries are missing
            raise OSError("libavutil.so.60: cannot open shared object file: No such file or directory")
        return real_cdll(name, *args, **kwargs)

    ctypes.CDLL = cdll

    from pathlib import Path
    import numpy as np
    from lerobot.datasets import LeRobotDataset
    from lerobot_chronos.feature_cache import build_feature_cache
    from lerobot_chronos.sim.dataset_writer import record_episodes

    root, cache = Path(sys.argv[1]) / "video", Path(sys.argv[1]) / "cache"
    features = {{
        "observation.images.top": {{"dtype": "video", "shape": (64, 64, 3), "names": ["height", "width", "channels"]}},
        "observation.state": {{"dtype": "float32", "shape": (2,), "names": None}},
        "action": {{"dtype": "float32", "shape": (2,), "names": None}},
    }}
    rng = np.random.default_rng(0)

    def frames(seed):
        return [{{"observation.images.top": rng.integers(0, 255, (64, 64, 3), dtype=np.uint8),
                  "observation.state": np.zeros(2, np.float32), "action": np.zeros(2, np.float32),
                  "task": "look"}} for _ in range(4)]

    record_episodes("look", root, "local/look", 10, features, "none", frames, lambda kept, failed: {{}},
                    num_episodes=2, progress=False)
    build_feature_cache("local/look", root, cache, pretrained_backbone_weights=None, backbone_image_size=(32, 32),
                        num_workers=0, progress=False)
    print("{LEROBOT_DEFAULT}", file=sys.stderr, flush=True)
    LeRobotDataset("local/look", root=root)
    """
)


def test_the_recorder_and_the_feature_cache_print_no_torchcodec_traceback(tmp_path):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    result = subprocess.run([sys.executable, "-c", CHILD, str(tmp_path)], capture_output=True, text=True, env=env,
                            timeout=300)
    assert result.returncode == 0, result.stderr[-4000:]
    ours, lerobot = (result.stdout + result.stderr).split(LEROBOT_DEFAULT)
    assert "Traceback" not in ours and "libtorchcodec" not in ours, ours[-4000:]
    fallback = [line for line in ours.splitlines() if "torchcodec" in line]
    assert len(fallback) == 1 and "decode video with pyav" in fallback[0], fallback
    assert (tmp_path / "cache" / "image_features" / "observation.images.top.safetensors").is_file()
    # The simulation is the real failure: LeRobot's own default prints its tracebacks.
    assert lerobot.count("Traceback") >= 5 and "libavutil.so.60: cannot open shared object file" in lerobot
