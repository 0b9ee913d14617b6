"""Every file in examples/ runs on the committed code, chained as a reader would run them (record, train, roll
out), at a tiny size given by their own flags, and prints what its docstring promises."""

import os
import re
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).parents[1] / "examples"
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}


def run_example(name: str, *flags) -> str:
    result = subprocess.run([sys.executable, str(EXAMPLES / name), *map(str, flags)], capture_output=True, text=True,
                            env=ENV, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    assert "Traceback" not in result.stderr, result.stderr[-4000:]  # e.g. torchcodec's, without FFmpeg
    return result.stdout


def test_the_examples_record_train_and_roll_out(tmp_path):
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == [
        "1_record_dataset.py", "2_train_with_python_api.py", "3_rollout_with_video.py"]  # a new example needs a test
    data, policy, video = tmp_path / "data", tmp_path / "policy", tmp_path / "rollout.mp4"

    out = run_example("1_record_dataset.py", "--root", data, "--episodes", 2)
    assert "2 episodes, 800 frames" in out and "observation.environment_state" in out

    out = run_example("2_train_with_python_api.py", "--root", data, "--steps", 3, "--output", policy)
    assert re.search(r"step 0: loss \d+\.\d+ \{'loss_imle'", out) and f"saved to {policy}" in out
    assert (policy / "model.safetensors").is_file() and (policy / "policy_preprocessor.json").is_file()

    out = run_example("3_rollout_with_video.py", "--policy", policy, "--max-steps", 20, "--video", video)
    assert re.search(r"success: (True|False); 20 steps; video: ", out) and video.stat().st_size > 0
