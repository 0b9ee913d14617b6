"""Record -> lerobot-train -> lerobot-eval as subprocesses of the real commands, timed, shown live and logged.

Used by ``scripts/demo.py`` (the main job) and ``benchmarks/task_success.py`` (Chronos beside ACT and
Diffusion Policy on the same data); nothing here re-implements a LeRobot entry point.
"""

import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from lerobot_chronos.hub_card import STOCK_ALOHA_TASKS
from lerobot_chronos.sim.hidden_goal_maze import env as hidden_goal
from lerobot_chronos.sim.aloha_tasks import get_task

BIN = Path(sys.executable).parent
# glibc gives every freed block over its mmap threshold (at most 32 MB) back to the kernel, so a training step that
# makes such tensors anew page-faults through all of them at every step; with these, glibc reuses freed blocks:
# 0.83x the seconds of a camera training step, 0.85x of a state-only one, the same peak RSS and the same losses
# (benchmarks/results/allocator_cost.md). Other allocators ignore them; a caller's own settings win.
GLIBC_KEEP_FREED_BLOCKS = {"MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": str(10**12)}


def run_stage(stage: str, cmd: list[str], log: Path) -> float:
    """Run one command (with ``GLIBC_KEEP_FREED_BLOCKS`` where its environment does not set them), its output
    (stdout and stderr) streamed line by line to the terminal and to ``log``; exit with the log's tail if it fails.
    Returns seconds."""
    print(f"\n=== {stage}: {' '.join(cmd)}", flush=True)
    start = time.monotonic()
    # PYTHONUNBUFFERED: the child's lines arrive as written
    env = {**GLIBC_KEEP_FREED_BLOCKS, **os.environ, "HF_HUB_OFFLINE": "1", "PYTHONUNBUFFERED": "1"}
    with log.open("w") as f, subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env) as child:
        # newline="": a progress bar's carriage returns stay carriage returns (redrawn in place, as in a terminal)
        for line in io.TextIOWrapper(child.stdout, encoding="utf-8", errors="replace", newline=""):
            sys.stdout.write(line)
            sys.stdout.flush()
            f.write(line)
            f.flush()
    elapsed = time.monotonic() - start
    if child.returncode != 0:
        sys.exit(f"{stage} failed (exit {child.returncode}) after {elapsed:.0f} s; see {log}\n{log.read_text()[-3000:]}")
    print(f"    done in {elapsed:.0f} s (log: {log})", flush=True)
    return elapsed


MAZE_TASK = "hidden_goal_maze"


def episode_length(task: str) -> int:
    """Control steps of one episode of ``task`` (an ALOHA task name or ``hidden_goal_maze``)."""
    return hidden_goal.EPISODE_LENGTH if task == MAZE_TASK else get_task(task).episode_length


def record_command(
    task: str,
    root: Path,
    repo_id: str,
    episodes: int,
    cameras: list[str],
    hub_format: bool = False,
    stock_render: bool = False,
) -> list[str]:
    """``lerobot-chronos-record`` for the ALOHA tasks, ``lerobot-chronos-record-hidden-goal-maze`` for the maze.
    ``hub_format``: cameras as AV1 video and no object poses (the maze: no shown goal), as LeRobot's hub ALOHA
    datasets;
    ``stock_render``: the images gym-aloha renders (480x640, stock quality) instead of 240x320 at fast quality."""
    if task == MAZE_TASK:
        cmd = [str(BIN / "lerobot-chronos-record-hidden-goal-maze")]
        image_size = ["240", "240"]
    else:
        cmd = [str(BIN / "lerobot-chronos-record"), "--task", task]
        image_size = ["480", "640", "--render-quality", "stock"] if stock_render else ["240", "320"]
    cmd += ["--root", str(root), "--repo-id", repo_id, "--num-episodes", str(episodes)]
    if cameras:
        cmd += ["--cameras", *cameras, "--image-size", *image_size]
    if hub_format:
        if not cameras:
            raise ValueError("The hub format is a camera recording: give cameras.")
        cmd += ["--video", "--no-environment-state"]
    return cmd


