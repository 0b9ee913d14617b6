"""What a training step costs on a hub-format camera dataset (AV1 top camera, no object poses), side by side.

Runs ``lerobot-train`` for a few optimizer steps per candidate, round-robin over ``--repeats`` rounds, and reads
each step's time from LeRobot's own log line (``updt_s`` + ``data_s``) and the peak resident memory of the whole
process tree (the trainer and its data-loading workers, sampled every 0.2 s):

- Chronos on the frozen-feature cache (``lerobot-chronos-cache-features``), batch 2 episodes;
- Chronos on the raw video (decoding every frame of both window halves, backbone at every step), batch 1 episode;
- ACT, LeRobot's defaults (its ResNet18 trains), batch 8 frames;
- Chronos state only (the same dataset without the camera), batch 2 episodes;

and, once, the cost of building the cache. Chronos is ``CPU_PRESET``; every backbone is randomly initialised
(nothing downloaded). Step times exclude each run's first step (warm-up).

    python -m benchmarks.training_cost --repo-id local/aloha_sim_transfer_cube_scripted_top \\
        --root outputs/benchmarks/data/transfer_cube_top_video \\
        --out benchmarks/results/training_cost.json > benchmarks/results/training_cost.md
"""

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import psutil
import torch

from benchmarks.common import WORK_DIR, fmt, log, machine_info, median
from lerobot_chronos.feature_cache import CACHE_DIR
from lerobot_chronos.presets import CPU_PRESET

BIN = Path(sys.executable).parent
STEP_LINE = re.compile(r"step:(\d+) .*?updt_s:([0-9.]+) data_s:([0-9.]+)")
CHRONOS_FLAGS = [f"--policy.{k}={v}" for k, v in CPU_PRESET.items()] + ["--policy.pretrained_backbone_weights=null"]


def run_tree(cmd: list[str], log_path: Path, env: dict[str, str] | None = None) -> tuple[float, float]:
    """Run ``cmd`` with its output in ``log_path`` (in ``env``, else this process's environment, offline);
    (wall seconds, peak RSS in GB of the process and its children)."""
    peak = 0
    start = time.monotonic()
    with log_path.open("w") as out:
        env = {**(os.environ if env is None else env), "HF_HUB_OFFLINE": "1"}
        process = psutil.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
        while process.poll() is None:
            try:
                tree = [process, *process.children(recursive=True)]
                peak = max(peak, sum(p.memory_info().rss for p in tree if p.is_running()))
            except psutil.Error:
                pass
            time.sleep(0.2)
    if process.returncode != 0:
        sys.exit(f"{cmd[0]} failed (exit {process.returncode}); see {log_path}\n{log_path.read_text()[-3000:]}")
    return time.monotonic() - start, peak / 1e9


def candidates(repo_id: str, cache_root: Path, video_root: Path, state_root: Path) -> dict[str, dict]:
    return {
        "chronos_cache": {"label": "Chronos, feature cache", "batch": "2 episodes", "root": cache_root,
                          "flags": ["--policy.type=chronos", *CHRONOS_FLAGS, "--batch_size=2"]},
        "chronos_video": {"label": "Chronos, raw video", "batch": "1 episode", "root": video_root,
                          "flags": ["--policy.type=chronos", *CHRONOS_FLAGS, "--batch_size=1",
                                    "--policy.standardize_image_features=false"]},  # as measured: no one-time estimate
        "act": {"label": "ACT, LeRobot defaults", "batch": "8 frames", "root": video_root,
                "flags": ["--policy.type=act", "--policy.pretrained_backbone_weights=null", "--batch_size=8"]},
        "chronos_state": {"label": "Chronos, state only", "batch": "2 episodes", "root": state_root,
                          "flags": ["--policy.type=chronos", *CHRONOS_FLAGS, "--batch_size=2"]},
    }


def train_once(name: str, spec: dict, repo_id: str, steps: int, work: Path, round_: int) -> dict:
    out = work / f"train_{name}_{round_}"
    shutil.rmtree(out, ignore_errors=True)
    cmd = [str(BIN / "lerobot-train"), f"--dataset.repo_id={repo_id}", f"--dataset.root={spec['root']}",
           *spec["flags"], "--policy.push_to_hub=false", "--policy.device=cpu", f"--steps={steps}", "--log_freq=1",
           "--save_checkpoint=false", "--num_workers=1", "--wandb.enable=false", f"--output_dir={out}"]
    log_path = work / f"train_{name}_{round_}.log"
    wall, peak_gb = run_tree(cmd, log_path)
    step_s = [float(u) + float(d) for s, u, d in STEP_LINE.findall(log_path.read_text()) if int(s) > 1]
    log(f"{name} round {round_}: {median(step_s):.2f} s/step, peak {peak_gb:.2f} GB, {wall:.0f} s")
    return {"step_s": step_s, "peak_rss_gb": round(peak_gb, 3), "wall_s": round(wall, 1)}


