"""Aliasing at the policy's input: can the top camera, read through Chronos's frozen image encoder, tell what a
memory task's episode has to remember at its aliased moments? (``tests/test_camera_aliasing.py`` bounds it.)

For each task, episodes from every start layout (the remembered variable: put-back's origin pad, swap's layout)
over many seeds (the blocks' offsets on their pads) are rendered as the hub-format recorder renders them
(``lerobot-chronos-record --cameras top --image-size 240 320 --video``, fast quality; here without the video
codec, which only removes detail) at a cue frame, where the layout is in view, and at the aliased frames. The
features are E_img of eq. image_features, the random ResNet18 that ``lerobot-chronos-cache-features
--pretrained-backbone-weights null`` builds (seed 0), flattened and standardised (eq. feature_standardisation).
A ridge classifier is fitted on the episodes of some seeds and scored on the others' (``FOLDS`` folds by seed).

- put_back / put_back_long (one replay of put_back_long serves both: it is put_back until the end of put_back's
  rest): frame 60 (the block grasped on its origin pad, the cue), 251 (put-back's aliased moment, the end of its
  rest), 223 and 473 (the first and the last frame a window of 6 frames 50 steps apart reads at put_back_long's
  last aliased frame);
- swap: frame 0 (the cue), and the ends of the rests after the first and the second move pooled (layout 0 after
  its first move is layout 1 after its second, and the other way round);
- hidden_goal_maze (the goal arm; its recorder's 240x240 camera): frame 0 (the goal's marker shown), the first
  frame with the marker hidden, and the last frame before the expert steers to the goal (its own step per seed).

    .venv/bin/python -m benchmarks.camera_aliasing > benchmarks/results/camera_aliasing.md
"""

import argparse
import dataclasses

import numpy as np
import torch

from benchmarks.common import machine_info
from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.sim import aloha_scripted
from lerobot_chronos.sim.hidden_goal_maze import env as hidden_goal_maze
from lerobot_chronos.sim.hidden_goal_maze.expert import expert_episode
from lerobot_chronos.sim.memory_tasks import PUT_BACK_LONG, SWAP, home_frames, with_variant
from lerobot_chronos.sim.rendering import CameraRig
from lerobot_chronos.tokens import FrozenImageEncoder

SEEDS = range(100, 124)  # not the demonstrations' seeds 0..; 24 seeds: 72 put-back and 96 swap samples
FOLDS = 4
RIDGE = 0.01  # ridge penalty per feature dimension (standardised features)
IMAGE_SIZE = (240, 320)
PUT_BACK_FRAMES = {"cue": 60, "put_back": home_frames("put_back")[0], "window_first": 223, "window_last": 473}
SWAP_FRAMES = {"cue": 0, "after_first_move": home_frames("swap")[0], "after_second_move": home_frames("swap")[1]}


def encoder() -> FrozenImageEncoder:
    """The policy's frozen encoder, initialised as the cache command builds it without pretrained weights."""
    config = ChronosConfig(device="cpu")
    with torch.random.fork_rng():
        torch.manual_seed(0)  # the cache's default --seed
        return FrozenImageEncoder(config.vision_backbone, None, config.backbone_image_size)


def rendered(task, frames: dict[str, int], variants: int) -> dict[str, dict[tuple[int, int], np.ndarray]]:
    """{frame name: {(seed, variant): top-camera image}}, each scripted episode replayed up to the last frame."""
    task = dataclasses.replace(task, episode_length=max(frames.values()) + 1)
    mocap_env, joint_env = aloha_scripted.mocap_environment(task), aloha_scripted.joint_environment(task)
    rig = CameraRig(joint_env.physics, ["top"], *IMAGE_SIZE, "fast")
    images = {name: {} for name in frames}
    for seed in SEEDS:
        for variant in range(variants):
            replay = aloha_scripted.scripted_episode(with_variant(task, variant), seed, mocap_env, joint_env).replay
            for name, frame in frames.items():
                aloha_scripted.set_configuration(joint_env.physics, replay.qpos[frame])
                images[name][seed, variant] = rig.render()["top"]
    return images


def samples(images: dict[tuple[int, int], np.ndarray], encode: FrozenImageEncoder) -> tuple[np.ndarray, ...]:
    """(flattened features, labels: the start layouts, seeds) of one frame's images."""
    keys = sorted(images)
    batch = torch.from_numpy(np.stack([images[key] for key in keys])).permute(0, 3, 1, 2).float() / 255
    with torch.inference_mode():
        features = encode(batch).flatten(1).double().numpy()
    return features, np.array([variant for _, variant in keys]), np.array([seed for seed, _ in keys])