def cache_command(repo_id: str, root: Path, out: Path, image_size: tuple[int, int] | None = None) -> list[str]:
    """``lerobot-chronos-cache-features``: the frozen backbone's features of every frame, written as a derived copy of
    the dataset at ``out``; a random initialisation (nothing pretrained can be downloaded here), the policy's default
    backbone, and its default input size or ``image_size`` (h, w). The policy is trained with
    ``pretrained_backbone_weights=null`` (and that ``backbone_image_size``) to match."""
    size = [] if image_size is None else ["--image-size", *map(str, image_size)]
    return [str(BIN / "lerobot-chronos-cache-features"), "--repo-id", repo_id, "--root", str(root),
            "--pretrained-backbone-weights", "null", *size, "--output-root", str(out)]


def train_command(policy_type: str, policy_flags: dict, repo_id: str, root: Path, out: Path, steps: int,
                  batch_size: int, seed: int = 0, save_freq: int | None = None) -> list[str]:
    """``lerobot-train`` from scratch; a checkpoint every ``save_freq`` steps (default: only at the end)."""
    return [str(BIN / "lerobot-train"), f"--policy.type={policy_type}", f"--dataset.repo_id={repo_id}",
            f"--dataset.root={root}", "--policy.push_to_hub=false", "--policy.device=cpu",
            *(f"--policy.{k}={v}" for k, v in policy_flags.items()), f"--batch_size={batch_size}",
            f"--steps={steps}", f"--save_freq={save_freq or steps}", "--log_freq=50", "--num_workers=1",
            f"--output_dir={out}", "--wandb.enable=false", f"--seed={seed}"]


def eval_command(checkpoint: Path, task: str, cameras: list[str], out: Path, episodes: int, batch_size: int,
                 seed: int, stock_env: bool = False, environment_state: bool = True) -> list[str]:
    """``lerobot-eval`` on this package's env config of ``task``, images at the recorder's size; ``stock_env``:
    on LeRobot's own gym-aloha env (top camera at 480x640 and the joints) instead. ``environment_state=False``: the
    env observes no object poses (the maze: no shown goal), as a hub-format recording
    (``record_command(hub_format=True)``) holds none."""
    if stock_env:
        # Synchronous envs: LeRobot 0.6.1's async workers (forkserver) re-make the env by its gym id without
        # importing gym_aloha, which registers it ("Namespace gym_aloha not found"), with or without this plugin.
        env = ["--env.type=aloha", f"--env.task={STOCK_ALOHA_TASKS[task]}",
               f"--env.episode_length={episode_length(task)}", "--eval.use_async_envs=false"]
        return [str(BIN / "lerobot-eval"), f"--policy.path={checkpoint}", *env, f"--eval.n_episodes={episodes}",
                f"--eval.batch_size={batch_size}", f"--seed={seed}", f"--output_dir={out}", "--policy.device=cpu"]
    if task == MAZE_TASK:
        env = ["--env.type=hidden_goal_maze", *([] if environment_state else ["--env.environment_state=false"])]
        image_size = [] if not cameras else ["--env.observation_height=240", "--env.observation_width=240"]
    else:
        env = ["--env.type=chronos_aloha", f"--env.task={task}", "--env.visualization_height=240",
               "--env.visualization_width=320", *([] if environment_state else ["--env.environment_state=false"])]
        image_size = [] if not cameras else ["--env.observation_height=240", "--env.observation_width=320"]
    return [str(BIN / "lerobot-eval"), f"--policy.path={checkpoint}", *env, f"--env.cameras=[{','.join(cameras)}]",
            *image_size, f"--eval.n_episodes={episodes}", f"--eval.batch_size={batch_size}", f"--seed={seed}",
            f"--output_dir={out}", "--policy.device=cpu"]


def success_rate(eval_dir: Path) -> float:
    """Percent of successful episodes in lerobot-eval's eval_info.json."""
    return json.loads((eval_dir / "eval_info.json").read_text())["overall"]["pc_success"]
