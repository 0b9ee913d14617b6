"""What the camera's deployment input does to a camera policy's actions, apart from its own execution: the env
replays a recorded demonstration, the policy reads every observation (teacher forcing), and its action at each
step is compared with the demonstration's, once with the env's own render as the camera (what lerobot-eval gives
it) and once with the recording's decoded video frame (what its feature cache was computed from).

A hub-format recording stores the camera as AV1 video; the env renders the same scene without the codec. On the
recording's own episodes the second pass is the training input, so a gap between the two passes is the cost of
the codec's artefacts to the policy, not of its execution (every action executed is the demonstration's). Both
passes of a seed draw the same latents (``torch.manual_seed(seed)``).

    .venv/bin/python -m benchmarks.camera_input_gap --task put_back_long --policy PATH \\
        --demonstrations DATASET_ROOT --seeds 0 1

PATH is a checkpoint trained on DATASET_ROOT's camera (through its feature cache); DATASET_ROOT a hub-format
recording (``lerobot-chronos-record --cameras top --video --no-environment-state``), the seeds its own.
"""

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.envs.utils import preprocess_observation
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from lerobot.utils.constants import OBS_IMAGES

from benchmarks.memory_choices import demonstration_actions
from benchmarks.rollouts import TASKS, batched, policy_cameras
from lerobot_chronos.sim.dataset_writer import SIDECAR

PARTS = 4  # the episode's steps are reported in this many consecutive parts


def teacher_forced_errors(policy, pre, post, env, seed: int, actions: np.ndarray,
                          frames: dict[str, list[np.ndarray]] | None = None) -> np.ndarray:
    """Mean |a_t - a*_t| over the action's dimensions at every step (T,), the env executing the demonstration's
    ``actions`` (T, A) from ``reset(seed)`` and the policy reading each observation; ``frames``: camera -> the
    (H, W, 3) uint8 image of every step that replaces the env's render of that camera, None for the render."""
    observation, _ = env.reset(seed=seed)
    policy.reset()
    torch.manual_seed(seed)
    errors = []
    for t, demonstrated in enumerate(actions):
        if frames is not None:
            observation = {**observation, "pixels": {**observation["pixels"], **{c: f[t] for c, f in frames.items()}}}
        with torch.inference_mode():
            action = post(policy.select_action(pre(preprocess_observation(batched(observation)))))[0].numpy()
        errors.append(float(np.abs(action - demonstrated).mean()))
        observation, *_ = env.step(demonstrated)
    return np.array(errors)


def decoded_frames(dataset: LeRobotDataset, episode: int, cameras: list[str], steps: int) -> dict[str, list[np.ndarray]]:
    """The recording's decoded images of its first ``steps`` frames of ``episode``: camera -> [(H, W, 3) uint8]."""
    start = dataset.meta.episodes["dataset_from_index"][episode]
    frames = {camera: [] for camera in cameras}
    for t in range(steps):
        item = dataset[start + t]
        for camera in cameras:
            image = item[f"{OBS_IMAGES}.{camera}"]  # (3, H, W) float in [0, 1]
            frames[camera].append((image.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))
    return frames


def part_means(errors: np.ndarray) -> list[list]:
    """[first step, last step, mean error] of each of PARTS consecutive parts of the episode."""
    return [[int(part[0]), int(part[-1]), float(errors[part].mean())] for part in np.array_split(np.arange(len(errors)), PARTS)]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=[t for t in TASKS if t != "hidden_goal_maze"], required=True)
    parser.add_argument("--policy", required=True, help="a checkpoint trained on the recording's camera")
    parser.add_argument("--demonstrations", type=Path, required=True, help="the hub-format recording")
    parser.add_argument("--seeds", type=int, nargs=2, default=[0, 1], help="first and last seed (the recording's)")
    parser.add_argument("--out", type=Path, help="JSON with every step's errors")
    args = parser.parse_args(argv)
    seeds = range(args.seeds[0], args.seeds[1] + 1)
    policy = get_policy_class(PreTrainedConfig.from_pretrained(args.policy).type).from_pretrained(args.policy)
    policy.eval()
    cameras = policy_cameras(policy.config)
    if not cameras:
        parser.error(f"{args.policy} reads no camera: there is no camera input to compare")
    pre, post = make_pre_post_processors(policy.config, pretrained_path=args.policy)
    env = TASKS[args.task].make_env(cameras)
    actions = demonstration_actions(args.demonstrations, args.task, seeds, env.unwrapped.aloha_task.episode_length)
    recorded = json.loads((args.demonstrations / SIDECAR).read_text())["seeds"]
    dataset = LeRobotDataset(f"local/{args.task}", root=args.demonstrations)
    rows = []
    for seed in seeds:
        frames = decoded_frames(dataset, recorded.index(seed), cameras, len(actions[seed]))
        render = teacher_forced_errors(policy, pre, post, env, seed, actions[seed])
        decoded = teacher_forced_errors(policy, pre, post, env, seed, actions[seed], frames)
        rows.append({"seed": seed, "render": render.tolist(), "decoded": decoded.tolist()})
        for (lo, hi, r), (_, _, d) in zip(part_means(render), part_means(decoded), strict=True):
            print(f"seed {seed} steps {lo}-{hi}: mean |a - a*| {r:.4f} from the env's render, {d:.4f} from the "
                  f"recording's decoded frames ({r / d:.1f}x)", flush=True)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"task": args.task, "policy": args.policy, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
