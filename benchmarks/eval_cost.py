"""What an evaluation episode from the camera costs: LeRobot's stock gym-aloha env (top camera 480x640, stock
rendering) against this package's ``chronos_aloha`` env at the recorder's 240x320 fast rendering, each as one
``lerobot-eval`` process, and ``chronos_aloha`` on ``--workers`` processes through ``lerobot-chronos-eval-parallel``.

The policy is Chronos ``CPU_PRESET`` with the top camera (random frozen ResNet18, as offline), trained for a few steps
on the feature cache of a small hub-format recording: an episode's cost does not depend on how well it acts, since
every episode runs its full length unless it succeeds early (each row says how many succeeded). Seconds are whole
process wall times (start-up included) divided by the episodes.

    OMP_NUM_THREADS=1 python -m benchmarks.eval_cost --out benchmarks/results/<name>.json

writes the JSON and, beside it, the markdown table (<name>.md).
"""

import argparse
import json
import os
import sys
from pathlib import Path

import torch

from benchmarks.common import WORK_DIR, machine_info
from lerobot_chronos.pipeline import BIN, cache_command, eval_command, record_command, run_stage, train_command
from lerobot_chronos.presets import CPU_PRESET

TASK, REPO_ID = "transfer_cube", "local/transfer_cube_top_eval_cost"


def episodes_succeeded(out: Path) -> int:
    metrics = json.loads((out / "eval_info.json").read_text())["per_task"][0]["metrics"]
    return sum(metrics["successes"])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=4, help="evaluation episodes per candidate (seeds from 1000)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--work", type=Path, default=WORK_DIR / "eval_cost")
    parser.add_argument("--out", type=Path, required=True, help="JSON with every number")
    args = parser.parse_args(argv)
    work, n = args.work, args.episodes
    work.mkdir(parents=True, exist_ok=True)
    data, cache, train = work / "data", work / "cache", work / "train"
    if not (data / "meta" / "info.json").exists():
        run_stage("record", record_command(TASK, data, REPO_ID, 2, ["top"], hub_format=True), work / "record.log")
    if not (cache / "meta" / "info.json").exists():
        run_stage("cache", cache_command(REPO_ID, data, cache), work / "cache.log")
    checkpoint = train / "checkpoints" / "last" / "pretrained_model"
    if not checkpoint.exists():
        flags = {**CPU_PRESET, "pretrained_backbone_weights": "null"}
        run_stage("train", train_command("chronos", flags, f"{REPO_ID}_image_features", cache, train, 2, 2),
                  work / "train.log")

    candidates = {
        "stock gym-aloha, 480x640 stock rendering, 1 process": eval_command(
            checkpoint, TASK, ["top"], work / "eval_stock", n, n, 1000, stock_env=True),
        "chronos_aloha, 240x320 fast rendering, 1 process": eval_command(
            checkpoint, TASK, ["top"], work / "eval_chronos_aloha", n, n, 1000),
    }
    parallel = eval_command(checkpoint, TASK, ["top"], work / "eval_parallel", n, n, 1000)
    block = max(1, n // args.workers)
    candidates[f"chronos_aloha, 240x320 fast rendering, {args.workers} processes (blocks of {block})"] = [
        str(BIN / "lerobot-chronos-eval-parallel"), f"--workers={args.workers}", f"--block={block}", "--", *parallel[1:]]
    rows = []
    for label, command in candidates.items():
        out = Path(next(f for f in command if f.startswith("--output_dir=")).split("=", 1)[1])
        seconds = run_stage("eval", command, work / f"{out.name}.log")
        rows.append({"candidate": label, "episodes": n, "succeeded": episodes_succeeded(out),
                     "wall_s": round(seconds, 1), "s_per_episode": round(seconds / n, 1), "command": command})
    results = {"machine": machine_info(threads=torch.get_num_threads()),
               "load_average": " ".join(f"{x:.1f}" for x in os.getloadavg()), "rows": rows,
               "command": " ".join(["python -m benchmarks.eval_cost", *(argv if argv is not None else sys.argv[1:])])}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    machine = results["machine"]
    lines = ["# Evaluation cost from the camera", "",
             f"Transfer-cube, 400-step episodes, seeds 1000-{999 + n}. Machine: {machine['cpu_model']}, "
             f"{machine['logical_cores']} logical cores, {machine['torch_threads']} torch thread(s) per process, load "
             f"average {results['load_average']} at the end. Command: `{results['command']}`.", "",
             "| evaluation | episodes (succeeded) | wall s | s / episode |", "|---|---:|---:|---:|"]
    lines += [f"| {r['candidate']} | {r['episodes']} ({r['succeeded']}) | {r['wall_s']:.0f} | {r['s_per_episode']:.0f} |"
              for r in rows]
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
