"""The command lines that scripts/demo.py and benchmarks/task_success.py run are accepted by the real tools, and
run_stage shows each stage's output live while it keeps it in the stage's log."""

import io
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import draccus
import pytest
from lerobot.datasets import LeRobotDataset
from lerobot.envs.configs import AlohaEnv, EnvConfig

from lerobot_chronos.pipeline import (
    GLIBC_KEEP_FREED_BLOCKS,
    MAZE_TASK,
    cache_command,
    episode_length,
    eval_command,
    record_command,
    run_stage,
)
from lerobot_chronos.sim.env_configs import ChronosAlohaEnvConfig
from lerobot_chronos.sim.env_configs import HiddenGoalMazeEnvConfig


@dataclass
class _EvalEnv:
    env: EnvConfig  # the --env.* part of lerobot-eval's config, parsed as lerobot-eval parses it


@pytest.mark.parametrize(
    ("task", "cameras", "config_class", "image_size"),
    [
        ("insertion", [], ChronosAlohaEnvConfig, None),
        ("swap", ["top"], ChronosAlohaEnvConfig, (240, 320)),
        (MAZE_TASK, [], HiddenGoalMazeEnvConfig, None),
        (MAZE_TASK, ["top"], HiddenGoalMazeEnvConfig, (240, 240)),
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


@pytest.mark.parametrize("image_size", [None, (120, 160)])
def test_cache_command_is_parsed_by_the_cache_tool_with_its_input_size(image_size, monkeypatch, tmp_path):
    """The cache's command line reaches build_feature_cache with a random initialisation and the policy's default
    backbone input size, or the one asked for."""
    from lerobot_chronos import feature_cache
    from lerobot_chronos.configuration_chronos import ChronosConfig

    built = {}

    def build(repo_id, root, output_root, **kwargs):
        built.update(kwargs, repo_id=repo_id, output_root=output_root)
        raise ValueError("stop here")  # the tool reports it and exits 1, before it would print a manifest

    monkeypatch.setattr(feature_cache, "build_feature_cache", build)
    command = cache_command("local/test", tmp_path / "data", tmp_path / "cache", image_size)
    assert feature_cache.main(command[1:]) == 1
    assert built["repo_id"] == "local/test" and built["output_root"] == tmp_path / "cache"
    assert built["pretrained_backbone_weights"] is None
    assert built["backbone_image_size"] == (image_size or tuple(ChronosConfig().backbone_image_size))


@pytest.mark.parametrize("task", ["transfer_cube", MAZE_TASK])
def test_record_command_runs_the_task_recorder(task, tmp_path):
    root = tmp_path / task
    result = subprocess.run(record_command(task, root, "local/test", 1, []), capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"Recorded 1 {task} episodes" in result.stdout
    assert LeRobotDataset("local/test", root=root).num_episodes == 1


@pytest.mark.parametrize(("task", "gym_id"), [("transfer_cube", "AlohaTransferCube-v0"), ("insertion", "AlohaInsertion-v0")])
def test_stock_eval_command_is_lerobots_own_gym_aloha_env(task, gym_id):
    command = eval_command(Path("ckpt"), task, [], Path("out"), episodes=2, batch_size=1, seed=0, stock_env=True)
    env = draccus.parse(config_class=_EvalEnv, args=[a for a in command if a.startswith("--env.")]).env
    assert type(env) is AlohaEnv and env.task == gym_id and env.obs_type == "pixels_agent_pos"
    assert env.episode_length == episode_length(task)


def test_hub_format_record_command_is_the_hub_layout_and_needs_a_camera():
    command = record_command("transfer_cube", Path("d"), "local/x", 2, ["top"], hub_format=True)
    assert command[command.index("--cameras") + 1] == "top" and command[-2:] == ["--video", "--no-environment-state"]
    stock = record_command("transfer_cube", Path("d"), "local/x", 2, ["top"], hub_format=True, stock_render=True)
    assert stock[stock.index("--image-size") + 1 :][:4] == ["480", "640", "--render-quality", "stock"]
    maze = record_command(MAZE_TASK, Path("d"), "local/x", 2, ["top"], hub_format=True)
    assert maze[0].endswith("lerobot-chronos-record-hidden-goal-maze") and maze[-2:] == ["--video", "--no-environment-state"]
    assert maze[maze.index("--image-size") + 1 :][:2] == ["240", "240"]
    for task in ["transfer_cube", MAZE_TASK]:
        with pytest.raises(ValueError, match="camera recording: give cameras"):
            record_command(task, Path("d"), "local/x", 2, [], hub_format=True)


@pytest.mark.parametrize(("task", "config_class"), [("put_back_long", ChronosAlohaEnvConfig),
                                                    (MAZE_TASK, HiddenGoalMazeEnvConfig)])
def test_eval_command_of_a_hub_format_recording_observes_no_environment_state(task, config_class):
    command = eval_command(Path("ckpt"), task, ["top"], Path("out"), episodes=2, batch_size=1, seed=0,
                           environment_state=False)
    env = draccus.parse(config_class=_EvalEnv, args=[a for a in command if a.startswith("--env.")]).env
    assert type(env) is config_class and not env.environment_state
    assert set(env.features) == {"action", "agent_pos", "pixels/top"}


class _SignallingStdout(io.StringIO):
    """A terminal stand-in that creates ``flag`` as soon as it is shown the line ``first``."""

    def __init__(self, flag: Path):
        super().__init__()
        self.flag = flag

    def write(self, text: str) -> int:
        if text == "first\n":
            self.flag.touch()
        return super().write(text)


def test_run_stage_streams_lines_while_the_command_runs_and_logs_them(tmp_path, monkeypatch):
    # The child prints "second" only once the terminal has shown "first": a buffered run_stage would time out.
    flag = tmp_path / "shown"
    child = (
        "import pathlib, sys, time\n"
        "print('first')\n"
        "deadline = time.monotonic() + 30\n"
        f"while not pathlib.Path({str(flag)!r}).exists():\n"
        "    if time.monotonic() > deadline: sys.exit('first was not shown while the command ran')\n"
        "    time.sleep(0.01)\n"
        "print('second', file=sys.stderr)\n"
    )
    terminal = _SignallingStdout(flag)
    monkeypatch.setattr(sys, "stdout", terminal)
    log = tmp_path / "stage.log"
    run_stage("stage", [sys.executable, "-c", child], log)
    assert "first\nsecond\n" in terminal.getvalue()
    assert log.read_text() == "first\nsecond\n"


def test_run_stage_exits_with_the_log_tail_when_the_command_fails(tmp_path, capsys):
    log = tmp_path / "stage.log"
    with pytest.raises(SystemExit) as failed:
        run_stage("train", [sys.executable, "-c", "import sys; print('step 1 ok'); sys.exit('diverged')"], log)
    message = str(failed.value.code)
    assert message.startswith("train failed (exit 1)") and f"see {log}" in message
    assert message.endswith("step 1 ok\ndiverged\n")
    assert "step 1 ok" in capsys.readouterr().out  # shown live as well


def test_run_stage_has_glibc_keep_freed_blocks_unless_the_caller_sets_its_own(tmp_path, monkeypatch):
    show = "import os; print(os.environ['MALLOC_MMAP_MAX_'], os.environ['MALLOC_TRIM_THRESHOLD_'])"
    monkeypatch.delenv("MALLOC_MMAP_MAX_", raising=False)
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    run_stage("stage", [sys.executable, "-c", show], tmp_path / "default.log")
    assert (tmp_path / "default.log").read_text().split() == list(GLIBC_KEEP_FREED_BLOCKS.values())
    monkeypatch.setenv("MALLOC_MMAP_MAX_", "65536")
    run_stage("stage", [sys.executable, "-c", show], tmp_path / "own.log")
    assert (tmp_path / "own.log").read_text().split() == ["65536", GLIBC_KEEP_FREED_BLOCKS["MALLOC_TRIM_THRESHOLD_"]]
