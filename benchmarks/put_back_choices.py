"""Where a trained policy puts the block back on ALOHA put-back, against where it came from: separates a
memory failure (wrong pad) from an execution failure (right pad, not placed) in the success rate.

    .venv/bin/python benchmarks/put_back_choices.py --policy PATH --seeds 1000 1019

PATH is any LeRobot policy checkpoint (Chronos, ACT, Diffusion, ...) trained on put-back state observations.
"""

import argparse
from collections import Counter

import gymnasium as gym
import numpy as np
import torch
from lerobot.envs.utils import preprocess_observation
from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.factory import get_policy_class, make_pre_post_processors

from lerobot_chronos.sim.env_configs import GYM_ID
from lerobot_chronos.sim.memory_tasks import PUT_BACK_PADS, nearest_pad, put_back_origin, put_back_poses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True)
    parser.add_argument("--seeds", type=int, nargs=2, default=[1000, 1019], help="first and last seed")
    args = parser.parse_args()
    policy = get_policy_class(PreTrainedConfig.from_pretrained(args.policy).type).from_pretrained(args.policy)
    policy.eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=args.policy)
    env = gym.make(GYM_ID, task="put_back")
    outcomes = Counter()
    for seed in range(args.seeds[0], args.seeds[1] + 1):
        observation, _ = env.reset(seed=seed)
        policy.reset()
        success = False
        for _ in range(env.spec.max_episode_steps):
            batch = preprocess_observation({k: v[None] for k, v in observation.items()})
            with torch.inference_mode():
                action = post(policy.select_action(pre(batch)))
            observation, _, terminated, truncated, info = env.step(action[0].numpy())
            success = bool(info.get("is_success", False))
            if terminated or truncated:
                break
        origin = put_back_origin(put_back_poses(seed))
        final = nearest_pad(np.asarray(observation["environment_state"][:2]), PUT_BACK_PADS)
        kind = "success" if success else ("right pad, not placed" if final == origin else f"ended near {'middle' if final == 'middle' else 'another pad'}")
        outcomes[kind] += 1
        print(f"seed {seed}: origin {origin}, block ends nearest {final}, success {success}")
    print(dict(outcomes))


if __name__ == "__main__":
    main()
