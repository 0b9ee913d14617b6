"""What an optimizer step of Chronos (``CPU_PRESET``, 2 whole episodes, state only) costs with the action head's
losses at every valid step and at m random valid steps per episode (``ChronosConfig.head_loss_steps``), side by side.

One process, one batch of 2 whole episodes of a recording (preprocessed once), one policy per candidate from the same
initial weights; each round times one optimizer step of every candidate in turn (``forward``, backward, gradient
clipping, AdamW), so the candidates share the machine's load step by step. The first ``--warmup`` rounds are not
counted. Ratios are paired: a candidate's step over the every-step candidate's step in the same round. Data loading
is not timed: it does not depend on m, and lerobot-train overlaps it with the step in a worker process.

    OMP_NUM_THREADS=1 python -m benchmarks.head_loss_cost --repo-id local/insertion_scripted \\
        --root ~/chronos-runs/benchmarks/data_insertion_50 --out benchmarks/results/head_loss_cost.json

on the state-only insertion recording that ``benchmarks.task_success --task insertion --work ~/chronos-runs/benchmarks``
makes (``lerobot-chronos-record --task insertion --num-episodes 50``); writes the JSON and, beside it, the markdown table (head_loss_cost.md).
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

import torch
from lerobot.configs.types import FeatureType
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.utils.feature_utils import dataset_to_policy_features

from benchmarks.common import fmt, machine_info, median
from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.modeling_chronos import ChronosPolicy
from lerobot_chronos.presets import CPU_PRESET
from lerobot_chronos.processor_chronos import make_chronos_pre_post_processors

SUBSETS = [None, 100, 50, 25]  # head_loss_steps: None is every valid step


def label(m: int | None) -> str:
    return "every valid step" if m is None else f"{m} steps per episode"


def make_candidate(meta: LeRobotDatasetMetadata, episode_length: int, m: int | None) -> tuple[ChronosPolicy, torch.optim.Optimizer]:
    features = dataset_to_policy_features(meta.features)
    config = ChronosConfig(
        **{**CPU_PRESET, "max_episode_length": episode_length}, head_loss_steps=m, device="cpu",
        output_features={k: f for k, f in features.items() if f.type is FeatureType.ACTION},
        input_features={k: f for k, f in features.items() if f.type is not FeatureType.ACTION},
    )
    torch.manual_seed(0)  # the same initial weights and draw seed for every candidate
    policy = ChronosPolicy(config).train()
    return policy, config.get_optimizer_preset().build(policy.get_optim_params())


def report(results: dict) -> str:
    machine = results["machine"]
    lines = [
        "# Training step cost with sampled head losses",
        "",
        f"Dataset: {results['dataset']}. Chronos `CPU_PRESET`, batch 2 whole episodes ({results['valid_steps']} valid "
        f"steps), state only; {results['rounds']} rounds after {results['warmup']} of warm-up. Machine: "
        f"{machine['cpu_model']}, {machine['logical_cores']} logical cores, {machine['torch_threads']} torch thread(s), "
        f"torch {machine['torch']}, load average {results['load_average']} at the end. Command: `{results['command']}`.",
        "",
        "| head losses at | s / optimizer step (median) | relative to every step (median of paired ratios) |",
        "|---|---:|---:|",
    ]
    every = results["candidates"]["every"]["step_s"]
    for run in results["candidates"].values():
        ratios = [s / e for s, e in zip(run["step_s"], every, strict=True)]
        lines.append(f"| {run['label']} | {fmt(median(run['step_s']), 3)} | {fmt(median(ratios), 3)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repo-id", required=True)
    parser.add_argument("--root", type=Path, required=True, help="a state-only recording")
    parser.add_argument("--rounds", type=int, default=20, help="timed optimizer steps per candidate")
    parser.add_argument("--warmup", type=int, default=2, help="untimed rounds first")
    parser.add_argument("--out", type=Path, required=True, help="JSON with every number")
    args = parser.parse_args(argv)
    meta = LeRobotDatasetMetadata(args.repo_id, root=args.root)
    episode_length = max(int(n) for n in meta.episodes["length"])
    candidates = {("every" if m is None else f"m{m}"): make_candidate(meta, episode_length, m) for m in SUBSETS}
    first_policy = next(iter(candidates.values()))[0]
    dataset = LeRobotDataset(args.repo_id, root=args.root, delta_timestamps=resolve_delta_timestamps(first_policy.config, meta))
    starts = meta.episodes["dataset_from_index"]
    batch = torch.utils.data.default_collate([dataset[int(starts[e])] for e in (0, 1)])
    preprocessor, _ = make_chronos_pre_post_processors(first_policy.config, dataset_stats=meta.stats)
    batch = preprocessor(batch)
    valid_steps = int((~batch["action_is_pad"].bool()).sum())

    step_s = {name: [] for name in candidates}
    for round_ in range(args.warmup + args.rounds):
        for name, (policy, optimizer) in candidates.items():
            start = time.perf_counter()
            loss, _ = policy.forward(batch)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), policy.config.optimizer_grad_clip_norm)
            optimizer.step()
            optimizer.zero_grad()
            if round_ >= args.warmup:
                step_s[name].append(time.perf_counter() - start)
    results = {
        "dataset": f"{args.repo_id} ({meta.total_episodes} episodes of {episode_length} steps)",
        "valid_steps": valid_steps,
        "rounds": args.rounds,
        "warmup": args.warmup,
        "machine": machine_info(threads=torch.get_num_threads()),
        "load_average": " ".join(f"{x:.1f}" for x in os.getloadavg()),
        "candidates": {name: {"label": label(m), "head_loss_steps": m, "step_s": [round(s, 4) for s in step_s[name]]}
                       for (name, m) in zip(candidates, SUBSETS, strict=True)},
        "command": " ".join(["python -m benchmarks.head_loss_cost", *(argv if argv is not None else sys.argv[1:])]),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    args.out.with_suffix(".md").write_text(report(results))
    print(report(results))


if __name__ == "__main__":
    main()
