"""Record scripted ALOHA demonstrations into a LeRobotDataset v3 with the Python API.

    .venv/bin/python examples/1_record_dataset.py --root outputs/data/transfer_cube --episodes 5

The same as `lerobot-chronos-record --task transfer_cube --root ... --num-episodes 5`.
"""

import argparse
from pathlib import Path

from lerobot.datasets import LeRobotDataset

from lerobot_chronos.sim.record import record_dataset
from lerobot_chronos.video_backend import video_backend

parser = argparse.ArgumentParser()
parser.add_argument("--task", default="transfer_cube")
parser.add_argument("--root", type=Path, default=Path("outputs/data/transfer_cube"))
parser.add_argument("--episodes", type=int, default=5)
parser.add_argument("--cameras", nargs="*", default=[], help="e.g. top; none records state only")
args = parser.parse_args()

summary = record_dataset(args.task, args.root, num_episodes=args.episodes, cameras=args.cameras,
                         image_height=240, image_width=320)
print(summary)

# video_backend(): torchcodec where FFmpeg is installed, else pyav without torchcodec's tracebacks
dataset = LeRobotDataset(f"local/aloha_sim_{args.task}_scripted", root=args.root, video_backend=video_backend())
print(f"{dataset.num_episodes} episodes, {dataset.num_frames} frames, features: {sorted(dataset.features)}")
