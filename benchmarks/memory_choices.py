"""What a trained policy chose on a memory task, against what it had to remember: separates a memory
failure (wrong choice) from an execution failure (right choice, task not completed) in the success rate.

- put_back: the pad the block ends nearest, against the pad it came from (no choice if the block never
  reached the middle pad, or ends there), and how far from that pad's centre it ends;
- swap: at every aliased scene (red on the buffer, blue on a pad, the other pad empty) the block the policy
  moves next tells which pad it takes red to have started on (blue moves next right after red's first move,
  red right after blue's), against the pad red did start on;
- hidden_goal_maze: the arm the ball ends in, against the goal arm shown at the start.

    .venv/bin/python -m benchmarks.memory_choices --task put_back --policy PATH --seeds 1000 1019

PATH is any LeRobot policy checkpoint (Chronos, ACT, Diffusion, ...) trained on the task's state observations, or
on its top camera (the env then renders it as the hub-format recording does; the choices are read from the object
poses, which such a policy does not read).
Episode ``seed`` uses the scene of ``reset(seed=seed)`` and ``torch.manual_seed(seed)``, so a run repeats exactly.
``benchmarks.smoothness`` reads the same choices on ``lerobot-eval``'s own episodes (``CHOICES``, ``outcome``).

Where memory is lost along an episode: with ``--demonstrations ROOT --handover T`` the seeds are the recording's
(its training episodes) and each episode executes its demonstration's first T actions, the policy reading every
observation, then the policy's own from step T. A policy that succeeds from T = (just before the choice) but not
from T = 0 remembers what it saw of the demonstration but loses it along its own execution:

    .venv/bin/python -m benchmarks.memory_choices --task put_back_long --policy PATH --seeds 0 9 \
        --demonstrations DATASET_ROOT --handover 300
"""

import argparse
import json
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np
from lerobot.configs.policies import PreTrainedConfig
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.constants import ACTION
from lerobot.policies.factory import get_policy_class, make_pre_post_processors

from benchmarks.rollouts import TASKS, policy_cameras, run_episode
from lerobot_chronos.sim.hidden_goal_maze.env import GOAL_NAMES
from lerobot_chronos.sim.dataset_writer import SIDECAR
from lerobot_chronos.sim.memory_tasks import ON_PAD_RADIUS, PUT_BACK_PADS, SWAP_PADS, nearest_pad, stands_on

MOVED = 0.02  # a block this far (metres) from where it was has been picked up


def put_back_chosen(scenes: list[np.ndarray]) -> list[str]:
    """The pad of origin the block ends nearest; no choice if it never reached the middle pad (nothing to
    remember yet) or ends nearest it."""
    pads = [nearest_pad(poses[:2], PUT_BACK_PADS) for poses in scenes]
    return [pads[-1]] if "middle" in pads and pads[-1] != "middle" else []


def put_back_miss(scenes: list[np.ndarray], pad: str) -> float:
    """How far (metres) the block's centre ends from the centre of ``pad``: a right choice whose placement did not
    complete ends beyond ``ON_PAD_RADIUS`` (or tilted, or still held)."""
    return float(np.linalg.norm(scenes[-1][:2] - PUT_BACK_PADS[pad]))


def resting_pad(pose: np.ndarray) -> str | None:
    """The swap pad a block (free-joint pose) stands on, or None."""
    pad = nearest_pad(pose[:2], SWAP_PADS)
    return pad if stands_on(pose[:3], SWAP_PADS[pad]) else None


def swap_chosen(scenes: list[np.ndarray]) -> list[str]:
    """At each arrival at the aliased scene (red resting on the buffer, blue on pad P), the pad the policy
    takes red to have started on: the empty pad if it moves blue next (red's first move is behind), P if it
    moves red (blue's move is behind)."""
    poses = np.array(scenes)
    red, blue = poses[:, 0:7], poses[:, 7:14]
    choices, arrived = [], False
    for t in range(len(poses)):
        blue_pad = resting_pad(blue[t])
        aliased = resting_pad(red[t]) == "buffer" and blue_pad is not None
        if aliased and not arrived:
            empty_pad = "pad_1" if blue_pad == "pad_0" else "pad_0"
            red_moved = np.linalg.norm(red[t:, :3] - red[t, :3], axis=1) > MOVED
            blue_moved = np.linalg.norm(blue[t:, :3] - blue[t, :3], axis=1) > MOVED
            if red_moved.any() or blue_moved.any():
                red_first = red_moved.argmax() if red_moved.any() else len(red_moved)
                blue_first = blue_moved.argmax() if blue_moved.any() else len(blue_moved)
                choices.append(blue_pad if red_first < blue_first else empty_pad)
        arrived = aliased
    return choices


def maze_chosen(scenes: list[int | None]) -> list[str]:
    """The arm the ball ends in; no choice outside the arms."""
    return [] if scenes[-1] is None else [GOAL_NAMES[scenes[-1]]]


