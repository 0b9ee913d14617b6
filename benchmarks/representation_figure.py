"""The paper's representation figure for our tasks: roll out a trained Chronos policy from two seeds
whose histories differ, and plot the first principal component of the state token x_t and of the
history context y_t over time. Where the two episodes look alike (aliased moments), x_t cannot tell
them apart; if memory works, y_t still can.

    .venv/bin/python benchmarks/representation_figure.py --policy PATH --task put_back --seeds 0 2 \
        --out benchmarks/results/representation_put_back.png

The PCA is fitted on the tokens of both episodes together (one basis per signal).
"""

import argparse
from pathlib import Path

import gymnasium as gym
import matplotlib
import numpy as np
import torch
from lerobot.envs.utils import preprocess_observation
from lerobot.policies.factory import make_pre_post_processors

from lerobot_chronos.modeling_chronos import ChronosPolicy
from lerobot_chronos.sim.env_configs import GYM_ID

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def rollout(policy, pre, post, env, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(x_t, y_t) for t = 1..steps of one closed-loop episode, each (steps, d)."""
    tokens, contexts = [], []
    observe = policy._observe

    def recording_observe(batch):
        x, y = observe(batch)
        tokens.append(x[0].clone())
        contexts.append(y[0].clone())
        return x, y

    policy._observe = recording_observe
    try:
        observation, _ = env.reset(seed=seed)
        policy.reset()
        for _ in range(steps):
            batch = preprocess_observation({k: v[None] for k, v in observation.items() if not isinstance(v, dict)})
            with torch.inference_mode():
                action = post(policy.select_action(pre(batch)))
            observation, _, terminated, truncated, _ = env.step(action[0].numpy())
            if terminated or truncated:
                break
    finally:
        policy._observe = observe
    return torch.stack(tokens).numpy(), torch.stack(contexts).numpy()


def first_component(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    both = np.concatenate([a, b])
    mean = both.mean(0)
    _, _, vt = np.linalg.svd(both - mean, full_matrices=False)
    return (a - mean) @ vt[0], (b - mean) @ vt[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True)
    parser.add_argument("--task", required=True)
    parser.add_argument("--seeds", type=int, nargs=2, required=True, help="two seeds with different histories")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()

    policy = ChronosPolicy.from_pretrained(args.policy)
    if policy.config.image_features:
        raise SystemExit("This figure script rolls out state-only policies.")
    pre, post = make_pre_post_processors(policy.config, pretrained_path=args.policy)
    env = gym.make(GYM_ID, task=args.task, max_episode_steps=args.steps)
    (xa, ya), (xb, yb) = (rollout(policy, pre, post, env, s, args.steps) for s in args.seeds)
    env.close()

    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for ax, (name, a, b) in zip(axes, [("state token $x_t$", xa, xb), ("history context $y_t$", ya, yb)], strict=True):
        pa, pb = first_component(a, b)
        ax.plot(pa, label=f"seed {args.seeds[0]}")
        ax.plot(pb, label=f"seed {args.seeds[1]}", linestyle="--")
        ax.set_ylabel(f"PC1 of {name}")
        ax.legend(loc="upper right")
    axes[-1].set_xlabel("control step t")
    fig.suptitle(f"Chronos on {args.task}: first principal component over time")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
