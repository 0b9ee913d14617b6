"""Can the remembered choice be read from the state token x_t, or only from the history context y_t, at
aliased moments? The quantitative companion of representation_figure.py.

Rolls out a trained state-only Chronos policy on many seeds, records x_t, y_t and the raw observation o_t
at every step, and labels each step with what the episode must remember (put_back: the pad of origin;
swap: the pad red started on; hidden_goal_maze: the goal arm). A step is aliased when some step of an
episode with another label has an observation within ALIASED (1 cm / 0.01 rad) in every coordinate. On the aliased steps, a linear probe
(ridge regression, fitted on even seeds and scored on odd seeds and vice versa, classes weighted equally)
predicts the label from x_t and from y_t; the script prints both balanced accuracies beside chance (1 / number of labels). x_t near chance and y_t well above it is the paper's claim.

    .venv/bin/python benchmarks/memory_probe.py --policy PATH --task put_back --seeds 1000 1029
"""

import argparse

import numpy as np
import torch
from lerobot.policies.factory import make_pre_post_processors
from memory_choices import TASKS
from representation_figure import ALIASED, rollout

from lerobot_chronos.modeling_chronos import ChronosPolicy

RIDGE = 1.0  # ridge penalty of the probe, on standardised features

def aliased_steps(observations: np.ndarray, labels: np.ndarray, chunk: int = 512) -> np.ndarray:
    """Mask of the steps with an observation within ALIASED of a step carrying another label."""
    mask = np.zeros(len(observations), dtype=bool)
    for start in range(0, len(observations), chunk):
        block = observations[start : start + chunk]
        close = (np.abs(block[:, None, :] - observations[None, :, :]).max(-1) < ALIASED)
        close &= labels[start : start + chunk, None] != labels[None, :]
        mask[start : start + chunk] = close.any(1)
    return mask


def two_fold_accuracy(features: np.ndarray, labels: np.ndarray, episodes: np.ndarray) -> float:
    """Balanced accuracy of a linear probe (ridge regression on one-hot labels, standardised features,
    RIDGE) fitted on the even-seed episodes and scored on the odd ones, and the other way round. Classes
    weigh equally in the fit and in the score, so a feature without information scores about 1 / number of
    classes. (Leave-one-episode-out would score such a feature below chance: removing an episode moves its
    own class away from it.)"""
    classes = np.unique(labels)
    one_hot = (labels[:, None] == classes[None]).astype(float)
    predicted = np.empty_like(labels)
    for fold in (0, 1):
        train, test = episodes % 2 != fold, episodes % 2 == fold
        mean, std = features[train].mean(0), features[train].std(0) + 1e-6
        z_train = np.c_[(features[train] - mean) / std, np.ones(train.sum())]
        z_test = np.c_[(features[test] - mean) / std, np.ones(test.sum())]
        weight = 1.0 / (one_hot[train] @ one_hot[train].sum(0))  # 1 / size of the step's class
        gram = z_train.T @ (weight[:, None] * z_train) + RIDGE * np.eye(z_train.shape[1])
        coefficients = np.linalg.solve(gram, z_train.T @ (weight[:, None] * one_hot[train]))
        predicted[test] = classes[(z_test @ coefficients).argmax(1)]
    return float(np.mean([np.mean(predicted[labels == c] == c) for c in classes]))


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
    make_env, label_of, _ = TASKS[args.task]
    env = make_env()
    xs, ys, observations, labels, episodes = [], [], [], [], []
    for seed in range(args.seeds[0], args.seeds[1] + 1):
        x, y, o = rollout(policy, pre, post, env, seed)
        n = len(x)
        xs.append(x), ys.append(y), observations.append(o)
        labels += [label_of(env, seed)] * n
        episodes += [seed] * n
    env.close()
    x, y, o = np.concatenate(xs), np.concatenate(ys), np.concatenate(observations)
    labels, episodes = np.array(labels), np.array(episodes)
    mask = aliased_steps(o, labels)
    chance = 1 / len(np.unique(labels[mask])) if mask.any() else float("nan")
    print(f"{args.task}: {len(np.unique(episodes))} episodes, {len(labels)} steps, {mask.sum()} aliased "
          f"(observation within {ALIASED} of a step with another label)")
    if mask.any():
        for name, features in (("x_t", x), ("y_t", y)):
            accuracy = two_fold_accuracy(features[mask], labels[mask], episodes[mask])
            print(f"  label from {name} at aliased steps: {100 * accuracy:.0f}% balanced accuracy (chance {100 * chance:.0f}%)")


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    main()
