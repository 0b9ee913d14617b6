"""Can the remembered choice be read from the state token x_t, or only from the history context y_t, at
aliased moments? The quantitative companion of representation_figure.py.

Rolls out a trained state-only Chronos policy on many seeds, records x_t, y_t and the raw observation o_t
at every step, and labels each step with what the episode must remember (put_back: the pad of origin;
hidden_goal_maze: the goal arm). A step is aliased when some step of an episode with another label has an
observation within ALIASED (1 cm / 0.01 rad) in every coordinate. On the aliased steps, a linear probe
(ridge regression, leave-one-episode-out) predicts the label from x_t and from y_t; the script prints both
accuracies beside the majority class. x_t near chance and y_t well above it is the paper's claim.

    .venv/bin/python benchmarks/memory_probe.py --policy PATH --task put_back --seeds 1000 1029
"""

import argparse

import gymnasium as gym
import numpy as np
import torch
from lerobot.policies.factory import make_pre_post_processors
from representation_figure import ALIASED, rollout

from lerobot_chronos.modeling_chronos import ChronosPolicy
from lerobot_chronos.sim.env_configs import GYM_ID
from lerobot_chronos.sim.memory_envs import MAZE_GYM_ID
from lerobot_chronos.sim.memory_tasks import put_back_origin, put_back_poses

RIDGE = 1.0  # ridge penalty of the probe, on standardised features

TASKS = {  # env factory, label of an episode after reset(seed)
    "put_back": (lambda: gym.make(GYM_ID, task="put_back"), lambda env, seed: put_back_origin(put_back_poses(seed))),
    "hidden_goal_maze": (lambda: gym.make(MAZE_GYM_ID), lambda env, seed: env.unwrapped.goal_arm),
}


def aliased_steps(observations: np.ndarray, labels: np.ndarray, chunk: int = 512) -> np.ndarray:
    """Mask of the steps with an observation within ALIASED of a step carrying another label."""
    mask = np.zeros(len(observations), dtype=bool)
    for start in range(0, len(observations), chunk):
        block = observations[start : start + chunk]
        close = (np.abs(block[:, None, :] - observations[None, :, :]).max(-1) < ALIASED)
        close &= labels[start : start + chunk, None] != labels[None, :]
        mask[start : start + chunk] = close.any(1)
    return mask


def leave_one_episode_out_accuracy(features: np.ndarray, labels: np.ndarray, episodes: np.ndarray) -> float:
    """Accuracy of a linear probe (ridge regression on one-hot labels, standardised features, RIDGE), each
    episode's steps classified by a probe fitted on the other episodes."""
    classes = np.unique(labels)
    one_hot = (labels[:, None] == classes[None]).astype(float)
    correct = 0
    for episode in np.unique(episodes):
        train, test = episodes != episode, episodes == episode
        mean, std = features[train].mean(0), features[train].std(0) + 1e-6
        z_train = np.c_[(features[train] - mean) / std, np.ones(train.sum())]
        z_test = np.c_[(features[test] - mean) / std, np.ones(test.sum())]
        weights = np.linalg.solve(z_train.T @ z_train + RIDGE * np.eye(z_train.shape[1]), z_train.T @ one_hot[train])
        correct += (classes[(z_test @ weights).argmax(1)] == labels[test]).sum()
    return correct / len(labels)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True)
    parser.add_argument("--task", choices=sorted(TASKS), required=True)
    parser.add_argument("--seeds", type=int, nargs=2, default=[1000, 1029], help="first and last seed")
    args = parser.parse_args()
    policy = ChronosPolicy.from_pretrained(args.policy)
    if policy.config.image_features:
        raise SystemExit("This probe rolls out state-only policies.")
    pre, post = make_pre_post_processors(policy.config, pretrained_path=args.policy)
    make_env, label_of = TASKS[args.task]
    env = make_env()
    xs, ys, observations, labels, episodes = [], [], [], [], []
    for seed in range(args.seeds[0], args.seeds[1] + 1):
        x, y, o = rollout(policy, pre, post, env, seed, env.spec.max_episode_steps)
        n = len(x)
        xs.append(x), ys.append(y), observations.append(o[:n])
        labels += [str(label_of(env, seed))] * n
        episodes += [seed] * n
    env.close()
    x, y, o = np.concatenate(xs), np.concatenate(ys), np.concatenate(observations)
    labels, episodes = np.array(labels), np.array(episodes)
    mask = aliased_steps(o, labels)
    chance = max(np.mean(labels[mask] == c) for c in np.unique(labels)) if mask.any() else float("nan")
    print(f"{args.task}: {len(np.unique(episodes))} episodes, {len(labels)} steps, {mask.sum()} aliased "
          f"(observation within {ALIASED} of a step with another label)")
    if mask.any():
        for name, features in (("x_t", x), ("y_t", y)):
            accuracy = leave_one_episode_out_accuracy(features[mask], labels[mask], episodes[mask])
            print(f"  label from {name} at aliased steps: {100 * accuracy:.0f}% (majority class {100 * chance:.0f}%)")


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    main()
