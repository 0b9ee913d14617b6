"""What glibc's malloc settings cost a training step: ``lerobot-train`` from a checkpoint's train_config.json, the
glibc defaults against glibc keeping freed blocks, side by side.

glibc serves an allocation above its mmap threshold (which grows to at most 32 MB) with fresh pages from the kernel
and gives them back on free. A training step of whole camera episodes makes tensors of hundreds of MB anew at every
step (the standardised features of two 570-step put_back_long episodes are 0.19 GB), so every one of them
page-faults anew. ``MALLOC_MMAP_MAX_=0`` (never mmap) with a ``MALLOC_TRIM_THRESHOLD_`` above any heap (never give
the heap's top back) makes glibc reuse the freed blocks instead; the arithmetic is the same, so the logged losses
must agree step by step (checked).

Per config and round, each candidate runs ``lerobot-train --config_path=<train_config.json>`` for ``--steps``
optimizer steps (no checkpoint, no hub); a step's time is LeRobot's ``updt_s`` (the first two steps are not
counted), the peak RSS is the whole process tree's (sampled every 0.2 s). Ratios are paired within each round.

    python -m benchmarks.allocator_cost --config-path <train_dir>/checkpoints/last/pretrained_model/train_config.json \\
        --out benchmarks/results/allocator_cost.json > benchmarks/results/allocator_cost.md
"""

import argparse
import json
import os
import re
import shutil
import sys
from pathlib import Path

import torch

from benchmarks.common import WORK_DIR, fmt, log, machine_info, median
from benchmarks.training_cost import BIN, run_tree
from lerobot_chronos.pipeline import GLIBC_KEEP_FREED_BLOCKS as KEEP_FREED

CANDIDATES = {"glibc defaults": {}, "glibc keeping freed blocks": KEEP_FREED}
LOSS_STEP_LINE = re.compile(r"step:(\d+) .*?loss:([0-9.e+-]+) .*?updt_s:([0-9.]+)")


def train_once(config_path: Path, env_extra: dict[str, str], steps: int, work: Path, tag: str) -> dict:
    out = work / f"train_{tag}"
    shutil.rmtree(out, ignore_errors=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")} | env_extra
    cmd = [str(BIN / "lerobot-train"), f"--config_path={config_path}", f"--output_dir={out}", f"--steps={steps}",
           "--log_freq=1", "--save_checkpoint=false", "--policy.push_to_hub=false", "--wandb.enable=false"]
    log_path = work / f"train_{tag}.log"
    wall, peak_gb = run_tree(cmd, log_path, env)
    rows = [(int(s), loss, float(u)) for s, loss, u in LOSS_STEP_LINE.findall(log_path.read_text())]
    if len(rows) != steps:
        sys.exit(f"{log_path} logs {len(rows)} of {steps} steps")
    step_s = [u for s, _, u in rows if s > 2]
    log(f"{tag}: {median(step_s):.2f} s/step, peak {peak_gb:.2f} GB, {wall:.0f} s")
    return {"step_s": step_s, "losses": [loss for _, loss, _ in rows], "peak_rss_gb": round(peak_gb, 3),
            "wall_s": round(wall, 1)}


def report(results: dict) -> str:
    machine = results["machine"]
    lines = [
        "# glibc's malloc settings and the cost of a training step",
        "",
        f"Machine: {machine['cpu_model']}, {machine['logical_cores']} logical cores, torch {machine['torch']}, "
        f"{machine['torch_threads']} torch thread(s), load average {results['load_average']} at the end. Keeping freed blocks: {' '.join(f'{k}={v}' for k, v in KEEP_FREED.items())}.",
        "",
        "| config | candidate | s / optimizer step (median) | ratio to defaults (paired) | peak RSS (GB) | losses |",
        "|---|---|---:|---:|---:|---|",
    ]
    for config in results["configs"]:
        base = config["runs"]["glibc defaults"]
        for name, rounds in config["runs"].items():
            ratios = [median(a["step_s"]) / median(b["step_s"]) for a, b in zip(rounds, base, strict=True)]
            same = all(a["losses"] == b["losses"] for a, b in zip(rounds, base, strict=True))
            lines.append(
                f"| {config['name']} | {name} | {fmt(median([median(r['step_s']) for r in rounds]), 2)} | "
                f"{fmt(median(ratios), 2)}x | {fmt(max(r['peak_rss_gb'] for r in rounds), 2)} | "
                f"{'equal to the defaults' if same else 'DIFFER'} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config-path", type=Path, nargs="+", required=True,
                        help="train_config.json of lerobot-train checkpoints (their dataset must be where they say)")
    parser.add_argument("--steps", type=int, default=14, help="optimizer steps per run (the first two not counted)")
    parser.add_argument("--repeats", type=int, default=2, help="rounds over the candidates per config")
    parser.add_argument("--work", type=Path, default=WORK_DIR / "allocator_cost")
    parser.add_argument("--out", type=Path, required=True, help="JSON with every number")
    args = parser.parse_args(argv)
    if args.steps < 3:
        parser.error("--steps must be at least 3 (the first two steps are not counted)")
    args.work.mkdir(parents=True, exist_ok=True)

    configs = []
    for i, config_path in enumerate(args.config_path):
        config = json.loads(config_path.read_text())
        runs = {name: [] for name in CANDIDATES}
        for round_ in range(args.repeats):
            for j, (name, env_extra) in enumerate(CANDIDATES.items()):
                runs[name].append(train_once(config_path, env_extra, args.steps, args.work, f"{i}_{round_}_{j}"))
        configs.append({"name": f"{config['dataset']['repo_id']}, {config['policy']['type']}, "
                                f"batch {config['batch_size']}", "config_path": str(config_path), "runs": runs})
    results = {
        "machine": machine_info(threads=torch.get_num_threads()),
        "load_average": " ".join(f"{x:.1f}" for x in os.getloadavg()),
        "configs": configs,
        "command": " ".join(["python -m benchmarks.allocator_cost", *(argv if argv is not None else sys.argv[1:])]),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(report(results))


if __name__ == "__main__":
    main()
