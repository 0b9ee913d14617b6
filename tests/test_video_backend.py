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

# A child process without FFmpeg's libraries (simulated) that records a 2-episode video dataset at argv[1]/video.
RECORDING = textwrap.dedent(
    """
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
    from lerobot_chronos.sim.dataset_writer import record_episodes

    root = Path(sys.argv[1]) / "video"
    features = {
        "observation.images.top": {"dtype": "video", "shape": (64, 64, 3), "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": (2,), "names": None},
        "action": {"dtype": "float32", "shape": (2,), "names": None},
    }
    rng = np.random.default_rng(0)

    def frames(seed):
        return [{"observation.images.top": rng.integers(0, 255, (64, 64, 3), dtype=np.uint8),
                 "observation.state": np.zeros(2, np.float32), "action": np.zeros(2, np.float32),
                 "task": "look"} for _ in range(4)]

    record_episodes("look", root, "local/look", 10, features, "none", frames, lambda kept, failed: {},
                    num_episodes=2, progress=False)
    """
)

CHILD = RECORDING + textwrap.dedent(
    f"""
    from lerobot.datasets import LeRobotDataset
    from lerobot_chronos.feature_cache import build_feature_cache

    build_feature_cache("local/look", root, Path(sys.argv[1]) / "cache", pretrained_backbone_weights=None,
                        backbone_image_size=(32, 32), num_workers=0, progress=False)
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


TRAIN_CHILD = RECORDING + textwrap.dedent(
    """
    from lerobot.scripts.lerobot_train import main
    sys.argv = ["lerobot-train", *sys.argv[2:], f"--dataset.root={root}", f"--output_dir={Path(sys.argv[1]) / 'train'}"]
    main()
    """
)

def test_lerobot_train_on_a_video_dataset_prints_one_line_and_no_torchcodec_traceback(tmp_path):
    """lerobot-train's own path (plugin discovery, draccus's parser, the dataset it opens): one line from the plugin's
    discovery shim instead of LeRobot's tracebacks, and the run trains and saves."""
    from tests.conftest import tiny_cli_flags

    flags = ["--policy.type=chronos", "--dataset.repo_id=local/look", "--policy.push_to_hub=false", *tiny_cli_flags(),
             "--policy.max_episode_length=8", "--policy.standardize_image_features=false", "--steps=1",
             "--batch_size=1", "--num_workers=0", "--wandb.enable=false"]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    result = subprocess.run([sys.executable, "-c", TRAIN_CHILD, str(tmp_path), *flags], capture_output=True, text=True,
                            env=env, timeout=300)
    output = result.stdout + result.stderr
    assert result.returncode == 0, output[-4000:]
    assert "Traceback" not in output and "libtorchcodec" not in output, output[-4000:]
    assert len([line for line in output.splitlines() if "torchcodec" in line]) == 1, output[-4000:]
    assert (tmp_path / "train" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").is_file()