def held_out_accuracy(features: np.ndarray, labels: np.ndarray, seeds: np.ndarray) -> float:
    """Accuracy of a ridge classifier (one-hot targets, features standardised on the training folds) on held-out
    seeds, over ``FOLDS`` folds by seed."""
    classes = np.unique(labels)
    fold = np.searchsorted(np.unique(seeds), seeds) % FOLDS
    correct = 0
    for k in range(FOLDS):
        train, test = fold != k, fold == k
        mean, std = features[train].mean(0), features[train].std(0) + 1e-6
        a, b = (features[train] - mean) / std, (features[test] - mean) / std
        targets = (labels[train, None] == classes).astype(float) - 1 / len(classes)
        dual = np.linalg.solve(a @ a.T + RIDGE * a.shape[1] * np.eye(len(a)), targets)  # ridge in its dual form
        correct += int((classes[(b @ a.T @ dual).argmax(1)] == labels[test]).sum())
    return correct / len(labels)


def put_back_accuracies(encode: FrozenImageEncoder) -> dict[str, float]:
    """Held-out accuracy of the origin (chance 1/3) at each of ``PUT_BACK_FRAMES``."""
    images = rendered(PUT_BACK_LONG, PUT_BACK_FRAMES, 3)
    return {name: held_out_accuracy(*samples(images[name], encode)) for name in PUT_BACK_FRAMES}


def swap_accuracies(encode: FrozenImageEncoder) -> dict[str, float]:
    """Held-out accuracy of the layout (chance 1/2) at the cue and at both aliased rests pooled."""
    images = rendered(SWAP, SWAP_FRAMES, 2)
    first, second = samples(images["after_first_move"], encode), samples(images["after_second_move"], encode)
    pooled = tuple(np.concatenate(parts) for parts in zip(first, second, strict=True))
    return {"cue": held_out_accuracy(*samples(images["cue"], encode)), "aliased": held_out_accuracy(*pooled)}


def maze_accuracies(encode: FrozenImageEncoder, seeds: range = SEEDS) -> dict[str, float]:
    """Held-out accuracy of the goal arm (chance 1/3) with the marker shown, at the first frame it is hidden, and at
    the last frame before the expert turns towards the goal; episodes of ``seeds`` (the expert renders every step,
    ~2 s per episode)."""
    env = hidden_goal_maze.HiddenGoalMazeEnv(cameras=[hidden_goal_maze.CAMERA])
    images = {"cue": {}, "hidden": {}, "before_turn": {}}
    try:
        for seed in seeds:
            for goal in range(len(hidden_goal_maze.GOAL_CELLS)):
                episode = expert_episode(seed, env, goal=goal)
                for name, frame in [("cue", 0), ("hidden", env.goal_visible_steps), ("before_turn", episode.switch_step)]:
                    images[name][seed, goal] = episode.images[frame]
    finally:
        env.close()
    return {name: held_out_accuracy(*samples(frames, encode)) for name, frames in images.items()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.parse_args(argv)
    torch.set_num_threads(1)
    encode = encoder()
    put_back, swap, maze = put_back_accuracies(encode), swap_accuracies(encode), maze_accuracies(encode)
    machine = machine_info(threads=1)
    print(f"Held-out accuracy from the top camera's frozen features, {len(SEEDS)} seeds ({SEEDS[0]}-{SEEDS[-1]}) "
          f"per start layout (the maze: per goal), {FOLDS} folds by seed; {machine['cpu_model']}, torch {machine['torch']}, 1 thread.\n")
    print("| task | frame | what it shows | accuracy | chance |\n|---|---:|---|---:|---:|")
    rows = [("put_back", PUT_BACK_FRAMES["cue"], "the block grasped on its origin pad", put_back["cue"], 1 / 3),
            ("put_back", PUT_BACK_FRAMES["put_back"], "aliased: end of the rest", put_back["put_back"], 1 / 3),
            ("put_back_long", PUT_BACK_FRAMES["window_first"], "aliased: first frame of the 6-frame window",
             put_back["window_first"], 1 / 3),
            ("put_back_long", PUT_BACK_FRAMES["window_last"], "aliased: last frame before the origin shows",
             put_back["window_last"], 1 / 3),
            ("swap", SWAP_FRAMES["cue"], "both blocks on their start pads", swap["cue"], 1 / 2),
            ("swap", f"{SWAP_FRAMES['after_first_move']}, {SWAP_FRAMES['after_second_move']}",
             "aliased: ends of the first two rests, pooled", swap["aliased"], 1 / 2),
            ("hidden_goal_maze", 0, "the goal's marker shown", maze["cue"], 1 / 3),
            ("hidden_goal_maze", hidden_goal_maze.GOAL_VISIBLE_STEPS, "aliased: the marker hidden", maze["hidden"], 1 / 3),
            ("hidden_goal_maze", "131-140", "aliased: the last frame before the turn to the goal", maze["before_turn"],
             1 / 3)]
    for task, frame, shows, accuracy, chance in rows:
        print(f"| {task} | {frame} | {shows} | {accuracy:.2f} | {chance:.2f} |")


if __name__ == "__main__":
    main()
