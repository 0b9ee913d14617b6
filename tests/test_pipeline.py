"""The command lines that scripts/demo.py and benchmarks/task_success.py run are accepted by the real tools."""

import subprocess
from dataclasses import dataclass
from pathlib import Path

import draccus
import pytest
from lerobot.datasets import LeRobotDataset
from lerobot.envs.configs import EnvConfig

from lerobot_chronos.pipeline import MAZE_TASK, episode_length, eval_command, record_command
from lerobot_chronos.sim.env_configs import ChronosAlohaEnvConfig
from lerobot_chronos.sim.env_configs import ChronosMazeEnvConfig


@dataclass
class _EvalEnv:
    env: EnvConfig  # the --env.* part of lerobot-eval's config, parsed as lerobot-eval parses it


@pytest.mark.parametrize(
    ("task", "cameras", "config_class", "image_size"),
    [
        ("insertion", [], ChronosAlohaEnvConfig, None),
        ("swap", ["top"], ChronosAlohaEnvConfig, (240, 320)),
        (MAZE_TASK, [], ChronosMazeEnvConfig, None),
        (MAZE_TASK, ["top"], ChronosMazeEnvConfig, (240, 240)),
    ],
)
def test_eval_command_selects_the_task_env(task, cameras, config_class, image_size):
    command = eval_command(Path("ckpt"), task, cameras, Path("out"), episodes=2, batch_size=1, seed=0)
    env = draccus.parse(config_class=_EvalEnv, args=[a for a in command if a.startswith("--env.")]).env
    assert type(env) is config_class
    assert env.task == task and env.cameras == cameras
    if image_size:
        assert (env.observation_height, env.observation_width) == image_size
    assert env.gym_kwargs["max_episode_steps"] == episode_length(task)


@pytest.mark.parametrize("task", ["transfer_cube", MAZE_TASK])
def test_record_command_runs_the_task_recorder(task, tmp_path):
    root = tmp_path / task
    result = subprocess.run(record_command(task, root, "local/test", 1, []), capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"Recorded 1 {task} episodes" in result.stdout
    assert LeRobotDataset("local/test", root=root).num_episodes == 1