def report(results: dict) -> str:
    lines = [
        "# Training cost on a hub-format camera dataset",
        "",
        f"Dataset: {results['dataset']}. Machine: {results['machine']['cpu_model']}, {results['machine']['logical_cores']} "
        f"logical cores, torch {results['machine']['torch']}, load average {results['load_average']}.",
        "",
        "| candidate | batch | s / optimizer step (median) | ratio to state only (paired) | peak RSS (GB) |",
        "|---|---|---:|---:|---:|",
    ]
    state = results["runs"]["chronos_state"]
    for name, run in results["runs"].items():
        ratios = [median(a["step_s"]) / median(b["step_s"]) for a, b in zip(run["rounds"], state["rounds"], strict=True)]
        lines.append(
            f"| {run['label']} | {run['batch']} | {fmt(median([median(r['step_s']) for r in run['rounds']]), 2)} | "
            f"{fmt(median(ratios), 2)}x | {fmt(max(r['peak_rss_gb'] for r in run['rounds']), 2)} |"
        )
    cache = results["cache"]
    lines += [
        "",
        f"Building the cache once: {cache['wall_s']:.0f} s for {cache['frames']} frames "
        f"({1000 * cache['wall_s'] / cache['frames']:.1f} ms a frame, decoding included), peak RSS {cache['peak_rss_gb']:.2f} GB; "
        f"the cache holds {cache['gb_on_disk']:.2f} GB.",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repo-id", required=True)
    parser.add_argument("--root", type=Path, required=True, help="a hub-format camera dataset (lerobot-chronos-record --video)")
    parser.add_argument("--steps", type=int, default=5, help="optimizer steps per run (the first is not counted)")
    parser.add_argument("--repeats", type=int, default=2, help="round-robin rounds over the candidates")
    parser.add_argument("--work", type=Path, default=WORK_DIR / "training_cost")
    parser.add_argument("--out", type=Path, required=True, help="JSON with every number")
    args = parser.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)

    cache_root, state_root = args.work / "cache", args.work / "state_only"
    wall, peak_gb = run_tree(
        [str(BIN / "lerobot-chronos-cache-features"), "--repo-id", args.repo_id, "--root", str(args.root),
         "--pretrained-backbone-weights", "null", "--output-root", str(cache_root), "--overwrite"],
        args.work / "cache.log",
    )
    manifest = json.loads((cache_root / CACHE_DIR / "manifest.json").read_text())
    cache_bytes = sum(p.stat().st_size for p in (cache_root / CACHE_DIR).iterdir())
    shutil.rmtree(state_root, ignore_errors=True)
    shutil.copytree(cache_root, state_root, ignore=shutil.ignore_patterns(CACHE_DIR))  # the dataset without its camera

    specs = candidates(args.repo_id, cache_root, args.root, state_root)
    runs = {name: {"label": s["label"], "batch": s["batch"], "rounds": []} for name, s in specs.items()}
    for round_ in range(args.repeats):
        for name, spec in specs.items():
            runs[name]["rounds"].append(train_once(name, spec, args.repo_id, args.steps, args.work, round_))
    results = {
        "dataset": f"{args.repo_id} ({manifest['total_frames']} frames, {len(manifest['episode_lengths'])} episodes, "
                   f"cameras {list(manifest['cameras'])})",
        "machine": machine_info(threads=torch.get_num_threads()),
        "load_average": " ".join(f"{x:.1f}" for x in os.getloadavg()),
        "cache": {"wall_s": round(wall, 1), "peak_rss_gb": round(peak_gb, 3), "frames": manifest["total_frames"],
                  "gb_on_disk": round(cache_bytes / 1e9, 3)},
        "runs": runs,
        "command": " ".join(["python -m benchmarks.training_cost", *(argv if argv is not None else sys.argv[1:])]),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(report(results))


if __name__ == "__main__":
    main()
