"""Chronos beside LeRobot's ACT and Diffusion Policy on the same scripted ALOHA demonstrations (the paper's
precision tasks transfer-cube and insertion, and the memory tasks put-back and swap), state only
(observation.state + observation.environment_state), trained with lerobot-train and evaluated with
lerobot-eval. One (task, policy) pair per call so that long runs can be split; each writes
benchmarks/results/aloha_<task>_<policy>_<steps>steps.json, and --table prints the markdown table of all results.

    .venv/bin/python benchmarks/aloha_success.py --task transfer_cube --policy chronos
    .venv/bin/python benchmarks/aloha_success.py --table

Budgets (stated in every result file): the same number of optimizer steps for every policy. Batch sizes
differ by what a sample is: a Chronos sample is one whole episode (400 supervised steps), so Chronos
trains on 2 episodes per step; ACT and Diffusion train on 8 frames per step, LeRobot's default unit.
Settings changed from LeRobot's defaults, and why:
- every policy normalises observation.environment_state with MEAN_STD (ACT's default mapping has no ENV
  entry and would feed raw poses);
- ACT: lr 1e-4 instead of 1e-5 (1e-5 does not move in a CPU-sized number of steps);
- Diffusion: DDIM with 10 inference steps and down_dims [128, 256, 512] instead of DDPM with 100 steps
  and [512, 1024, 2048]: at the defaults one chunk takes over a minute on this CPU (benchmarks/README.md),
  and 50 evaluation episodes would take days.
"""

import argparse
import json
import platform
from pathlib import Path

import torch

from lerobot_chronos.pipeline import (
    CHRONOS_CPU_FLAGS,
    eval_command,
    record_command,
    run_stage,
    success_rate,
    train_command,
)
from lerobot_chronos.sim.aloha_tasks import get_task

RESULTS = Path(__file__).parent / "results"
ENV_NORMALIZATION = '{"VISUAL": "MEAN_STD", "STATE": "MEAN_STD", "ENV": "MEAN_STD", "ACTION": "MEAN_STD"}'
POLICIES = {
    "chronos": ({**CHRONOS_CPU_FLAGS}, 2),
    "act": ({"normalization_mapping": ENV_NORMALIZATION, "optimizer_lr": 1e-4}, 8),
    "diffusion": (
        {
            "normalization_mapping": ENV_NORMALIZATION,
            "noise_scheduler_type": "DDIM",
            "num_inference_steps": 10,
            "down_dims": "[128,256,512]",
        },
        8,
    ),
}


def machine() -> str:
    cpu = next((l.split(":", 1)[1].strip() for l in Path("/proc/cpuinfo").read_text().splitlines() if l.startswith("model name")), platform.processor())
    return f"{cpu}, {torch.get_num_threads()} torch threads, {platform.system()}, torch {torch.__version__}"


def run(task: str, policy: str, episodes: int, steps: int, eval_episodes: int, eval_seed: int, work: Path) -> dict:
    data = work / f"data_{task}_{episodes}"
    repo_id = f"local/aloha_sim_{task}_scripted"
    work.mkdir(parents=True, exist_ok=True)
    record_seconds = None
    if not (data / "meta" / "info.json").exists():
        record_seconds = run_stage("record", record_command(task, data, repo_id, episodes, []), work / f"record_{task}.log")
    flags, batch_size = POLICIES[policy]
    if policy == "chronos":  # the episode window matches the task's episode length
        flags = {**flags, "max_episode_length": get_task(task).episode_length}
    train_dir, eval_dir = work / f"train_{task}_{policy}", work / f"eval_{task}_{policy}"
    for d in (train_dir, eval_dir):
        if d.exists():
            raise SystemExit(f"{d} exists from an earlier run; remove it to run this pair again.")
    train_seconds = run_stage("train", train_command(policy, flags, repo_id, data, train_dir, steps, batch_size),
                              work / f"train_{task}_{policy}.log")
    checkpoint = train_dir / "checkpoints" / "last" / "pretrained_model"
    eval_seconds = run_stage("eval", eval_command(checkpoint, task, [], eval_dir, eval_episodes, 10, eval_seed),
                             work / f"eval_{task}_{policy}.log")
    return {
        "task": task,
        "policy": policy,
        "observations": "observation.state + observation.environment_state",
        "demonstrations": episodes,
        "demonstration_seeds": f"the first {episodes} successful seeds from 0",
        "train_steps": steps,
        "batch_size": f"{batch_size} {'episodes' if policy == 'chronos' else 'frames'}",
        "policy_flags": flags,
        "eval_episodes": eval_episodes,
        "eval_seeds": [eval_seed, eval_seed + eval_episodes - 1],
        "success_percent": success_rate(eval_dir),
        "seconds": {"record": record_seconds, "train": round(train_seconds), "eval": round(eval_seconds)},
        "machine": machine(),
    }


def table() -> str:
    rows = [json.loads(p.read_text()) for p in sorted(RESULTS.glob("aloha_*.json"))]
    lines = ["| task | policy | success | demos | steps | batch | train s | eval episodes (seeds) |", "|---|---|---:|---:|---:|---|---:|---|"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['policy']} | {r['success_percent']:.0f}% | {r['demonstrations']} | {r['train_steps']} | "
                     f"{r['batch_size']} | {r['seconds']['train']} | {r['eval_episodes']} ({r['eval_seeds'][0]}-{r['eval_seeds'][1]}) |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=["transfer_cube", "insertion", "put_back", "swap"])
    parser.add_argument("--policy", choices=sorted(POLICIES))
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument("--eval-seed", type=int, default=1000)
    parser.add_argument("--work", type=Path, default=Path("outputs/bench_aloha"))
    parser.add_argument("--table", action="store_true", help="print the table of committed results and exit")
    args = parser.parse_args()
    if args.table:
        print(table())
        return
    if not (args.task and args.policy):
        parser.error("--task and --policy are required (or --table)")
    result = run(args.task, args.policy, args.episodes, args.steps, args.eval_episodes, args.eval_seed, args.work)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"aloha_{args.task}_{args.policy}_{args.steps}steps.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
