"""Can Chronos's image descriptor say where the cube is? A probe of the cached frozen-backbone features.

On a hub-format transfer-cube recording (top camera only, no object poses), the policy's image adapter of eq.
image_global (tokens.ImageAdapter: per-location projection, attention pooling, rho_img, at the CPU preset's width)
is trained with a linear read-out to regress the cube's position from F_t of the feature cache, on the first
episodes, and scored on held-out episodes: R^2 averaged over x, y, z, and the root-mean-square error per axis in
millimetres (the cube is 20 mm wide; a grasp has a few millimetres to spare). Two variants of the adapter's input,
each with every seed: ``raw`` F_t, and ``standardised`` F_t (eq. feature_standardisation, the policy's default),
with the statistics of the training frames. The report also gives how much F_t varies across the M locations of
a frame against across frames at one location (mean standard deviations). The cube's positions come from a state
recording of the same seeds (``lerobot-chronos-record`` without cameras: its ``observation.environment_state``); the
joints of both recordings must agree frame by frame.

    .venv/bin/python -m benchmarks.feature_probe --cache outputs/benchmarks/training_cost/cache \\
        --poses outputs/probe/transfer_cube_state --out benchmarks/results/feature_probe.json

The backbone is whatever built the cache (its manifest says which; here a random frozen ResNet18).
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE
from safetensors.torch import load_file
from torch import nn

from benchmarks.common import log, machine_info
from lerobot_chronos.feature_cache import CACHE_DIR, MANIFEST_FILE, STATISTICS_ROWS, CacheManifest, feature_statistics
from lerobot_chronos.presets import CPU_PRESET
from lerobot_chronos.tokens import ImageAdapter

def read_columns(root: Path, columns: list[str]) -> dict[str, np.ndarray]:
    """Columns of a LeRobotDataset v3's parquet files, in frame-index order: key -> (N, ...)."""
    frames = pd.concat([pd.read_parquet(p, columns=[*columns, "index"]) for p in sorted((root / "data").rglob("*.parquet"))])
    frames = frames.sort_values("index")
    return {c: np.stack(frames[c].to_numpy()).astype(np.float32) for c in columns}


def train_probe(features: torch.Tensor, target: torch.Tensor, train: torch.Tensor, test: torch.Tensor,
                steps: int, batch_size: int, seed: int, statistics: tuple[torch.Tensor, torch.Tensor] | None) -> torch.Tensor:
    """ImageAdapter (standardising with the training rows' feature ``statistics``, mean and std, unless None) + a
    linear read-out trained with Adam on the ``train`` rows; its predictions of the ``test`` rows."""
    torch.manual_seed(seed)
    adapter = ImageAdapter(tuple(features.shape[1:]), CPU_PRESET["proprio_dim"])
    if statistics is not None:
        adapter.set_feature_statistics(*statistics, len(train))
    model = nn.Sequential(adapter, nn.Linear(CPU_PRESET["proprio_dim"], target.shape[1]))
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(steps):
        rows = train[torch.randint(len(train), (batch_size,))]
        loss = nn.functional.mse_loss(model(features[rows]), target[rows])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        return torch.cat([model(features[rows]) for rows in test.split(1024)])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cache", type=Path, required=True, help="a feature-cache dataset (lerobot-chronos-cache-features)")
    parser.add_argument("--poses", type=Path, required=True, help="a state recording of the same seeds, with object poses")
    parser.add_argument("--camera", default="observation.images.top")
    parser.add_argument("--train-episodes", type=int, default=40, help="the first N episodes; the rest are held out")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    manifest = CacheManifest.read(args.cache / CACHE_DIR / MANIFEST_FILE)
    joints = read_columns(args.cache, [OBS_STATE])[OBS_STATE]
    poses = read_columns(args.poses, [OBS_STATE, OBS_ENV_STATE])
    if poses[OBS_STATE].shape != joints.shape or not np.allclose(poses[OBS_STATE], joints, atol=1e-5):
        raise SystemExit(f"{args.poses} is not a recording of the same episodes as {args.cache}: the joints differ.")
    features = load_file(args.cache / CACHE_DIR / f"{args.camera}.safetensors")["features"]  # (N, M, d_f) float16
    cube = torch.from_numpy(poses[OBS_ENV_STATE][:, :3])  # (N, 3) the cube's position
    split = manifest.episode_starts[args.train_episodes]
    mean, std = cube[:split].mean(0), cube[:split].std(0)
    train, test = torch.arange(split), torch.arange(split, len(cube))
    log(f"{len(train)} training frames, {len(test)} held-out frames, F_t {tuple(features.shape[1:])}")

    sample = features[::10].float()  # every 10th frame: (n, M, d_f)
    variation = {"across_locations": round(float(sample.std(1).mean()), 3), "across_frames": round(float(sample.std(0).mean()), 3)}
    statistics = {"raw": None, "standardised": feature_statistics(features[:split].split(STATISTICS_ROWS))}
    rows = []
    for variant in ("raw", "standardised"):
        for seed in range(args.seeds):
            start = time.monotonic()
            fit = train_probe(features, (cube - mean) / std, train, test, args.steps, args.batch_size, seed,
                              statistics[variant])
            squared_error = ((mean + std * fit - cube[test]) ** 2).mean(0)  # (3,) per axis
            r2 = float((1 - squared_error / cube[test].var(0, unbiased=False)).mean())
            rows.append({"features": variant, "seed": seed, "held_out_r2": round(r2, 3),
                         "rmse_mm": [round(1000 * float(e), 1) for e in squared_error.sqrt()],
                         "seconds": round(time.monotonic() - start)})
            log(f"{variant}, seed {seed}: {rows[-1]}")
    spread = [round(1000 * float(s), 1) for s in cube[test].std(0, unbiased=False)]
    result = {
        "command": "python -m benchmarks.feature_probe " + " ".join(sys.argv[1:] if argv is None else argv),
        "cache": {"backbone": manifest.backbone, "weights": manifest.pretrained_backbone_weights,
                  "image_size": manifest.backbone_image_size, "feature_shape": manifest.feature_shape},
        "target": "cube position (x, y, z) in metres, standardised on the training frames for the fit",
        "held_out_cube_std_mm": spread,
        "feature_std_mean": variation,
        "train_episodes": args.train_episodes, "held_out_episodes": len(manifest.episode_starts) - args.train_episodes,
        "steps": args.steps, "batch_size": args.batch_size, "rows": rows, "machine": machine_info(args.threads),
    }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"cube position spread on held-out frames (std, mm, x y z): {spread}")
    print(f"F_t standard deviation, mean: across the locations of a frame {variation['across_locations']}, across "
          f"frames at a location {variation['across_frames']}")
    for row in rows:
        print(f"{row['features']}, seed {row['seed']}: held-out R^2 {row['held_out_r2']}, RMSE (mm, x y z) {row['rmse_mm']}")


if __name__ == "__main__":
    main()
