"""``lerobot-eval``'s episodes split over several processes and merged into one ``eval_info.json``.

On a CPU one ``lerobot-eval`` uses one core: MuJoCo steps its envs one after another, and LeRobot 0.6.1's async
vectorised envs cannot run gym-aloha (their forkserver workers re-make the env by its gym id without importing
``gym_aloha``). This command splits the N episodes of seeds S, ..., S+N-1 into blocks of ``--block`` consecutive
seeds, runs each block as its own ``lerobot-eval`` (``--seed`` = the block's first seed, one batch of the block's
envs), ``--workers`` blocks at a time, and merges the blocks' episodes in seed order into
``<output_dir>/eval_info.json`` in LeRobot's layout (``overall.pc_success``, ``per_task[0].metrics``).

A block's episodes depend only on its seeds and the checkpoint, so the merged result is the same for any number of
workers and any order in which blocks finish: it equals the same blocks run one after another in one process. It
is not one ``lerobot-eval`` over all N episodes in batches, whose policy draws (Chronos's AR(2) latent) carry on
from batch to batch. A finished block is kept (``<output_dir>/blocks/<first>-<last>/``) and reused by a rerun with
the same checkpoint; a failed block stops the command and names its log. ``benchmarks.smoothness --workers`` runs
its blocks the same way (``run_blocks``) and merges their episodes with their choices.

    lerobot-chronos-eval-parallel --workers 2 --block 10 -- --policy.path=CKPT --env.type=chronos_aloha \\
        --env.task=insertion --eval.n_episodes=50 --seed=1000 --output_dir=OUT
"""

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

BLOCK_RECORD = "block.json"  # beside a finished block's eval_info.json: its checkpoint and seeds
REQUIRED_FLAGS = ("--policy.path", "--eval.n_episodes", "--seed", "--output_dir")
BLOCK_FLAGS = ("--eval.n_episodes", "--eval.batch_size", "--seed", "--output_dir")  # set per block


def checkpoint_fingerprint(checkpoint: Path) -> str:
    """SHA-256 of the checkpoint's weights and config: two evaluations with the same value ran the same policy."""
    digest = hashlib.sha256()
    for name in ("config.json", "model.safetensors"):
        path = checkpoint / name
        if not path.is_file():
            raise ValueError(f"{checkpoint} is not a policy checkpoint folder: it has no {name}.")
        digest.update(path.read_bytes())
    return digest.hexdigest()


def flag_values(flags: list[str]) -> dict[str, str]:
    """``--name=value`` flags as name -> value (the last one wins, as in draccus)."""
    values = {}
    for flag in flags:
        if not flag.startswith("--") or "=" not in flag:
            raise ValueError(f"lerobot-eval flags are passed as --name=value; got {flag!r}.")
        name, value = flag.split("=", 1)
        values[name] = value
    return values


def blocks(first_seed: int, n_episodes: int, block: int) -> list[tuple[int, int]]:
    """(first seed, number of episodes) of each block of at most ``block`` consecutive seeds."""
    return [(seed, min(block, first_seed + n_episodes - seed)) for seed in range(first_seed, first_seed + n_episodes, block)]


def check_blocks(parts: list[dict]) -> str:
    """The one checkpoint fingerprint of blocks (each ``{"checkpoint_sha256", "seeds", ...}``) that may be merged:
    refused if they ran different checkpoints or share a seed."""
    fingerprints = {p["checkpoint_sha256"] for p in parts}
    if len(fingerprints) != 1:
        raise ValueError(f"The blocks disagree on the checkpoint (weights SHA-256 {sorted(fingerprints)}); merge only "
                         "blocks of one checkpoint.")
    seeds = [s for p in parts for s in p["seeds"]]
    if len(set(seeds)) != len(seeds):
        repeated = sorted({s for s in seeds if seeds.count(s) > 1})
        raise ValueError(f"The blocks overlap in seeds {repeated}: each episode seed must be evaluated once.")
    return fingerprints.pop()


def merge_blocks(parts: list[dict]) -> dict:
    """One evaluation from lerobot-eval blocks (each ``{"checkpoint_sha256", "seeds", "result"}``, the result being
    the block's ``eval_info.json``): episodes in seed order, LeRobot's overall aggregates (``check_blocks``'s
    refusals)."""
    fingerprint = check_blocks(parts)
    episodes = sorted(
        (seed, m["sum_rewards"][i], m["max_rewards"][i], m["successes"][i])
        for p in parts for m in [p["result"]["per_task"][0]["metrics"]] for i, seed in enumerate(p["seeds"])
    )
    n = len(episodes)
    metrics = {"seeds": [e[0] for e in episodes], "sum_rewards": [e[1] for e in episodes],
               "max_rewards": [e[2] for e in episodes], "successes": [e[3] for e in episodes]}
    overall = {"avg_sum_reward": sum(metrics["sum_rewards"]) / n, "avg_max_reward": sum(metrics["max_rewards"]) / n,
               "pc_success": 100 * sum(metrics["successes"]) / n, "n_episodes": n}
    return {"per_task": [{"metrics": metrics}], "overall": overall, "checkpoint_sha256": fingerprint,
            "blocks": [{"seeds": [p["seeds"][0], p["seeds"][-1]], "eval_s": p.get("eval_s")} for p in parts]}


