"""The main job, end to end on a small default: record scripted demonstrations, train Chronos with
lerobot-train, evaluate it with lerobot-eval, report. Every stage runs the real command.

    .venv/bin/python scripts/demo.py                      # state-only transfer-cube (the default)
    .venv/bin/python scripts/demo.py --cameras top        # from pixels: camera + joints, no object poses
    .venv/bin/python scripts/demo.py --task insertion --episodes 50 --steps 20000 --cameras top

With ``--cameras``, the demonstrations are recorded as LeRobot's hub ALOHA datasets are (AV1 video, no object
poses; 240x320 here), the frozen backbone's features are cached once (``lerobot-chronos-cache-features``), Chronos
trains on the cache and is evaluated on the env's rendered images. From pixels the defaults are CAMERA_DEFAULTS:
more demonstrations and steps than state only, each step made cheaper by taking the action head's losses at
HEAD_LOSS_STEPS_FROM_PIXELS random valid steps per episode (``--policy.head_loss_steps``).

Each stage's output (LeRobot's own log and progress lines) is shown as it runs and kept in its log.
Outputs go to --output (default outputs/demo): data/, cache/ (with cameras), train/, eval/, the stage logs and
report.json.
"""

import argparse
import json
import shutil
import sys
from pathlib import Path

from lerobot_chronos.pipeline import (
    cache_command,
    eval_command,
    record_command,
    run_stage,
    success_rate,
    train_command,
)
from lerobot_chronos.presets import CPU_PRESET

STATE_DEFAULTS = {"episodes": 20, "steps": 500, "eval_episodes": 10}
CAMERA_DEFAULTS = {"episodes": 30, "steps": 2000, "eval_episodes": 20}
HEAD_LOSS_STEPS_FROM_PIXELS = 50  # of the 400 steps of an episode: an optimizer step costs about 0.3x


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="transfer_cube", choices=["transfer_cube", "insertion"])
    parser.add_argument("--episodes", type=int,
                        help="demonstrations to record (seeds 0, 1, ...; default 20, with --cameras 30)")
    parser.add_argument("--cameras", nargs="*", default=[], help="e.g. top (default: state only)")
    parser.add_argument("--steps", type=int, help="lerobot-train steps (default 500, with --cameras 2000)")
    parser.add_argument("--backbone-image-size", type=int, nargs=2, metavar=("H", "W"),
                        help="with --cameras: the frozen backbone's input size, of the cache and the policy "
                             "(default: ChronosConfig.backbone_image_size)")
    parser.add_argument("--batch-size", type=int, default=2, help="whole episodes per training step")
    parser.add_argument("--eval-episodes", type=int, help="default 10, with --cameras 20")
    parser.add_argument("--eval-batch-size", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1000, help="first evaluation seed")
    parser.add_argument("--output", type=Path, default=Path("outputs/demo"))
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --output")
    args = parser.parse_args()
    if args.backbone_image_size is not None and (not args.cameras or min(args.backbone_image_size) < 1):
        parser.error("--backbone-image-size is a positive (h, w), with --cameras")
    for name, default in (CAMERA_DEFAULTS if args.cameras else STATE_DEFAULTS).items():
        if getattr(args, name) is None:
            setattr(args, name, default)

    if args.output.exists():
        if not args.overwrite:
            sys.exit(f"{args.output} exists; pass --overwrite to replace it or --output to choose another folder.")
        shutil.rmtree(args.output)
    args.output.mkdir(parents=True)
    data, train, evaluation = args.output / "data", args.output / "train", args.output / "eval"
    repo_id = f"local/aloha_sim_{args.task}_scripted"
    flags = dict(CPU_PRESET)
    if args.cameras:
        flags["pretrained_backbone_weights"] = "null"  # offline: no ImageNet download
        flags["head_loss_steps"] = HEAD_LOSS_STEPS_FROM_PIXELS
        if args.backbone_image_size is not None:
            flags["backbone_image_size"] = "[{},{}]".format(*args.backbone_image_size)

    record = record_command(args.task, data, repo_id, args.episodes, args.cameras, hub_format=bool(args.cameras))
    seconds = {"record": run_stage("record", record, args.output / "record.log")}
    if args.cameras:  # train on the frozen-feature cache, a derived copy of the recording
        cache = args.output / "cache"
        seconds["cache"] = run_stage("cache", cache_command(repo_id, data, cache, args.backbone_image_size), args.output / "cache.log")
        data, repo_id = cache, f"{repo_id}_image_features"
    seconds["train"] = run_stage(
        "train", train_command("chronos", flags, repo_id, data, train, args.steps, args.batch_size),
        args.output / "train.log",
    )
    checkpoint = train / "checkpoints" / "last" / "pretrained_model"
    seconds["eval"] = run_stage(
        "eval",
        eval_command(checkpoint, args.task, args.cameras, evaluation, args.eval_episodes, args.eval_batch_size, args.seed),
        args.output / "eval.log",
    )

    rate = success_rate(evaluation)
    videos = sorted(str(p) for p in (evaluation / "videos").rglob("*.mp4"))
    last_seed = args.seed + args.eval_episodes - 1
    report = {
        "task": args.task,
        "cameras": args.cameras,
        "demonstrations": args.episodes,
        "train_steps": args.steps,
        "batch_size_episodes": args.batch_size,
        "policy_flags": flags,
        "eval_episodes": args.eval_episodes,
        "eval_seeds": [args.seed, last_seed],
        "success_rate_percent": rate,
        "checkpoint": str(checkpoint),
        "videos": videos,
        "seconds": {k: round(v, 1) for k, v in seconds.items()},
    }
    (args.output / "report.json").write_text(json.dumps(report, indent=2))
    print(f"\n=== Chronos on ALOHA {args.task} ({'cameras ' + ','.join(args.cameras) if args.cameras else 'state only'})")
    print(f"success rate: {rate:.1f}% over {args.eval_episodes} episodes (seeds {args.seed}..{last_seed})")
    print(f"checkpoint:   {checkpoint}")
    print(f"video:        {videos[0] if videos else 'none'}")
    print("time:         " + ", ".join(f"{k} {v:.0f} s" for k, v in seconds.items()))
    print(f"report:       {args.output / 'report.json'}")


if __name__ == "__main__":
    main()
