"""How far the video codec moves a camera's standardised frozen features (eq. feature_standardisation), beside how
far the scene's own motion moves them, for a range of floors of the features' deviation.

A Chronos policy trained on a feature cache reads F_t of the recording's decoded AV1 frames; deployed, it reads
F_t of the env's render of the same scene, without the codec. Both are divided by the cache's deviation of each
(location, channel), floored at ``FEATURE_STD_FLOOR``. For each floor f this reports, over the steps of the
recording's own episodes replayed in the env,

    codec gap    = mean |F_render,t - F_decoded,t| / max(sigma, f)
    motion       = mean |F_decoded,t+lag - F_decoded,t| / max(sigma, f)

and their ratio: the codec's change in units of what ``lag`` steps of the scene change. A feature that barely
moves over the recording has a tiny sigma; without a floor it magnifies the codec's artefacts to the size of
real motion, which the policy can then learn to read.

    .venv/bin/python -m benchmarks.feature_codec_gap --task put_back_long --demonstrations DATASET_ROOT \\
        --cache CACHE_ROOT --seeds 0 1 --out benchmarks/results/feature_codec_gap_put_back_long.json

DATASET_ROOT is a hub-format recording (``lerobot-chronos-record --cameras top --video --no-environment-state``;
for the maze ``lerobot-chronos-record-hidden-goal-maze`` with the same flags), CACHE_ROOT its feature cache (``lerobot-chronos-cache-features``), the seeds the recording's own.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.constants import OBS_IMAGES
from safetensors import safe_open

from benchmarks.camera_input_gap import decoded_frames
from benchmarks.common import machine_info
from benchmarks.memory_choices import demonstration_actions
from benchmarks.rollouts import TASKS
from lerobot_chronos.feature_cache import (
    FEATURE_STD_FLOOR,
    FEATURES_TENSOR,
    STATISTICS_ROWS,
    FeatureCache,
    feature_statistics,
)
from lerobot_chronos.sim.dataset_writer import SIDECAR
from lerobot_chronos.tokens import FrozenImageEncoder

FLOORS = [0.001, 0.01, 0.05, 0.1, 0.2, 0.5]  # positive: some features never move in a cache (deviation 0)
LAG = 10  # steps of the scene's motion the codec gap is compared with
ENCODE_CHUNK = 32  # renders per call of the frozen encoder


def rendered_frames(env, seed: int, actions: np.ndarray, camera: str) -> np.ndarray:
    """(T, H, W, 3) uint8: the env's render of ``camera`` at each step, executing the demonstration's ``actions``
    (T, A) from ``reset(seed)``."""
    observation, _ = env.reset(seed=seed)
    frames = []
    for action in actions:
        frames.append(observation["pixels"][camera].copy())
        observation, *_ = env.step(action)
    return np.stack(frames)


def encoded(encoder: FrozenImageEncoder, frames: np.ndarray) -> torch.Tensor:
    """F_t (T, M, d_f) of (T, H, W, 3) uint8 frames, rounded to float16 as the cache stores it."""
    chunks = []
    with torch.no_grad():
        for i in range(0, len(frames), ENCODE_CHUNK):
            images = torch.from_numpy(frames[i : i + ENCODE_CHUNK]).permute(0, 3, 1, 2).float() / 255
            chunks.append(encoder(images).half())
    return torch.cat(chunks)


def codec_gaps(render: torch.Tensor, decoded: torch.Tensor, std: torch.Tensor, floors: list[float],
               lag: int) -> list[dict]:
    """For each floor: the mean codec gap and the mean ``lag``-step motion of standardised features, and their
    ratio. render, decoded: (T, M, d_f) F_t of the same steps; std: (M, d_f) the unfloored deviation; floors > 0."""
    codec = (render.double() - decoded.double()).abs()  # (T, M, d_f)
    motion = (decoded[lag:].double() - decoded[:-lag].double()).abs()  # (T - lag, M, d_f)
    rows = []
    for floor in floors:
        scale = std.double().clamp_min(floor)
        gap, change = float((codec / scale).mean()), float((motion / scale).mean())
        rows.append({"floor": floor, "codec_gap": gap, "motion": change, "ratio": gap / change})
    return rows


def unfloored_std(cache: FeatureCache, camera: str) -> torch.Tensor:
    """(M, d_f) the deviation of F_t over every cached frame of ``camera``, before any floor."""
    with safe_open(cache.root / "image_features" / f"{camera}.safetensors", framework="pt") as f:
        rows, total = f.get_slice(FEATURES_TENSOR), cache.manifest.total_frames
        return feature_statistics((rows[i : i + STATISTICS_ROWS] for i in range(0, total, STATISTICS_ROWS)), floor=0)[1]


def render_report(results: dict) -> str:
    lines = [
        f"Codec gap of the standardised frozen features, {results['task']}, seeds {results['seeds']}, "
        f"{results['steps']} steps replayed; motion over {results['lag']} steps (`{results['command']}`, "
        f"{results['machine']}). The cache's deviation: median {results['std_quantiles']['0.5']:.4f}, 10% "
        f"{results['std_quantiles']['0.1']:.4f}, 90% {results['std_quantiles']['0.9']:.4f}; mean |render - decoded| "
        f"pixel {results['pixel_gap']:.4f} (of 1).",
        "",
        "| floor of the deviation | codec gap | motion | gap / motion |",
        "|---|---|---|---|",
    ]
    for row in results["rows"]:
        mark = " (FEATURE_STD_FLOOR)" if row["floor"] == results["feature_std_floor"] else ""
        lines.append(f"| {row['floor']:g}{mark} | {row['codec_gap']:.3f} | {row['motion']:.3f} | {row['ratio']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=sorted(TASKS))
    parser.add_argument("--demonstrations", type=Path, help="the hub-format recording")
    parser.add_argument("--cache", type=Path, help="the recording's feature cache")
    parser.add_argument("--seeds", type=int, nargs=2, default=[0, 1], help="first and last seed (the recording's)")
    parser.add_argument("--floors", type=float, nargs="+", default=FLOORS)
    parser.add_argument("--lag", type=int, default=LAG)
    parser.add_argument("--out", type=Path, help="JSON of the measurement, its report beside it (.md)")
    parser.add_argument("--render", type=Path, help="print the report of a JSON written by --out and exit")
    args = parser.parse_args(argv)
    if args.render is not None:
        print(render_report(json.loads(args.render.read_text())))
        return
    if args.task is None or args.demonstrations is None or args.cache is None:
        parser.error("--task, --demonstrations and --cache are required to measure")
    if min(args.floors) <= 0:
        parser.error(f"--floors must be positive (a feature that never moves has deviation 0); got {args.floors}")
    cache = FeatureCache(args.cache)
    cameras = list(cache.manifest.cameras)
    if len(cameras) != 1:
        parser.error(f"{args.cache} caches {cameras}: the measurement is of one camera")
    camera = cameras[0]
    m = cache.manifest
    encoder = FrozenImageEncoder(m.backbone, m.pretrained_backbone_weights, m.backbone_image_size)
    cache.load_backbone(encoder)
    std = unfloored_std(cache, camera)
    seeds = range(args.seeds[0], args.seeds[1] + 1)
    name = camera.removeprefix(f"{OBS_IMAGES}.")
    env = TASKS[args.task].make_env([name])
    actions = demonstration_actions(args.demonstrations, args.task, seeds, env.spec.max_episode_steps)
    recorded = json.loads((args.demonstrations / SIDECAR).read_text())["seeds"]
    dataset = LeRobotDataset(f"local/{args.task}", root=args.demonstrations)
    renders, decodeds, pixel_gaps = [], [], []
    for seed in seeds:
        episode = recorded.index(seed)
        frames = rendered_frames(env, seed, actions[seed], name)
        renders.append(encoded(encoder, frames))
        decodeds.append(cache.episode_features(torch.tensor([episode]), len(frames))[camera][0])
        pixels = np.stack(decoded_frames(dataset, episode, [name], len(frames))[name])
        pixel_gaps.append(float(np.abs(frames.astype(np.float64) - pixels).mean()) / 255)
    rows = [codec_gaps(r, d, std, args.floors, args.lag) for r, d in zip(renders, decodeds, strict=True)]
    info = machine_info(torch.get_num_threads())
    averaged = [{k: float(np.mean([seed_rows[i][k] for seed_rows in rows])) for k in rows[0][i]} for i in range(len(args.floors))]
    results = {
        "task": args.task, "seeds": list(args.seeds), "steps": int(sum(len(r) for r in renders)), "lag": args.lag,
        "command": "python -m benchmarks.feature_codec_gap " + " ".join(sys.argv[1:] if argv is None else argv),
        "machine": f"{info['cpu_model']}, {info['logical_cores']} cores, {info['torch_threads']} torch thread(s)",
        "feature_std_floor": FEATURE_STD_FLOOR,
        "std_quantiles": {str(q): float(std.flatten().quantile(q)) for q in (0.1, 0.5, 0.9)},
        "pixel_gap": float(np.mean(pixel_gaps)), "rows": averaged, "per_seed": rows,
    }
    report = render_report(results)
    print(report)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1) + "\n")
        args.out.with_suffix(".md").write_text(report + "\n")


if __name__ == "__main__":
    main()
