"""Load a Chronos policy from a local folder or the Hugging Face hub and roll it out in a gymnasium
env, saving a video.

    .venv/bin/python examples/3_rollout_with_video.py --policy outputs/train/chronos_python_api
    .venv/bin/python examples/3_rollout_with_video.py --policy you/chronos-transfer-cube   # from the hub
"""

import argparse
from pathlib import Path

import gymnasium as gym
import imageio
import torch
from lerobot.envs.utils import preprocess_observation
from lerobot.policies.factory import make_pre_post_processors

from lerobot_chronos.modeling_chronos import ChronosPolicy  # importing lerobot_chronos registers the envs

parser = argparse.ArgumentParser()
parser.add_argument("--policy", required=True, help="a folder written by save_pretrained, or a hub repo id")
parser.add_argument("--task", default="transfer_cube")
parser.add_argument("--seed", type=int, default=1000)
parser.add_argument("--max-steps", type=int, default=400)
parser.add_argument("--video", type=Path, default=Path("outputs/rollout.mp4"))
args = parser.parse_args()

policy = ChronosPolicy.from_pretrained(args.policy)
preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path=args.policy)
cameras = [k.removeprefix("observation.images.") for k in policy.config.image_features]
env = gym.make("lerobot_chronos/Aloha-v0", task=args.task, cameras=cameras,
               visualization_height=240, visualization_width=320, max_episode_steps=args.max_steps)

observation, _ = env.reset(seed=args.seed)
policy.reset()  # new episode: clear the SSM state, latent and action history
frames, success = [env.render()], False
for _ in range(args.max_steps):
    batch = preprocess_observation({k: v[None] if not isinstance(v, dict) else {c: im[None] for c, im in v.items()}
                                    for k, v in observation.items()})
    with torch.inference_mode():
        action = postprocessor(policy.select_action(preprocessor(batch)))
    observation, reward, terminated, truncated, info = env.step(action[0].numpy())
    frames.append(env.render())
    success = bool(info.get("is_success", False))
    if terminated or truncated:
        break

args.video.parent.mkdir(parents=True, exist_ok=True)
imageio.mimsave(args.video, frames, fps=env.metadata["render_fps"])
print(f"success: {success}; {len(frames) - 1} steps; video: {args.video}")
