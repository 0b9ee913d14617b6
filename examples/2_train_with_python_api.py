"""Train Chronos on a LeRobotDataset through LeRobot's Python API (the loop lerobot-train runs, by hand).

    .venv/bin/python examples/2_train_with_python_api.py --root outputs/data/transfer_cube --steps 200

Every batch element is one whole episode: the config's delta indices ask the dataset for the window
range(-T, T) around each sampled frame, and the policy keeps the episode's un-padded span.
"""

import argparse
from pathlib import Path

import torch
from lerobot.configs.types import FeatureType
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.utils.feature_utils import dataset_to_policy_features

from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.modeling_chronos import ChronosPolicy
from lerobot_chronos.presets import CPU_PRESET
from lerobot_chronos.video_backend import video_backend
from lerobot_chronos.processor_chronos import make_chronos_pre_post_processors

parser = argparse.ArgumentParser()
parser.add_argument("--root", type=Path, default=Path("outputs/data/transfer_cube"))
parser.add_argument("--repo-id", default="local/aloha_sim_transfer_cube_scripted")
parser.add_argument("--steps", type=int, default=200)
parser.add_argument("--output", type=Path, default=Path("outputs/train/chronos_python_api"))
args = parser.parse_args()

meta = LeRobotDatasetMetadata(args.repo_id, root=args.root)
features = dataset_to_policy_features(meta.features)
config = ChronosConfig(
    **CPU_PRESET,  # the CPU size of the main job; ChronosConfig's own defaults are the paper's 0.3B model
    pretrained_backbone_weights=None, device="cpu",
    output_features={k: f for k, f in features.items() if f.type is FeatureType.ACTION},
    input_features={k: f for k, f in features.items() if f.type is not FeatureType.ACTION},
)
policy = ChronosPolicy(config, dataset_meta=meta)  # as make_policy does: camera features' statistics come from it
preprocessor, postprocessor = make_chronos_pre_post_processors(config, dataset_stats=meta.stats)

dataset = LeRobotDataset(args.repo_id, root=args.root, delta_timestamps=resolve_delta_timestamps(config, meta),
                         video_backend=video_backend())  # torchcodec where FFmpeg is installed, else pyav
loader = torch.utils.data.DataLoader(dataset, batch_size=2, shuffle=True, drop_last=True)
optimizer = config.get_optimizer_preset().build(policy.get_optim_params())

policy.train()
step = 0
while step < args.steps:
    for batch in loader:
        loss, info = policy.forward(preprocessor(batch))
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), config.optimizer_grad_clip_norm)
        optimizer.step()
        optimizer.zero_grad()
        if step % 20 == 0:
            print(f"step {step}: loss {loss.item():.4f} {info}")
        step += 1
        if step >= args.steps:
            break

policy.save_pretrained(args.output)
preprocessor.save_pretrained(args.output)
postprocessor.save_pretrained(args.output)
print(f"saved to {args.output}")
