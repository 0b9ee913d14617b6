"""Chronos beside LeRobot's ACT and Diffusion Policy on the same scripted demonstrations: the paper's ALOHA
precision tasks (transfer_cube, insertion) and this package's memory tasks (put_back, put_back_long, swap,
hidden_goal_maze), state only (observation.state + observation.environment_state), trained with
lerobot-train and evaluated with lerobot-eval. One (task, policy) pair per call so that long runs can be
split; each writes benchmarks/results/<task>_<policy>_<steps>steps.json, and --table prints the markdown
table of all results.

    .venv/bin/python -m benchmarks.task_success --task transfer_cube --policy chronos
    .venv/bin/python -m benchmarks.task_success --task transfer_cube --policy act --steps 10000 --save-every 2000 --curve
    .venv/bin/python -m benchmarks.task_success --task transfer_cube --policy act --steps 10000 --save-every 2000 --curve --evaluate-saved
    .venv/bin/python -m benchmarks.task_success --task transfer_cube --policy act --steps 10000 --save-every 2000 --curve --resume
    .venv/bin/python -m benchmarks.task_success --task put_back --policy chronos --steps 5000 --extend
    .venv/bin/python -m benchmarks.task_success --task put_back --policy chronos --steps 5000 --markovian
    .venv/bin/python -m benchmarks.task_success --task transfer_cube --policy chronos --cameras top --steps 2000
    .venv/bin/python -m benchmarks.task_success --table

--cameras top is LeRobot's camera setting instead of state only: demonstrations recorded as the hub datasets are
(top camera as AV1 video at 480x640 with gym-aloha's stock rendering, the joints, no object poses), Chronos
trained on the frozen-feature cache of that recording (lerobot-chronos-cache-features; its one-time cost is
reported), ACT on the video itself, both backbones randomly initialised (offline: nothing pretrained), and both
evaluated from pixels on LeRobot's stock gym-aloha env (--env.type=aloha). Rows are named <policy>-top. On the
memory tasks (put_back, put_back_long, swap; Chronos only) the same, but rendered at 240x320 (the size Chronos's
encoder reads) and evaluated on this package's env with the top camera and no object poses.

--fast-render (with --cameras, transfer_cube and insertion) records and evaluates those tasks as the memory tasks
are: 240x320 at this package's fast rendering, evaluated on --env.type=chronos_aloha with the same camera, so that
ACT and Chronos see the same images at the size Chronos's encoder reads (rows <policy>-top-fast).

--head-loss-steps M trains Chronos with the action head's losses taken at M random valid steps per episode instead
of every step (ChronosConfig.head_loss_steps; rows chronos-h<M>), the SSM still over the whole episode.

--chunk-size H trains Chronos with action chunks of H steps (ChronosConfig.chunk_size, 16 by default; rows chronos-c<H>).

--markovian trains Chronos's ablation without history (ChronosConfig.markovian, eq. markov_policy): the same
network, data and budget with the SSM reset at every step, a Markovian baseline that executes like Chronos.

--window-frames K [--window-stride S] trains the window baseline (ChronosConfig.history_window_frames and
history_window_stride, eq. window_policy; rows chronos-window<K>x<S>): the SSM from the zero state over K frames S
steps apart at every step (S = 50 by default; K = 6 is LeRobot's pi05 MEM setting, six frames one second apart).

--backbone-image-size H W, with --cameras, builds Chronos's feature cache and trains and deploys the policy with the
frozen backbone at that input size (ChronosConfig.backbone_image_size; its own cache, rows ...-img<H>x<W>).

--ablation KEY trains one row of the paper's action-head ablation (lerobot_chronos.presets.ALOHA_ABLATIONS, e.g.
regression, diffusion, no_bridge; rows chronos-<KEY>); --seed S another training seed (rows ...-seed<S>);
--smoothness evaluates with benchmarks.smoothness (lerobot-eval's own rollouts and episode seeds, the executed
actions kept) and adds the mean absolute jerk and the chunk-boundary jump to the row, and on a memory task each
line of the choice analysis (benchmarks.memory_choices, read on the same episodes); with --eval-workers W both
evaluations run blocks of 10 seeds on W processes (each block seeded at its first seed); --eval-bridge-steps N
evaluates the finished run again with N bridge integration steps (the same weights; rows ...-bridge<N>);
--ablation-tables prints both tables from the rows evaluated with --smoothness, seeds pooled, with the paper's
figure of each row beside ours (its setup and budget, not ours: for the ordering only):

    .venv/bin/python -m benchmarks.task_success --task insertion --policy chronos --ablation no_bridge --steps 3000 --smoothness
    .venv/bin/python -m benchmarks.task_success --task insertion --policy chronos --steps 3000 --smoothness --eval-bridge-steps 10
    .venv/bin/python -m benchmarks.task_success --task insertion --steps 3000 --ablation-tables

--eval-workers W evaluates on W processes (lerobot-chronos-eval-parallel: blocks of 10 consecutive seeds, one
lerobot-eval each, merged in seed order; the same numbers for any W, though not those of one lerobot-eval over all
seeds, whose policy draws carry over from batch to batch). Default 1: one lerobot-eval, as the committed rows.

--save-every N writes a checkpoint every N steps; --curve evaluates each one as well (a learning curve: success
against optimizer steps and training wall time, benchmarks/results/curve_<task>_<policy>_<steps>steps.json, the
latest checkpoint first, each point written as it comes). --resume continues an interrupted run (a long run split over several calls) at its own --steps
with lerobot-train's own --resume from its last checkpoint: same data order, weights, optimizer moments and one
learning-rate schedule; then the evaluations that are missing. --curve --evaluate-saved evaluates the checkpoints
the run has saved so far without training (beside the training run, or after it was interrupted), and the run's
own evaluations later skip them. A curve stopped after its first point (the final checkpoint) gives the row with
--resume and no --curve, that checkpoint not evaluated again. Training seconds count each segment up to its last
checkpoint (work lost to an interruption is not counted). --extend trains a finished run on to a larger --steps;
LeRobot fits the cosine schedule to the new total, so the learning rate restarts from that longer curve's value at
the resumed step (a warm restart); the row adds the earlier rows' training seconds.

Budgets (stated in every result file, steps and batch size). Batch sizes differ by what a sample is: a
Chronos sample is one whole episode (200-400 supervised steps), so Chronos trains on 2 episodes per step; ACT and Diffusion train on 8 frames per step, LeRobot's default unit.
Settings changed from LeRobot's defaults, and why:
- every policy normalises observation.environment_state with MEAN_STD (ACT's default mapping has no ENV
  entry and would feed raw poses);
- ACT: lr 1e-4 instead of 1e-5 (1e-5 does not move in a CPU-sized number of steps);
- Diffusion: DDIM with 10 inference steps and down_dims [128, 256, 512] instead of DDPM with 100 steps
  and [512, 1024, 2048]: at the defaults one chunk takes over a minute on a 2-core CPU (benchmarks/README.md),
  and 50 evaluation episodes would take days.
"""