def run_block(program: list[str], result_file: str, flags: list[str], first_seed: int, count: int, out: Path,
              fingerprint: str) -> dict:
    """One block through ``program`` (lerobot-eval, or a command taking its flags), its ``result_file`` read back
    (or the block a previous run finished with this checkpoint)."""
    record = out / BLOCK_RECORD
    seeds = list(range(first_seed, first_seed + count))
    if record.exists():
        done = json.loads(record.read_text())
        if done["checkpoint_sha256"] == fingerprint and done["seeds"] == seeds:
            return done
    out.mkdir(parents=True, exist_ok=True)
    kept = [f for f in flags if f.split("=", 1)[0] not in BLOCK_FLAGS]
    command = [*program, *kept, f"--eval.n_episodes={count}", f"--eval.batch_size={count}",
               f"--seed={first_seed}", f"--output_dir={out / 'lerobot_eval'}"]
    log = out / "lerobot_eval.log"
    start = time.monotonic()
    with log.open("w") as f:
        # One torch thread per block unless told otherwise: a block's numbers then do not depend on --workers.
        env = {"OMP_NUM_THREADS": "1", **os.environ}
        returncode = subprocess.run(command, stdout=f, stderr=subprocess.STDOUT, env=env).returncode
    if returncode != 0:
        raise RuntimeError(f"The evaluation of seeds {seeds[0]}-{seeds[-1]} failed (exit {returncode}); see {log}")
    result = {"checkpoint_sha256": fingerprint, "seeds": seeds,
              "result": json.loads((out / "lerobot_eval" / result_file).read_text()),
              "eval_s": round(time.monotonic() - start, 1), "command": command}
    record.write_text(json.dumps(result, indent=2) + "\n")
    return result


def run_blocks(program: list[str], result_file: str, flags: list[str], workers: int, block: int) -> list[dict]:
    """The blocks of the evaluation ``flags`` describe (lerobot-eval's), ``workers`` at a time, in seed order."""
    values = flag_values(flags)
    missing = [name for name in REQUIRED_FLAGS if name not in values]
    if missing:
        raise ValueError(f"An evaluation in blocks needs lerobot-eval's {', '.join(missing)} among its flags.")
    n_episodes, first_seed = int(values["--eval.n_episodes"]), int(values["--seed"])
    if n_episodes < 1 or workers < 1 or block < 1:
        raise ValueError(f"--eval.n_episodes ({n_episodes}), --workers ({workers}) and --block ({block}) must be positive.")
    output_dir = Path(values["--output_dir"])
    fingerprint = checkpoint_fingerprint(Path(values["--policy.path"]))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(run_block, program, result_file, flags, seed, count,
                               output_dir / "blocks" / f"{seed}-{seed + count - 1}", fingerprint)
                   for seed, count in blocks(first_seed, n_episodes, block)]
        return [future.result() for future in futures]


def evaluate(flags: list[str], workers: int, block: int) -> dict:
    """Run the lerobot-eval blocks of ``flags`` on ``workers`` processes and write the merged eval_info.json."""
    start = time.monotonic()
    parts = run_blocks([str(Path(sys.executable).parent / "lerobot-eval")], "eval_info.json", flags, workers, block)
    merged = merge_blocks(parts)
    merged["overall"]["eval_s"] = round(time.monotonic() - start, 1)
    merged["workers"] = workers
    (Path(flag_values(flags)["--output_dir"]) / "eval_info.json").write_text(json.dumps(merged, indent=2) + "\n")
    return merged


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     usage="lerobot-chronos-eval-parallel [--workers W] [--block B] -- <lerobot-eval flags>")
    parser.add_argument("--workers", type=int, default=os.cpu_count(), help="lerobot-eval processes at a time (default: cores)")
    parser.add_argument("--block", type=int, default=10, help="consecutive seeds per lerobot-eval process")
    parser.add_argument("flags", nargs=argparse.REMAINDER, help="lerobot-eval's flags, after --")
    args = parser.parse_args(argv)
    flags = args.flags[1:] if args.flags[:1] == ["--"] else args.flags
    try:
        merged = evaluate(flags, args.workers, args.block)
    except (ValueError, RuntimeError) as error:
        sys.exit(str(error))
    overall = merged["overall"]
    print(f"{overall['pc_success']:.1f}% success over {overall['n_episodes']} episodes (seeds "
          f"{merged['per_task'][0]['metrics']['seeds'][0]}-{merged['per_task'][0]['metrics']['seeds'][-1]}), "
          f"{overall['eval_s']:.0f} s on {args.workers} workers")


if __name__ == "__main__":
    main()