class ChoiceReader(NamedTuple):
    scene: str  # the env's method that returns what a choice is read from, at this step
    chosen: Callable[[list], list[str]]  # one episode's scenes (after the reset and after every step) -> its choices
    ends_on_wrong_choice: bool = False  # the env terminates an episode at a wrong choice (the maze: a wrong arm)


CHOICES = {
    "put_back": ChoiceReader("object_poses", put_back_chosen),
    "put_back_long": ChoiceReader("object_poses", put_back_chosen),
    "swap": ChoiceReader("object_poses", swap_chosen),
    "hidden_goal_maze": ChoiceReader("current_arm", maze_chosen, ends_on_wrong_choice=True),
}
# The choice of an episode that ended before its step limit without success, on an env that ends episodes at a
# wrong choice, where the scene of the step that ended it cannot be read (a vector env's autoreset replaced it).
UNSEEN_WRONG_CHOICE = "a wrong one, at the step that ended the episode"


SUCCESS, RIGHT_NOT_COMPLETED, WRONG, NO_CHOICE = OUTCOMES = (
    "success", "right choice, not completed", "wrong choice", "no choice made")  # the lines of the choice analysis


def outcome(success: bool, target: str, chosen: list[str]) -> str:
    """An episode's line of the choice analysis (one of OUTCOMES)."""
    if success:
        return SUCCESS
    if not chosen:
        return NO_CHOICE
    return RIGHT_NOT_COMPLETED if set(chosen) == {target} else WRONG


def demonstration_actions(root: Path, task: str, seeds: range, steps: int) -> dict[int, np.ndarray]:
    """The first ``steps`` actions of the recording's episode of each seed, (steps, action dim). Refuses a
    recording of another task and a seed it did not record."""
    sidecar = json.loads((root / SIDECAR).read_text())
    if sidecar["task"] != task:
        raise ValueError(f"{root} is a recording of {sidecar['task']!r}, not of --task {task!r}")
    missing = [seed for seed in seeds if seed not in sidecar["seeds"]]
    if missing:
        raise ValueError(f"{root} did not record seeds {missing}; it recorded {sidecar['seeds'][0]}-"
                         f"{sidecar['seeds'][-1]} ({len(sidecar['seeds'])} episodes, {SIDECAR})")
    dataset = LeRobotDataset(f"local/{task}", root=root)
    episodes = dataset.meta.episodes
    actions = {}
    for seed in seeds:
        episode = sidecar["seeds"].index(seed)
        start = episodes["dataset_from_index"][episode]
        end = min(episodes["dataset_to_index"][episode], start + steps)
        rows = dataset.hf_dataset.select(range(start, end))[ACTION]
        actions[seed] = np.stack(rows) if rows else np.empty((0, *dataset.meta.features[ACTION]["shape"]), np.float32)
    return actions


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=sorted(TASKS), required=True)
    parser.add_argument("--policy", required=True)
    parser.add_argument("--seeds", type=int, nargs=2, default=[1000, 1019], help="first and last seed")
    parser.add_argument("--demonstrations", type=Path, help="with --handover: the recording whose seeds these are")
    parser.add_argument("--handover", type=int, help="execute the demonstration's first T actions, then the policy's")
    args = parser.parse_args(argv)
    if (args.demonstrations is None) != (args.handover is None) or (args.handover is not None and args.handover < 0):
        parser.error("--demonstrations and --handover come together, --handover a number of steps >= 0")
    seeds = range(args.seeds[0], args.seeds[1] + 1)
    leading = ({} if args.handover is None else
               demonstration_actions(args.demonstrations, args.task, seeds, args.handover))
    policy = get_policy_class(PreTrainedConfig.from_pretrained(args.policy).type).from_pretrained(args.policy)
    policy.eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=args.policy)
    task, reader = TASKS[args.task], CHOICES[args.task]
    env = task.make_env(policy_cameras(policy.config))
    scene = getattr(env.unwrapped, reader.scene)
    outcomes = Counter()
    for seed in seeds:
        scenes = []
        _, success = run_episode(policy, pre, post, env, seed, on_step=lambda: scenes.append(scene()),
                                 leading_actions=leading.get(seed))
        scenes.append(scene())  # the scene the episode ended in
        target, chosen = task.remembered(env, seed), reader.chosen(scenes)
        outcomes[outcome(success, target, chosen)] += 1
        placed = ""
        if reader.chosen is put_back_chosen and chosen:
            end, miss = np.round(scenes[-1][:2], 3).tolist(), 100 * put_back_miss(scenes, chosen[0])
            placed = f", ended at (x, y) = {end}, {miss:.1f} cm from its centre (on it within {100 * ON_PAD_RADIUS:g})"
        print(f"seed {seed}: must choose {target}, chose {', '.join(chosen) or 'nothing'}, success {success}{placed}")
    print(dict(outcomes) if args.handover is None else f"handed over at step {args.handover}: {dict(outcomes)}")


if __name__ == "__main__":
    main()
