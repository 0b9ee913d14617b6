"""Can the remembered choice be read from the state token x_t, or only from the history context y_t, at
aliased moments? The quantitative companion of benchmarks.representation_figure.

Rolls out a trained Chronos policy on many seeds, records x_t, y_t and the raw observation o_t (the joints and
the object poses; a policy trained from the camera reads the camera instead, rendered as its recording was) at
every step, and labels each step with what the episode must remember (put_back: the pad of origin;
swap: the pad red started on; hidden_goal_maze: the goal arm). A step is aliased when some step of an
episode with another label has an observation within ALIASED (1 cm / 0.01 rad) in every coordinate. On
the aliased steps, a linear probe (ridge regression, fitted on even seeds and scored on odd seeds and vice
versa, classes weighted equally) predicts the label from x_t and from y_t; the script prints both balanced
accuracies beside chance (1 / number of labels). x_t near chance and y_t well above it is the paper's claim.

Closed-loop rollouts rarely repeat an observation to that tolerance (velocities drift apart), so the aliased
steps can be few and from few episodes. The script therefore also probes every step, window by window of
WINDOW steps of episode time, from the raw observation o_t as well: where o_t is near chance the window is
aliased in the linear sense, and y_t above it is memory.

    .venv/bin/python -m benchmarks.memory_probe --policy PATH --task put_back --seeds 1000 1029

On demonstration histories: with ``--demonstrations ROOT`` the seeds are the recording's (the policy's training
scenes) and the env executes each episode's demonstrated actions throughout while the policy reads every
observation (``memory_choices --handover`` at the episode's length), so x_t and y_t are the policy's on the very
histories it was trained on, and the policy's own failures of execution cannot blur the probe:

    .venv/bin/python -m benchmarks.memory_probe --policy PATH --task put_back --seeds 0 19 --demonstrations DATASET_ROOT
"""

import argparse
from pathlib import Path

import numpy as np
import torch
from lerobot.policies.factory import make_pre_post_processors

from benchmarks.memory_choices import demonstration_actions
from benchmarks.rollouts import ALIASED, TASKS, policy_cameras, record_episode
from lerobot_chronos.modeling_chronos import ChronosPolicy

RIDGE = 1.0  # ridge penalty of the probe, on standardised features
WINDOW = 20  # steps of episode time per window of the time-resolved probe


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


def scorable(labels: np.ndarray, episodes: np.ndarray, n_classes: int) -> bool:
    """Whether every one of the n_classes labels has steps in both folds (even and odd seeds): a label missing
    from a training fold can never be predicted, which would pull the score below chance."""
    return len({(label, seed % 2) for label, seed in zip(labels, episodes)}) == 2 * n_classes


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True)
    parser.add_argument("--task", choices=sorted(TASKS), required=True)
    parser.add_argument("--seeds", type=int, nargs=2, default=[1000, 1029], help="first and last seed")
    parser.add_argument("--demonstrations", type=Path,
                        help="the recording whose seeds these are: every episode executes its demonstration's actions")
    args = parser.parse_args(argv)
    seeds = range(args.seeds[0], args.seeds[1] + 1)
    demonstrated = ({} if args.demonstrations is None else  # every recorded action: no episode is longer
                    demonstration_actions(args.demonstrations, args.task, seeds, steps=10**9))
    policy = ChronosPolicy.from_pretrained(args.policy)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=args.policy)
    task = TASKS[args.task]
    env = task.make_env(policy_cameras(policy.config))
    xs, ys, observations, labels, episodes, times = [], [], [], [], [], []
    for seed in seeds:
        x, y, o = record_episode(policy, pre, post, env, seed, leading_actions=demonstrated.get(seed))
        n = len(x)
        xs.append(x), ys.append(y), observations.append(o)
        labels += [task.remembered(env, seed)] * n
        episodes += [seed] * n
        times += range(n)
    env.close()
    x, y, o = np.concatenate(xs), np.concatenate(ys), np.concatenate(observations)
    labels, episodes, times = np.array(labels), np.array(episodes), np.array(times)
    mask = aliased_steps(o, labels)
    n_classes = len(np.unique(labels))
    print(f"{args.task}: {len(np.unique(episodes))} episodes, {len(labels)} steps, {mask.sum()} aliased "
          f"(observation within {ALIASED} of a step with another label), from {len(np.unique(episodes[mask]))} episodes")
    if scorable(labels[mask], episodes[mask], n_classes):
        for name, features in (("x_t", x), ("y_t", y)):
            accuracy = two_fold_accuracy(features[mask], labels[mask], episodes[mask])
            print(f"  label from {name} at aliased steps: {100 * accuracy:.0f}% balanced accuracy (chance {100 / n_classes:.0f}%)")
    else:
        print("  not scored: the aliased steps do not cover every label in both folds (even and odd seeds)")
    print(f"label by window of episode time, every step (balanced accuracy, chance {100 / n_classes:.0f}%):")
    for start in range(0, times.max() + 1, WINDOW):
        window = (times >= start) & (times < start + WINDOW)
        if not scorable(labels[window], episodes[window], n_classes):
            continue
        scores = [two_fold_accuracy(f[window], labels[window], episodes[window]) for f in (o, x, y)]
        print(f"  t {start}-{start + WINDOW - 1} ({len(np.unique(episodes[window]))} episodes): "
              + ", ".join(f"{name} {100 * a:.0f}%" for name, a in zip(("o_t", "x_t", "y_t"), scores)))


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    main()
