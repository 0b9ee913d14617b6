"""The paper's representation figure for our tasks: roll out a trained Chronos policy twice from the scene
of one seed, once for each of two values of what the task must remember (put-back's pad of origin, swap's
block layout, the maze's goal arm; the seed's offsets and start noise are shared), and plot the first
principal component of the state token x_t and of the history context y_t over time. Where the two
episodes look alike (aliased moments), x_t cannot tell them apart; if memory works, y_t still can.

    .venv/bin/python -m benchmarks.representation_figure --policy PATH --task hidden_goal_maze --seed 1000 \
        --variants 0 2 --out benchmarks/results/representation_hidden_goal_maze.png

The PCA is fitted on the tokens of both episodes together (one basis per signal). The first component
mostly follows the task's phase, which both episodes share; so a third panel shows the distance between the
two episodes at each step, ||a_t - b_t|| over the RMS norm of the centred signal, for x_t and for y_t, and
shades the aliased steps: those where the raw observations (joint positions, object poses) of the two
episodes differ by less than ALIASED (1 cm / 0.01 rad) in every coordinate. There the script prints both
mean distances.
"""

import argparse
from pathlib import Path

import matplotlib
import numpy as np
from lerobot.policies.factory import make_pre_post_processors

from benchmarks.rollouts import ALIASED, TASKS, record_episode
from lerobot_chronos.modeling_chronos import ChronosPolicy

RESET_OPTION = {"put_back": "variant", "put_back_long": "variant", "swap": "variant", "hidden_goal_maze": "goal"}  # reset option naming it

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def first_component(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    both = np.concatenate([a, b])
    mean = both.mean(0)
    _, _, vt = np.linalg.svd(both - mean, full_matrices=False)
    return (a - mean) @ vt[0], (b - mean) @ vt[0]


def episode_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """||a_t - b_t|| / RMS norm of the centred signal of both episodes, over the common steps."""
    n = min(len(a), len(b))
    both = np.concatenate([a, b])
    scale = np.sqrt(((both - both.mean(0)) ** 2).sum(1).mean())
    return np.linalg.norm(a[:n] - b[:n], axis=1) / scale


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True)
    parser.add_argument("--task", choices=sorted(TASKS), required=True)
    parser.add_argument("--seed", type=int, required=True, help="the scene both episodes start from")
    parser.add_argument("--variants", type=int, nargs=2, required=True,
                        help="the two values to remember: pad of origin / block layout / goal arm (0-based)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)

    policy = ChronosPolicy.from_pretrained(args.policy)
    if policy.config.image_features:
        raise SystemExit("This figure script rolls out state-only policies.")
    pre, post = make_pre_post_processors(policy.config, pretrained_path=args.policy)
    env = TASKS[args.task].make_env([])  # capped at the task's episode length, as lerobot-eval runs it
    option = RESET_OPTION[args.task]
    (xa, ya, oa), (xb, yb, ob) = (record_episode(policy, pre, post, env, args.seed, {option: v}) for v in args.variants)
    env.close()

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, (name, a, b) in zip(axes[:2], [("state token $x_t$", xa, xb), ("history context $y_t$", ya, yb)], strict=True):
        pa, pb = first_component(a, b)
        ax.plot(pa, label=f"{option} {args.variants[0]}")
        ax.plot(pb, label=f"{option} {args.variants[1]}", linestyle="--")
        ax.set_ylabel(f"PC1 of {name}")
        ax.legend(loc="upper right")
    dx, dy = episode_distance(xa, xb), episode_distance(ya, yb)
    n = len(dx)
    aliased = np.abs(oa[:n] - ob[:n]).max(1) < ALIASED
    axes[2].plot(dx, label="$x_t$")
    axes[2].plot(dy, label="$y_t$")
    axes[2].fill_between(np.arange(len(dx)), 0, 1, where=aliased, transform=axes[2].get_xaxis_transform(),
                         color="grey", alpha=0.2, label="aliased observations")
    axes[2].set_ylabel("distance between\nthe two episodes")
    axes[2].legend(loc="upper right")
    there = f"; there, mean distance x_t {dx[aliased].mean():.3f}, y_t {dy[aliased].mean():.3f}" if aliased.any() else ""
    print(f"aliased steps (observations within {ALIASED}): {aliased.sum()} of {n}{there}")
    axes[-1].set_xlabel("control step t")
    fig.suptitle(f"Chronos on {args.task} (seed {args.seed}): first principal component over time")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