import argparse
import json
import platform
import shutil
import sys
import time
from pathlib import Path

import torch
from lerobot.utils.constants import OBS_IMAGES

from benchmarks.common import wilson_interval
from benchmarks.memory_choices import OUTCOMES, SUCCESS
from lerobot_chronos.pipeline import (
    BIN,
    MAZE_TASK,
    STOCK_ALOHA_TASKS,
    cache_command,
    episode_length,
    eval_command,
    record_command,
    run_stage,
    success_rate,
    train_command,
)
from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.presets import ALOHA_ABLATIONS, CPU_PRESET
from lerobot_chronos.sim.env_configs import CHANCE_LEVELS

RESULTS = Path(__file__).parent / "results"
# Memory tasks trained from the camera: hub-format recordings (video, joints, no object poses; the maze: the ball, no
# shown goal), evaluated on their env with the same camera and no object poses or goal.
CAMERA_MEMORY_TASKS = ("put_back", "put_back_long", "swap", MAZE_TASK)
ENV_NORMALIZATION = '{"VISUAL": "MEAN_STD", "STATE": "MEAN_STD", "ENV": "MEAN_STD", "ACTION": "MEAN_STD"}'
POLICIES = {
    "chronos": ({**CPU_PRESET}, 2),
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


def last_checkpoint(train_dir: Path) -> Path:
    last = train_dir / "checkpoints" / "last"
    if not (last / "pretrained_model" / "train_config.json").exists():
        raise SystemExit(f"{train_dir} has no checkpoint to continue from.")
    return last


def resume_command(train_dir: Path, steps: int | None = None) -> list[str]:
    """``lerobot-train --resume`` from the run's last checkpoint: at the run's own --steps and save frequency (one
    schedule), or, with ``steps``, to a larger total (LeRobot refits the cosine schedule to it: a warm restart)."""
    config = last_checkpoint(train_dir) / "pretrained_model" / "train_config.json"
    extend = [] if steps is None else [f"--steps={steps}", f"--save_freq={steps}"]
    return [str(BIN / "lerobot-train"), f"--config_path={config}", "--resume=true", *extend]


def trained_steps(train_dir: Path) -> int:
    state = last_checkpoint(train_dir) / "training_state" / "training_step.json"
    return json.loads(state.read_text())["step"]


def saved_checkpoints(train_dir: Path) -> dict[int, Path]:
    """lerobot-train's complete checkpoints (``checkpoints/<step>``) by step."""
    folders = (train_dir / "checkpoints").glob("[0-9]*")
    return {int(p.name): p for p in sorted(folders) if (p / "training_state" / "training_step.json").exists()}


class TrainingClock:
    """Training wall seconds to reach each checkpoint of a run split into segments (the first lerobot-train call and
    each --resume). A segment counts up to its last checkpoint: work lost to an interruption after it is not counted.
    The segments' start times are kept in ``path`` beside the run (lerobot-train owns its output folder)."""

    def __init__(self, path: Path):
        self.path = path
        self.starts: list[float] = json.loads(path.read_text()) if path.exists() else []

    def start_run(self) -> None:
        """A new run: the starts of any earlier run of the same name (its folder since removed) are dropped."""
        self.starts = []
        self.start_segment()

    def start_segment(self) -> None:
        self.starts.append(time.time())
        self.path.write_text(json.dumps(self.starts) + "\n")

    def seconds(self, checkpoints: dict[int, Path]) -> dict[int, float]:
        saved_at = {step: (p / "training_state" / "training_step.json").stat().st_mtime for step, p in checkpoints.items()}
        seconds, earlier = {}, 0.0
        for start, end in zip(self.starts, [*self.starts[1:], float("inf")]):
            inside = {step: t for step, t in saved_at.items() if start <= t < end}
            seconds.update({step: earlier + t - start for step, t in inside.items()})
            if inside:
                earlier += max(inside.values()) - start
        return seconds


def run_name(args: argparse.Namespace) -> str:
    """The pair's name in file names and the table: the policy, ``-c<H>`` for another action chunk length H,
    ``-k<K>`` for another IMLE K, ``-dt<D>`` for the
    SSM's smallest initial step size D, ``-h<M>`` for head losses at M steps per episode, ``-markovian``,
    ``-window<K>x<S>`` for the window of K frames at stride S, ``-<ablation>``, ``-<camera>`` from pixels,
    ``-img<H>x<W>`` for another backbone input size, ``-fast`` for the fast 240x320 rendering of a stock task,
    ``-seed<S>`` for another training seed."""
    return (args.policy + ("" if args.chunk_size is None else f"-c{args.chunk_size}")
            + ("" if args.imle_samples is None else f"-k{args.imle_samples}")
            + ("" if args.ssm_dt_min is None else f"-dt{args.ssm_dt_min:g}")
            + ("" if args.head_loss_steps is None else f"-h{args.head_loss_steps}")
            + ("-markovian" if args.markovian else "")
            + ("" if args.window_frames is None else f"-window{args.window_frames}x{args.window_stride}")
            + (f"-{args.ablation}" if args.ablation else "")
            + "".join(f"-{c}" for c in args.cameras)
            + ("" if args.backbone_image_size is None else "-img{}x{}".format(*args.backbone_image_size))
            + ("-fast" if args.fast_render else "")
            + (f"-seed{args.seed}" if args.seed else ""))


def run(args: argparse.Namespace) -> dict:
    """Record (once per task), train, evaluate; returns the row of the final checkpoint. With --curve, every
    checkpoint (one each --save-every steps) is evaluated too, the latest first, each point written to the curve file
as it comes.
    With --eval-bridge-steps N, only evaluates the pair's finished run with N bridge steps. With --evaluate-saved,
    only evaluates the curve's checkpoints saved so far, and returns None unless the run has finished."""
    task, policy, episodes, steps, work, cameras = args.task, args.policy, args.episodes, args.steps, args.work, args.cameras
    eval_episodes, eval_seed, resume, extend = args.eval_episodes, args.eval_seed, args.resume, args.extend
    suffix = "".join(f"_{c}" for c in cameras) + ("_fast" if args.fast_render else "")
    # evaluated on LeRobot's gym-aloha env, rendered as it does
    stock = bool(cameras) and task in STOCK_ALOHA_TASKS and not args.fast_render
    data, repo_id = work / f"data_{task}_{episodes}{suffix}", f"local/{task}_scripted{suffix}"
    name = run_name(args)
    train_dir, train_log = work / f"train_{task}_{name}", work / f"train_{task}_{name}_{steps}steps.log"
    if args.evaluate_saved and not saved_checkpoints(train_dir):
        raise SystemExit(f"{train_dir} has no saved checkpoint to evaluate yet.")
    work.mkdir(parents=True, exist_ok=True)
    record_seconds = cache_seconds = None
    if not (data / "meta" / "info.json").exists():
        record = record_command(task, data, repo_id, episodes, list(cameras), hub_format=bool(cameras),
                                stock_render=stock)
        record_seconds = run_stage("record", record, work / f"record_{task}{suffix}.log")
    flags, batch_size = POLICIES[policy]
    if cameras:  # random backbones for both (Chronos freezes its, ACT trains its): nothing pretrained can be downloaded here
        flags = {**flags, "pretrained_backbone_weights": "null"}
    if cameras and policy == "chronos":  # Chronos trains on the frozen-feature cache of the recording
        size = args.backbone_image_size
        size_suffix = "" if size is None else "_{}x{}".format(*size)
        cache = work / f"cache_{task}_{episodes}{suffix}{size_suffix}"
        if not (cache / "meta" / "info.json").exists():
            cache_seconds = run_stage("cache", cache_command(repo_id, data, cache, size),
                                      work / f"cache_{task}{suffix}{size_suffix}.log")
        if size is not None:
            flags = {**flags, "backbone_image_size": "[{},{}]".format(*size)}
        data, repo_id = cache, f"{repo_id}_image_features"
    if policy == "chronos":  # the episode window matches the task's episode length
        flags = {**flags, "max_episode_length": episode_length(task)}
        if args.chunk_size is not None:
            flags["chunk_size"] = args.chunk_size
        if args.imle_samples is not None:
            flags["imle_samples"] = args.imle_samples
        if args.ssm_dt_min is not None:
            flags["ssm_dt_min"] = args.ssm_dt_min
        if args.head_loss_steps is not None:
            flags["head_loss_steps"] = args.head_loss_steps
        if args.markovian:
            flags["markovian"] = True
        if args.window_frames is not None:
            flags["history_window_frames"] = args.window_frames
            flags["history_window_stride"] = args.window_stride
        flags.update(ALOHA_ABLATIONS.get(args.ablation, {}))
    clock = TrainingClock(work / f"train_{task}_{name}_segments.json")
    if args.eval_bridge_steps is not None:  # the same weights, another number of bridge steps at inference
        name += f"-bridge{args.eval_bridge_steps}"
    eval_dir = work / f"eval_{task}_{name}_{steps}steps"
    earlier_seconds, resumed_from = 0, None
    if args.eval_bridge_steps is not None:
        if trained_steps(train_dir) != steps:
            raise SystemExit(f"--eval-bridge-steps evaluates the finished {steps}-step run in {train_dir}; train it first.")
    elif resume:  # the interrupted run goes on at its own --steps: one learning-rate schedule
        earlier = RESULTS / f"{task}_{name}_{steps}steps.json"
        if trained_steps(train_dir) == steps and earlier.exists():  # evaluated again: its training as its row has it
            trained = json.loads(earlier.read_text())
            resumed_from, earlier_seconds = trained["resumed_from_step"], trained["seconds"]["train"]
        started_with = json.loads((last_checkpoint(train_dir) / "pretrained_model" / "train_config.json").read_text())["steps"]
        if not clock.path.exists():
            raise SystemExit(f"{train_dir} has no {clock.path.name}: only a run started by this command can be resumed.")
        if started_with != steps:
            raise SystemExit(f"{train_dir} was started with --steps {started_with}; --resume continues it at those "
                             f"steps (one schedule). To train past them, --extend (a warm restart).")
        if trained_steps(train_dir) < steps:
            clock.start_segment()
            run_stage("train", resume_command(train_dir), train_log.with_suffix(f".resumed{trained_steps(train_dir)}.log"))
    elif extend:
        resumed_from = trained_steps(train_dir)
        if resumed_from >= steps:
            raise SystemExit(f"{train_dir} already has {resumed_from} steps; --steps must be larger to extend.")
        earlier = RESULTS / f"{task}_{name}_{resumed_from}steps.json"
        if not earlier.exists():
            raise SystemExit(f"--extend adds the earlier training time from {earlier}, which does not exist.")
        earlier_seconds = json.loads(earlier.read_text())["seconds"]["train"]
        earlier_seconds += run_stage("train", resume_command(train_dir, steps), train_log)
    elif not args.evaluate_saved:  # a new run (--evaluate-saved trains nothing)
        for d in [train_dir, eval_dir]:
            if d.exists():
                raise SystemExit(f"{d} exists from an earlier run; remove it to run this pair again, or --resume it.")
        clock.start_run()
        run_stage("train", train_command(policy, flags, repo_id, data, train_dir, steps, batch_size, seed=args.seed,
                                         save_freq=args.save_every), train_log)
    train_seconds = clock.seconds(saved_checkpoints(train_dir))

    observations = "observation.state + observation.environment_state"
    if stock:
        observations = (" + ".join(f"observation.images.{c}" for c in cameras)
                        + " (480x640 AV1 video, gym-aloha's stock rendering) + observation.state; evaluated on "
                        + f"--env.type=aloha --env.task={STOCK_ALOHA_TASKS[task]}")
    elif cameras:
        env = "--env.type=hidden_goal_maze" if task == MAZE_TASK else f"--env.type=chronos_aloha --env.task={task}"
        observations = (" + ".join(f"observation.images.{c}" for c in cameras)
                        + f" ({'240x240 AV1 video' if task == MAZE_TASK else '240x320 AV1 video, fast rendering'}) + "
                        + f"observation.state; evaluated on {env} --env.cameras=[{','.join(cameras)}] "
                        + "--env.environment_state=false")
    row = {
        "task": task,
        "policy": name,
        "observations": observations,
        "demonstrations": episodes,
        "demonstration_seeds": f"the first {episodes} successful seeds from 0",
        "train_steps": steps,
        "resumed_from_step": resumed_from,
        "batch_size": f"{batch_size} {'episodes' if policy == 'chronos' else 'frames'}",
        "train_seed": args.seed,
        "policy_flags": flags,
        "eval_episodes": eval_episodes,
        "eval_seeds": [eval_seed, eval_seed + eval_episodes - 1],
        "eval_workers": args.eval_workers,
    }

    def evaluate(step: int) -> dict:
        """lerobot-eval on the checkpoint of ``step``. The folder of an interrupted earlier eval is redone, but for the
        blocks it finished on these weights when evaluating in blocks (``parallel_eval.run_block`` reuses them; the
        row's eval seconds are then this run's, each block's own are in its result)."""
        out = eval_dir if step == steps else work / f"eval_{task}_{name}_{step}of{steps}steps"
        in_blocks = args.eval_workers > 1  # blocks of 10 seeds, W at a time
        if out.exists() and not in_blocks:
            shutil.rmtree(out)
        command = eval_command(saved_checkpoints(train_dir)[step] / "pretrained_model", task,
                               [] if stock else list(cameras), out, eval_episodes, 10, eval_seed, stock_env=stock,
                               environment_state=not cameras)
        if args.eval_bridge_steps is not None:
            command.append(f"--policy.bridge_steps={args.eval_bridge_steps}")
        if args.smoothness:  # lerobot-eval's rollouts with the same seeds, the executed actions kept
            blocks = [f"--workers={args.eval_workers}", "--block=10"] if in_blocks else []
            command = [sys.executable, "-m", "benchmarks.smoothness", *blocks, *command[1:]]
        elif in_blocks:  # blocks of 10 seeds, one lerobot-eval each, on W processes (parallel_eval.py)
            command = [str(BIN / "lerobot-chronos-eval-parallel"), f"--workers={args.eval_workers}", "--block=10", "--",
                       *command[1:]]
        seconds = run_stage("eval", command, out.with_suffix(".log"))
        seconds_to_step = train_seconds.get(step)  # None for a run trained on with --extend (timed by its rows)
        smoothness = json.loads((out / "smoothness.json").read_text())["overall"] if args.smoothness else {}
        return {"step": step, "train_seconds": None if seconds_to_step is None else round(seconds_to_step),
                "success_percent": smoothness["pc_success"] if args.smoothness else success_rate(out),
                **{k: smoothness[k] for k in ("mean_abs_jerk", "chunk_jump", "choices") if k in smoothness},
                "eval_seconds": round(seconds)}

    # A curve's points so far: its final point, once evaluated, is the row's without --curve too (a curve stopped
    # after its first point, the latest checkpoint, gives the row without evaluating that checkpoint again).
    curve_file = RESULTS / f"curve_{task}_{name}_{steps}steps.json"
    points = json.loads(curve_file.read_text())["points"] if curve_file.exists() else []
    if args.curve:  # every checkpoint, the latest first, each point written (in step order) as it comes
        for step in sorted(saved_checkpoints(train_dir), reverse=True):
            if step not in {p["step"] for p in points}:
                points = sorted([*points, evaluate(step)], key=lambda p: p["step"])
                curve_file.write_text(json.dumps({**row, "save_every": args.save_every, "points": points,
                                                  "machine": machine()}, indent=2) + "\n")
    final = next((p for p in points if p["step"] == steps and (not args.smoothness or "mean_abs_jerk" in p)), None)
    if final is None and args.evaluate_saved:  # the run has not reached its last step: its curve so far
        print(f"evaluated the saved checkpoints: {curve_file}")
        return None
    final = final or evaluate(steps)
    return {
        **row,
        "success_percent": final["success_percent"],
        **{k: final[k] for k in ("mean_abs_jerk", "chunk_jump", "choices") if k in final},
        "seconds": {"record": record_seconds, "cache": cache_seconds,
                    "train": round(earlier_seconds) if extend or resumed_from else final["train_seconds"],
                    "eval": final["eval_seconds"]},
        "machine": machine(),
    }


# The paper's figures on ALOHA insertion (its setup: 50 demonstrations, 50 trials, its budget), printed beside ours
# to compare orderings only: tab. aloha_ablation by ablation_variant, tab. aloha_steps by N.
PAPER_ABLATION_SUCCESS = {"full": 90, "regression": 76, "diffusion": 66, "flow_matching": 72, "no_bridge": 86,
                          "regression_prior": 84, "first_order_schedule": 72}
PAPER_BRIDGE_STEPS_SUCCESS = {1: 84, 2: 82, 3: 90, 4: 84, 5: 90, 7: 86, 10: 84, 15: 88}


def result_rows() -> list[dict]:
    return [json.loads(p.read_text()) for p in RESULTS.glob("*steps.json") if not p.name.startswith("curve_")]


def ablation_variant(row: dict) -> str | None:
    """The row's line in ablation_table: "full", an ALOHA_ABLATIONS key, or None (another kind of row, including
    the same weights at another N, ...-bridge<N>). Names are run_name's: chronos[-<ablation>][-seed<S>]."""
    name = row["policy"].split("-seed")[0]
    if name == "chronos":
        return "full"
    ablation = name.removeprefix("chronos-")
    return ablation if name.startswith("chronos-") and ablation in ALOHA_ABLATIONS else None


def in_ablation_tables(row: dict) -> bool:
    """Rows only the ablation tables show (an ablation, another training seed, the same weights at another N)."""
    return ablation_variant(row) not in (None, "full") or "-seed" in row["policy"] or "-bridge" in row["policy"]


def pooled(rows: list[dict]) -> tuple[int, int]:
    """Successes and episodes over rows (one per training seed)."""
    return (sum(round(r["success_percent"] * r["eval_episodes"] / 100) for r in rows), sum(r["eval_episodes"] for r in rows))


def ablation_table(task: str, steps: int) -> str:
    """tab. aloha_ablation on our data: one line per variant (the full model first), every training seed's success,
    the pooled success over seeds with its 95% Wilson interval, mean |jerk| and chunk jump (means over seeds), and
    the paper's figure for the same row. Rows evaluated with --smoothness only."""
    rows = [r for r in result_rows() if r["task"] == task and r["train_steps"] == steps and "mean_abs_jerk" in r]
    lines = ["| variant | config (over the full model) | seeds: success | pooled | 95% Wilson | mean abs jerk | chunk jump "
             "| paper |", "|---|---|---|---:|---:|---:|---:|---:|"]
    for key in ["full", *ALOHA_ABLATIONS]:
        variant = sorted((r for r in rows if ablation_variant(r) == key), key=lambda r: r["train_seed"])
        if not variant:
            continue
        successes, episodes = pooled(variant)
        low, high = wilson_interval(successes, episodes)
        per_seed = ", ".join(f"{r['train_seed']}: {r['success_percent']:.0f}%" for r in variant)
        config = ", ".join(f"{field}={value}" for field, value in ALOHA_ABLATIONS.get(key, {}).items()) or "-"
        jerk, jump = (sum(r[k] for r in variant) / len(variant) for k in ("mean_abs_jerk", "chunk_jump"))
        lines.append(f"| {key} | {config} | {per_seed} | {100 * successes / episodes:.0f}% ({successes}/{episodes}) | "
                     f"{100 * low:.0f}-{100 * high:.0f}% | {jerk:.3g} | {jump:.3g} | {PAPER_ABLATION_SUCCESS[key]}% |")
    return "\n".join(lines)


def bridge_steps_table(task: str, steps: int) -> str:
    """tab. aloha_steps on our data: the full model's seed-0 run evaluated with N bridge integration steps; the
    N it was trained and first evaluated with (ChronosConfig.bridge_steps) is the run's own row."""
    rows = {r["policy"]: r for r in result_rows() if r["task"] == task and r["train_steps"] == steps and "mean_abs_jerk" in r}
    by_n = {int(name.removeprefix("chronos-bridge")): r for name, r in rows.items() if name.startswith("chronos-bridge")}
    if "chronos" in rows:
        by_n.setdefault(rows["chronos"]["policy_flags"].get("bridge_steps", ChronosConfig.bridge_steps), rows["chronos"])
    lines = ["| N | success | 95% Wilson | mean abs jerk | chunk jump | paper |", "|---:|---:|---:|---:|---:|---:|"]
    for n, r in sorted(by_n.items()):
        successes, episodes = pooled([r])
        low, high = wilson_interval(successes, episodes)
        lines.append(f"| {n} | {r['success_percent']:.0f}% ({successes}/{episodes}) | {100 * low:.0f}-{100 * high:.0f}% | "
                     f"{r['mean_abs_jerk']:.3g} | {r['chunk_jump']:.3g} | {PAPER_BRIDGE_STEPS_SUCCESS[n]}% |")
    return "\n".join(lines)


def table() -> str:
    rows = sorted((r for r in result_rows() if not in_ablation_tables(r)), key=lambda r: (r["task"], r["policy"], r["train_steps"]))
    lines = ["| task | chance | policy | success | 95% Wilson | demos | steps | batch | train s | eval episodes (seeds) |",
             "|---|---:|---|---:|---:|---:|---:|---|---:|---|"]
    for r in rows:
        chance = f"{100 * CHANCE_LEVELS[r['task']]:.0f}%" if r["task"] in CHANCE_LEVELS else "-"
        resumed = r.get("resumed_from_step")
        steps = f"{r['train_steps']} (resumed at {resumed})" if resumed else r["train_steps"]
        low, high = wilson_interval(*pooled([r]))
        lines.append(f"| {r['task']} | {chance} | {r['policy']} | {r['success_percent']:.0f}% | {100 * low:.0f}-{100 * high:.0f}% | "
                     f"{r['demonstrations']} | {steps} | "
                     f"{r['batch_size']} | {r['seconds']['train']} | {r['eval_episodes']} ({r['eval_seeds'][0]}-{r['eval_seeds'][1]}) |")
    return "\n".join(lines)


FAILED_OUTCOMES = [line for line in OUTCOMES if line != SUCCESS]  # the choice analysis of the failed episodes


def history_of(row: dict) -> str:
    """What a Chronos row's policy sees of the past: the whole episode, a window (eq. window_policy), or nothing."""
    flags = row["policy_flags"]
    if flags.get("markovian"):
        return "none (markovian)"
    if "history_window_frames" in flags:
        frames, stride = flags["history_window_frames"], flags["history_window_stride"]
        return f"window of {frames} frames {stride} steps apart (span {(frames - 1) * stride})"
    return "the whole episode"


def observed(row: dict) -> str:
    """What a row's policy observes: the camera (and the joints) or the state (the joints and the object poses)."""
    return "camera" if row["observations"].startswith(OBS_IMAGES) else "state"


def memory_table() -> str:
    """The memory tasks, Chronos from the state and from the camera, with the whole history, a window and none,
    each with its success (95% Wilson interval) and its episodes by line of the choice analysis (rows evaluated
    with --smoothness)."""
    rows = sorted((r for r in result_rows() if r["task"] in CHANCE_LEVELS and r["policy"].startswith("chronos")
                   and not in_ablation_tables(r)),
                  key=lambda r: (r["task"], observed(r) == "camera", "markovian" in r["policy_flags"],
                                 "history_window_frames" in r["policy_flags"], r["train_steps"], r["policy"]))
    lines = ["| task | chance | run | observes | history | success | 95% Wilson | " + " | ".join(FAILED_OUTCOMES) +
             " | steps | batch | eval episodes (seeds) |", "|---|---:|---|---|---|---:|---:|---:|---:|---:|---:|---|---|"]
    for r in rows:
        successes, episodes = pooled([r])
        low, high = wilson_interval(successes, episodes)
        choices = [str(r["choices"].get(line, 0)) if "choices" in r else "-" for line in FAILED_OUTCOMES]
        lines.append(f"| {r['task']} | {100 * CHANCE_LEVELS[r['task']]:.0f}% | {r['policy']} | {observed(r)} | {history_of(r)} | "
                     f"{r['success_percent']:.0f}% ({successes}/{episodes}) | {100 * low:.0f}-{100 * high:.0f}% | "
                     f"{' | '.join(choices)} | {r['train_steps']} | {r['batch_size']} | "
                     f"{r['eval_episodes']} ({r['eval_seeds'][0]}-{r['eval_seeds'][1]}) |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=["transfer_cube", "insertion", "put_back", "put_back_long", "swap", "hidden_goal_maze"])
    parser.add_argument("--policy", choices=sorted(POLICIES))
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument("--eval-seed", type=int, default=1000)
    parser.add_argument("--eval-workers", type=int, default=1,
                        help="evaluate on W processes in blocks of 10 seeds (lerobot-chronos-eval-parallel, or "
                             "benchmarks.smoothness --workers); 1: one process")
    parser.add_argument("--work", type=Path, default=Path("outputs/benchmarks"), help="data, checkpoints, logs")
    parser.add_argument("--resume", action="store_true",
                        help="continue the pair's interrupted run in --work at its own --steps (one schedule), then evaluate")
    parser.add_argument("--extend", action="store_true",
                        help="train the pair's finished run on to a larger --steps (LeRobot refits the cosine: warm restart)")
    parser.add_argument("--save-every", type=int, help="a checkpoint every N steps (default: only the last)")
    parser.add_argument("--curve", action="store_true",
                        help="evaluate every checkpoint; points go to benchmarks/results/curve_<task>_<policy>_<steps>steps.json")
    parser.add_argument("--evaluate-saved", action="store_true",
                        help="with --curve: evaluate the checkpoints saved so far without training (beside the run, or after it stopped)")
    parser.add_argument("--chunk-size", type=int,
                        help="Chronos only: the action chunk length H (ChronosConfig.chunk_size; rows -c<H>)")
    parser.add_argument("--imle-samples", type=int, help="Chronos only: IMLE candidates K (default: ChronosConfig.imle_samples)")
    parser.add_argument("--ssm-dt-min", type=float,
                        help="Chronos only: the SSM heads' smallest initial step size (ChronosConfig.ssm_dt_min)")
    parser.add_argument("--head-loss-steps", type=int,
                        help="Chronos only: the head's losses at M random valid steps per episode (ChronosConfig.head_loss_steps)")
    parser.add_argument("--markovian", action="store_true", help="Chronos only: the ablation without history")
    parser.add_argument("--window-frames", type=int,
                        help="Chronos only: the window baseline of K frames (ChronosConfig.history_window_frames)")
    parser.add_argument("--window-stride", type=int,
                        help="with --window-frames: S steps between its frames (default: ChronosConfig.history_window_stride)")
    parser.add_argument("--ablation", choices=sorted(ALOHA_ABLATIONS),
                        help="Chronos only: a row of the paper's action-head ablation (lerobot_chronos.presets.ALOHA_ABLATIONS)")
    parser.add_argument("--seed", type=int, default=0, help="lerobot-train's --seed (rows -seed<S> when not 0)")
    parser.add_argument("--smoothness", action="store_true",
                        help="evaluate with benchmarks.smoothness (lerobot-eval's rollouts and seeds) and report jerk and chunk jump")
    parser.add_argument("--eval-bridge-steps", type=int,
                        help="Chronos only: evaluate the finished run with --policy.bridge_steps=N (row -bridge<N>)")
    parser.add_argument("--cameras", nargs="+", choices=["top"], default=[],
                        help="from pixels on LeRobot's camera setting (transfer_cube and insertion: chronos and act; "
                             f"{', '.join(CAMERA_MEMORY_TASKS)}: chronos)")
    parser.add_argument("--backbone-image-size", type=int, nargs=2, metavar=("H", "W"),
                        help="Chronos with --cameras: the frozen backbone's input size, of the cache and the policy "
                             "(ChronosConfig.backbone_image_size; rows -img<H>x<W>)")
    parser.add_argument("--fast-render", action="store_true",
                        help="with --cameras on transfer_cube or insertion: 240x320 fast rendering, evaluated on "
                             "chronos_aloha (rows -top-fast)")
    parser.add_argument("--table", action="store_true", help="print the table of committed results and exit")
    parser.add_argument("--memory-table", action="store_true",
                        help="print the table of the memory tasks from the camera (history, success, choices) and exit")
    parser.add_argument("--ablation-tables", action="store_true",
                        help="print the ablation table and the bridge-steps table of --task at --steps and exit")
    args = parser.parse_args(argv)
    if args.table:
        print(table())
        return
    if args.memory_table:
        print(memory_table())
        return
    if args.ablation_tables:
        if not args.task:
            parser.error("--ablation-tables needs --task (and --steps, the budget of the rows)")
        print(ablation_table(args.task, args.steps) + "\n\n" + bridge_steps_table(args.task, args.steps))
        return
    if not (args.task and args.policy):
        parser.error("--task and --policy are required (or --table)")
    for flag, what in (("--imle-samples", "a positive number of IMLE candidates"),
                       ("--chunk-size", "a positive action chunk length"),
                       ("--head-loss-steps", "a positive number of steps per episode")):
        value = getattr(args, flag[2:].replace("-", "_"))
        if value is not None and (args.policy != "chronos" or value < 1):
            parser.error(f"{flag} is {what}, for --policy chronos only")
    if args.eval_workers < 1:
        parser.error("--eval-workers is a positive number of evaluation processes")
    if args.ssm_dt_min is not None:
        if args.policy != "chronos":
            parser.error("--ssm-dt-min is the SSM's smallest initial step size, for --policy chronos only")
        try:  # the config's own check
            ChronosConfig(ssm_dt_min=args.ssm_dt_min, device="cpu")
        except ValueError as error:
            parser.error(f"--ssm-dt-min is the SSM's smallest initial step size: {error}")
    if args.markovian and args.policy != "chronos":
        parser.error("--markovian is Chronos's ablation without history, for --policy chronos only")
    if args.window_frames is not None or args.window_stride is not None:
        if args.policy != "chronos" or args.window_frames is None:
            parser.error("--window-frames K [--window-stride S] is Chronos's window baseline, for --policy chronos only")
        if args.window_stride is None:
            args.window_stride = ChronosConfig.history_window_stride
        try:  # the config's own checks, at the task's episode length
            ChronosConfig(history_window_frames=args.window_frames, history_window_stride=args.window_stride,
                          markovian=args.markovian, max_episode_length=episode_length(args.task), device="cpu")
        except ValueError as error:
            parser.error(f"--window-frames {args.window_frames} --window-stride {args.window_stride}: {error}")
    if args.cameras and not ((args.task in STOCK_ALOHA_TASKS and args.policy in ("chronos", "act"))
                             or (args.task in CAMERA_MEMORY_TASKS and args.policy == "chronos")):
        parser.error(f"--cameras runs {sorted(STOCK_ALOHA_TASKS)} with --policy chronos or act, and "
                     f"{', '.join(CAMERA_MEMORY_TASKS)} with --policy chronos")
    if args.backbone_image_size is not None:
        if not (args.cameras and args.policy == "chronos"):
            parser.error("--backbone-image-size is the input size of Chronos's frozen backbone: with --policy chronos "
                         "and --cameras")
        if min(args.backbone_image_size) < 1:
            parser.error(f"--backbone-image-size is a positive (h, w), got {args.backbone_image_size}")
    if args.fast_render and not (args.cameras and args.task in STOCK_ALOHA_TASKS):
        parser.error(f"--fast-render renders {sorted(STOCK_ALOHA_TASKS)} from --cameras at 240x320 instead of "
                     "gym-aloha's 480x640; the other tasks are always rendered so")
    if args.resume and args.extend:
        parser.error("--resume continues a run at its own --steps, --extend trains on past them: one or the other")
    if args.save_every is not None and not 0 < args.save_every <= args.steps:
        parser.error("--save-every is a number of steps between checkpoints, at most --steps")
    if args.curve and args.save_every is None:
        parser.error("--curve evaluates the checkpoints that --save-every N writes")
    if args.evaluate_saved and (not args.curve or args.resume or args.extend):
        parser.error("--evaluate-saved evaluates a --curve run's saved checkpoints without training: with --curve, "
                     "without --resume or --extend")
    if args.ablation and args.policy != "chronos":
        parser.error("--ablation is one of Chronos's action-head ablations, for --policy chronos only")
    if args.eval_bridge_steps is not None and (args.policy != "chronos" or args.curve or args.resume or args.extend):
        parser.error("--eval-bridge-steps re-evaluates a finished Chronos run: without --curve, --resume, --extend")
    if args.eval_bridge_steps is not None and ALOHA_ABLATIONS.get(args.ablation, {}).get("use_bridge", True) is False:
        parser.error(f"--eval-bridge-steps needs the bridge, which the ablation {args.ablation} has not")
    result = run(args)
    if result is None:  # --evaluate-saved before the run's last step: no row yet
        return
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{args.task}_{result['policy']}_{args.steps}steps.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
