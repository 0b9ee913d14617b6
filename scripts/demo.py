"""The main job, end to end on a small default: record scripted demonstrations, train Chronos with
lerobot-train, evaluate it with lerobot-eval, report. Every stage runs LeRobot's (or our) real command.

    .venv/bin/python scripts/demo.py                      # state-only transfer-cube (the default)
    .venv/bin/python scripts/demo.py --task insertion --episodes 50 --steps 20000 --cameras top

Outputs go to --output (default outputs/demo): data/, train/, eval/ and report.json.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent

# A CPU-sized Chronos (the config's defaults are the paper's 0.3B GPU model).
CPU_POLICY = {
    "token_dim": 128,
    "proprio_dim": 64,
    "ssm_layers": 2,
    "ssm_state_dim": 32,
    "ssm_head_dim": 32,
    "condition_dim": 128,
    "generator_dim": 256,
    "generator_blocks": 2,
    "bridge_hidden_dim": 256,
    "optimizer_lr": 1e-3,
    "scheduler_warmup_steps": 50,
}


def run(stage: str, cmd: list[str], log: Path) -> float:
    """Run one stage, teeing its output to a log file; fail with the log's tail if it fails."""
    print(f"\n=== {stage}: {' '.join(cmd)}", flush=True)
    start = time.monotonic()
    with log.open("w") as f:
        result = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    elapsed = time.monotonic() - start
    if result.returncode != 0:
        tail = log.read_text()[-3000:]
        sys.exit(f"{stage} failed (exit {result.returncode}) after {elapsed:.0f} s; see {log}\n{tail}")
    print(f"    done in {elapsed:.0f} s (log: {log})", flush=True)
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="transfer_cube", choices=["transfer_cube", "insertion"])
    parser.add_argument("--episodes", type=int, default=20, help="demonstrations to record")
    parser.add_argument("--cameras", nargs="*", default=[], help="e.g. top (default: state only)")
    parser.add_argument("--steps", type=int, default=1000, help="lerobot-train steps")
    parser.add_argument("--batch-size", type=int, default=2, help="whole episodes per training step")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--eval-batch-size", type=int, default=5)
    parser.add_argument("--seed", type=int, default=1000, help="first evaluation seed (demonstrations use 0, 1, ...)")
    parser.add_argument("--output", type=Path, default=Path("outputs/demo"))
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --output")
    args = parser.parse_args()

    if args.output.exists():
        if not args.overwrite:
            sys.exit(f"{args.output} exists; pass --overwrite to replace it or --output to choose another folder.")
        shutil.rmtree(args.output)
    args.output.mkdir(parents=True)
    data, train, evaluation = args.output / "data", args.output / "train", args.output / "eval"
    repo_id = f"local/aloha_sim_{args.task}_scripted"
    timings = {}

    record = [str(BIN / "lerobot-chronos-record"), "--task", args.task, "--root", str(data), "--repo-id", repo_id,
              "--num-episodes", str(args.episodes), "--no-progress"]
    if args.cameras:
        record += ["--cameras", *args.cameras, "--image-size", "240", "320"]
    timings["record"] = run("record", record, args.output / "record.log")

    policy_flags = [f"--policy.{k}={v}" for k, v in CPU_POLICY.items()]
    if args.cameras:
        policy_flags.append("--policy.pretrained_backbone_weights=null")  # offline: no ImageNet download
    train_cmd = [str(BIN / "lerobot-train"), "--policy.type=chronos", f"--dataset.repo_id={repo_id}",
                 f"--dataset.root={data}", "--policy.push_to_hub=false", "--policy.device=cpu",
                 "--policy.max_episode_length=400", *policy_flags, f"--batch_size={args.batch_size}",
                 f"--steps={args.steps}", f"--save_freq={args.steps}", "--log_freq=50", "--num_workers=1",
                 f"--output_dir={train}", "--wandb.enable=false", "--seed=0"]
    timings["train"] = run("train", train_cmd, args.output / "train.log")
    checkpoint = train / "checkpoints" / "last" / "pretrained_model"

    eval_cmd = [str(BIN / "lerobot-eval"), f"--policy.path={checkpoint}", "--env.type=chronos_aloha",
                f"--env.task={args.task}", f"--env.cameras=[{','.join(args.cameras)}]",
                "--env.visualization_height=240", "--env.visualization_width=320",
                f"--eval.n_episodes={args.eval_episodes}", f"--eval.batch_size={args.eval_batch_size}",
                f"--seed={args.seed}", f"--output_dir={evaluation}", "--policy.device=cpu"]
    if args.cameras:
        eval_cmd += ["--env.observation_height=240", "--env.observation_width=320"]
    timings["eval"] = run("eval", eval_cmd, args.output / "eval.log")

    info = json.loads((evaluation / "eval_info.json").read_text())
    overall = info["overall"]
    videos = sorted(str(p) for p in (evaluation / "videos").rglob("*.mp4"))
    report = {
        "task": args.task,
        "demonstrations": args.episodes,
        "train_steps": args.steps,
        "batch_size_episodes": args.batch_size,
        "eval_episodes": args.eval_episodes,
        "eval_seeds": [args.seed, args.seed + args.eval_episodes - 1],
        "success_rate_percent": overall["pc_success"],
        "checkpoint": str(checkpoint),
        "videos": videos,
        "seconds": {k: round(v, 1) for k, v in timings.items()},
    }
    (args.output / "report.json").write_text(json.dumps(report, indent=2))
    print("\n=== Chronos on ALOHA", args.task, "(state only)" if not args.cameras else f"(cameras: {args.cameras})")
    print(f"success rate: {overall['pc_success']:.1f}% over {args.eval_episodes} episodes (seeds {args.seed}..{args.seed + args.eval_episodes - 1})")
    print(f"checkpoint:   {checkpoint}")
    print(f"video:        {videos[0] if videos else 'none'}")
    print("time:         " + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items()))
    print(f"report:       {args.output / 'report.json'}")


if __name__ == "__main__":
    main()
