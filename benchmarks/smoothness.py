"""Success and smoothness of every evaluated episode: ``lerobot-eval``'s own rollouts, with the executed actions
and (for Chronos) every generated chunk kept, reduced by ``lerobot_chronos.smoothness`` to the mean absolute jerk
and the chunk-boundary jump of each episode, beside its success. On a memory task (put_back, put_back_long, swap,
hidden_goal_maze) each episode's choice as well (``benchmarks.memory_choices``: what it had to remember, what it
chose, and its line of the choice analysis), read from the sub-envs' object poses, which a camera-only policy
does not observe.

It takes ``lerobot-eval``'s flags: any ``lerobot-eval`` command line runs here with ``lerobot-eval`` replaced by
``python -m benchmarks.smoothness``, and ``--policy.*`` flags override the checkpoint's config as they do there
(e.g. ``--policy.bridge_steps=3``):

    .venv/bin/python -m benchmarks.smoothness --policy.path=outputs/train/chronos/checkpoints/last/pretrained_model \
        --env.type=chronos_aloha --env.task=insertion --eval.n_episodes=50 --eval.batch_size=10 --seed=1000 \
        --output_dir=outputs/eval/insertion_smoothness

Envs, policy and processors are built as ``lerobot-eval`` builds them, after the same ``set_seed(--seed)``, and the
batches of episodes get the same env seeds, so the episodes and their successes are those ``lerobot-eval``
reports for the same flags (no videos are rendered). Writes ``<output_dir>/smoothness.json``: every episode's
seed, success, sum of rewards, steps, mean absolute jerk and chunk-boundary jump, and their means. Actions are
normalised by the mean and standard deviation of the checkpoint's action statistics, whatever the policy's own
normalisation mode, so that policies trained on the same data compare on one scale. Only policies that expose
``last_chunk`` (Chronos) report the chunk jump; for others it is null.

``--workers=W --block=B`` (both optional once one is given; B defaults to 10) splits the episodes into blocks of B
consecutive seeds, each evaluated by its own process as ``lerobot-chronos-eval-parallel`` runs lerobot-eval's
(``lerobot_chronos.parallel_eval``: each block seeded at its first seed, W at a time, a finished block reused), and
merges their episodes in seed order into one ``smoothness.json``: the same for any W, not the same episodes as one
process over all the seeds, whose policy draws carry on from batch to batch.
"""

import json
import logging
import os
import sys
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

import einops
import torch
from lerobot.configs import parser
from lerobot.configs.eval import EvalPipelineConfig
from lerobot.envs import close_envs, make_env, make_env_pre_post_processors
from lerobot.policies import make_policy, make_pre_post_processors
from lerobot.processor import UnnormalizerProcessorStep
from lerobot.scripts.lerobot_eval import rollout
from lerobot.utils.constants import ACTION
from lerobot.utils.import_utils import register_third_party_plugins
from lerobot.utils.random_utils import set_seed
from lerobot.utils.utils import init_logging

from benchmarks.memory_choices import CHOICES, UNSEEN_WRONG_CHOICE, outcome
from benchmarks.rollouts import TASKS
from lerobot_chronos.parallel_eval import check_blocks, flag_values, run_blocks
from lerobot_chronos.sim.hidden_goal_maze.env import GOAL_NAMES
from lerobot_chronos.sim.hidden_goal_maze.env import TASK_NAME as MAZE_TASK
from lerobot_chronos.smoothness import chunk_boundary_jump, mean_absolute_jerk, normalise_actions

RESULT_FILE = "smoothness.json"
BLOCK_OPTIONS = ("--workers", "--block")  # this command's own flags, not lerobot-eval's


class ChunkRecorder:
    """Called by ``rollout`` after every ``select_action`` (its ``predicted_latents_callback``): keeps each chunk the
    policy generated, (B, H, A) in normalised units, with the control step it was generated at."""

    def __init__(self):
        self.steps: list[int] = []
        self.chunks: list[torch.Tensor] = []
        self._step = 0
        self._last: torch.Tensor | None = None

    def __call__(self, policy) -> None:
        chunk = getattr(policy, "last_chunk", None)
        if chunk is not None and chunk is not self._last:
            self.steps.append(self._step)
            self.chunks.append(chunk.detach().to("cpu", torch.float64).clone())
            self._last = chunk
        self._step += 1

    def of_episode(self, row: int, last_step: int) -> tuple[torch.Tensor, torch.Tensor] | None:
        """The chunks of batch row ``row`` generated up to ``last_step``: (N, H, A) and their steps (N,)."""
        kept = [i for i, step in enumerate(self.steps) if step <= last_step]
        if not kept:
            return None
        return torch.stack([self.chunks[i][row] for i in kept]), torch.tensor([self.steps[i] for i in kept])


def action_statistics(postprocessor) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean, std) of the action in the checkpoint's statistics, read from its postprocessor's unnormaliser."""
    for step in postprocessor.steps:
        if isinstance(step, UnnormalizerProcessorStep) and ACTION in (step.stats or {}):
            stats = step.stats[ACTION]
            return torch.as_tensor(stats["mean"], dtype=torch.float64), torch.as_tensor(stats["std"], dtype=torch.float64)
    raise KeyError(f"The postprocessor has no `{ACTION}` statistics to normalise executed actions with.")


class ChoiceRecorder:
    """``rollout``'s render_callback on a memory task (called after the reset and after every step): each sub-env's
    scene (``memory_choices.CHOICES``), and after the reset what its episode must remember."""

    def __init__(self, task: str, seeds: list[int]):
        self.task, self.seeds = task, seeds
        self.scenes: list[list] | None = None
        self.targets: list[str] = []
        self.step_limit: int | None = None  # the episodes' step limit, as ``rollout`` reads it

    def __call__(self, env) -> None:
        scenes = env.call(CHOICES[self.task].scene)  # one per sub-env, synchronous or not
        if self.scenes is None:  # just reset with self.seeds
            self.scenes = [[] for _ in scenes]
            self.step_limit = env.call("_max_episode_steps")[0]
            self.targets = ([GOAL_NAMES[arm] for arm in env.get_attr("goal_arm")] if self.task == MAZE_TASK
                            else [TASKS[self.task].remembered(None, seed) for seed in self.seeds])
        for episode, scene in zip(self.scenes, scenes, strict=True):
            episode.append(scene)

    def of_episode(self, row: int, last_step: int, success: bool) -> dict:
        """The choice of batch row ``row``, whose episode ended at step ``last_step``, read from its scenes up to
        just before that step. The scene after it is not the episode's: LeRobot's synchronous vector envs reset a
        sub-env in the step that ends its episode (``AutoresetMode.SAME_STEP``), so it shows the next episode's
        start; the one step before the end is as close to the end as the env lets the recorder read. On an env that
        ends episodes at a wrong choice (the maze's wrong arm), an episode that ended before the step limit without
        success made a wrong one in that unread step (``UNSEEN_WRONG_CHOICE``); one that makes it exactly at the
        step limit is not told apart from one that ran out of steps."""
        reader, target = CHOICES[self.task], self.targets[row]
        chosen = reader.chosen(self.scenes[row][: last_step + 1])
        if reader.ends_on_wrong_choice and last_step + 1 < self.step_limit and not success:
            chosen = [*chosen, UNSEEN_WRONG_CHOICE]
        return {"must_choose": target, "chose": chosen, "choice": outcome(success, target, chosen)}


def memory_task(env_cfg) -> str | None:
    """The memory task an eval env config runs (its choices are read), or None."""
    task = MAZE_TASK if env_cfg.type == MAZE_TASK else getattr(env_cfg, "task", None)
    return task if env_cfg.type in ("chronos_aloha", MAZE_TASK) and task in CHOICES else None


def smoothness_from_rollout(
    rollout_data: dict, chunks: ChunkRecorder, action_mean: torch.Tensor, action_std: torch.Tensor,
    choices: ChoiceRecorder | None = None,
) -> list[dict]:
    """One dict per episode of a batched ``lerobot_eval.rollout``: success and sum of rewards as ``eval_policy``
    counts them, steps executed, mean absolute jerk of the executed actions and chunk-boundary jump of the
    generated chunks (``lerobot_chronos.smoothness``; None where undefined), and with ``choices`` its choice."""
    done = rollout_data["done"]  # (B, S), cumulative
    n_steps = done.shape[1]
    done_indices = torch.argmax(done.to(int), dim=1)  # (B,) the first done step
    # eval_policy's mask, which keeps one step past the first done one.
    mask = (torch.arange(n_steps) <= einops.repeat(done_indices + 1, "b -> b s", s=n_steps)).int()  # (B, S)
    successes = einops.reduce(rollout_data["success"] * mask, "b n -> b", "any")
    sum_rewards = einops.reduce(rollout_data["reward"] * mask, "b n -> b", "sum")
    episodes = []
    for row, last in enumerate(done_indices.tolist()):
        executed = normalise_actions(rollout_data[ACTION][row, : last + 1].double(), action_mean, action_std)  # (T, A)
        episode_chunks = chunks.of_episode(row, last)
        episodes.append({
            "success": bool(successes[row]),
            "sum_reward": float(sum_rewards[row]),
            "steps": last + 1,
            "mean_abs_jerk": mean_absolute_jerk(executed),
            "chunk_jump": None if episode_chunks is None else chunk_boundary_jump(*episode_chunks),
            **({} if choices is None else choices.of_episode(row, last, bool(successes[row]))),
        })
    return episodes


def evaluate(env, policy, env_preprocessor, env_postprocessor, preprocessor, postprocessor, n_episodes: int,
             start_seed: int | None, task: str | None = None) -> list[dict]:
    """``n_episodes`` episodes in batches of the vector env's size, seeded as ``lerobot_eval.eval_policy`` seeds
    them; each episode's dict from ``smoothness_from_rollout`` plus its index and seed; on memory task ``task``
    its choice too (read against the seed's scene)."""
    if task is not None and start_seed is None:
        raise ValueError(f"The choices of {task} are read against each episode's seed: give --seed.")
    mean, std = action_statistics(postprocessor)
    policy.eval()
    episodes = []
    for batch_ix in range(-(-n_episodes // env.num_envs)):
        seeds = None if start_seed is None else list(range(start_seed + batch_ix * env.num_envs,
                                                           start_seed + (batch_ix + 1) * env.num_envs))
        chunks, choices = ChunkRecorder(), None if task is None else ChoiceRecorder(task, seeds)
        data = rollout(env, policy, env_preprocessor, env_postprocessor, preprocessor, postprocessor, seeds=seeds,
                       render_callback=choices, predicted_latents_callback=chunks)
        for row, episode in enumerate(smoothness_from_rollout(data, chunks, mean, std, choices)):
            episodes.append({"episode_ix": len(episodes), "seed": None if seeds is None else seeds[row], **episode})
    return episodes[:n_episodes]


def _mean(values: list) -> float | None:
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def summary(episodes: list[dict]) -> dict:
    """Success rate (percent, as lerobot-eval's pc_success), the per-episode means of the two metrics, and on a
    memory task the count of each line of the choice analysis."""
    choices = Counter(e["choice"] for e in episodes if "choice" in e)
    return {
        "n_episodes": len(episodes),
        "pc_success": 100.0 * sum(e["success"] for e in episodes) / len(episodes),
        "mean_abs_jerk": _mean([e["mean_abs_jerk"] for e in episodes]),
        "chunk_jump": _mean([e["chunk_jump"] for e in episodes]),
        **({"choices": dict(sorted(choices.items()))} if choices else {}),
    }


@parser.wrap()
def evaluate_main(cfg: EvalPipelineConfig) -> dict:
    """``lerobot_eval.eval_main``'s set-up (seed, envs, policy, processors), then ``evaluate`` on every task."""
    set_seed(cfg.seed)
    envs = make_env(cfg.env, n_envs=cfg.eval.batch_size, use_async_envs=cfg.eval.use_async_envs,
                    trust_remote_code=cfg.trust_remote_code)
    policy = make_policy(cfg=cfg.policy, env_cfg=cfg.env, rename_map=cfg.rename_map)
    policy.eval()
    preprocessor_overrides = {
        "device_processor": {"device": str(policy.config.device)},
        "rename_observations_processor": {"rename_map": cfg.rename_map},
    }
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=cfg.policy, pretrained_path=cfg.policy.pretrained_path, preprocessor_overrides=preprocessor_overrides
    )
    env_preprocessor, env_postprocessor = make_env_pre_post_processors(env_cfg=cfg.env, policy_cfg=cfg.policy)
    episodes = []
    with torch.no_grad():
        for task_group, tasks in envs.items():
            for task_id, env in tasks.items():
                for episode in evaluate(env, policy, env_preprocessor, env_postprocessor, preprocessor, postprocessor,
                                        cfg.eval.n_episodes, cfg.seed, memory_task(cfg.env)):
                    episodes.append({"task_group": task_group, "task_id": task_id, **episode})
    close_envs(envs)
    result = {"command": " ".join(sys.argv), "units": "normalised actions (action mean/std), per control step",
              "overall": summary(episodes), "per_episode": episodes}
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / RESULT_FILE).write_text(json.dumps(result, indent=2))
    logging.info("Success and smoothness: %s (%s)", result["overall"], out / RESULT_FILE)
    return result


def merge_blocks(parts: list[dict]) -> dict:
    """One result from blocks (each ``{"checkpoint_sha256", "seeds", "result"}``, the result being the block's
    smoothness.json): episodes in seed order, numbered again, and their summary; refused as
    ``parallel_eval.check_blocks`` refuses (blocks of different checkpoints, or sharing a seed)."""
    fingerprint = check_blocks(parts)
    episodes = sorted((e for p in parts for e in p["result"]["per_episode"]), key=lambda e: e["seed"])
    episodes = [{**e, "episode_ix": i} for i, e in enumerate(episodes)]
    return {"units": parts[0]["result"]["units"], "overall": summary(episodes), "per_episode": episodes,
            "checkpoint_sha256": fingerprint,
            "blocks": [{"seeds": [p["seeds"][0], p["seeds"][-1]], "eval_s": p["eval_s"]} for p in parts]}


def evaluate_in_blocks(flags: list[str], workers: int, block: int) -> dict:
    """The evaluation of lerobot-eval ``flags`` in blocks of ``block`` seeds on ``workers`` processes (this command
    each), merged into ``<output_dir>/smoothness.json``."""
    parts = run_blocks([sys.executable, "-m", "benchmarks.smoothness"], RESULT_FILE, flags, workers, block)
    result = {"command": " ".join(sys.argv), **merge_blocks(parts), "workers": workers}
    (Path(flag_values(flags)["--output_dir"]) / RESULT_FILE).write_text(json.dumps(result, indent=2))
    logging.info("Success and smoothness: %s (%d blocks)", result["overall"], len(parts))
    return result


def block_options(argv: list[str]) -> tuple[dict[str, int] | None, list[str]]:
    """This command's ``--workers``/``--block`` (None if neither is given) and the lerobot-eval flags left."""
    given = {f.split("=", 1)[0]: f.split("=", 1)[1] for f in argv if f.split("=", 1)[0] in BLOCK_OPTIONS}
    flags = [f for f in argv if f.split("=", 1)[0] not in BLOCK_OPTIONS]
    if not given:
        return None, flags
    options = {"--workers": os.cpu_count(), "--block": 10, **given}
    try:
        return {name.lstrip("-"): int(value) for name, value in options.items()}, flags
    except ValueError:
        raise ValueError(f"--workers and --block are numbers of processes and of seeds; got {given}.") from None


@contextmanager
def _command_line(argv: list[str] | None):
    """LeRobot's parser and EvalPipelineConfig read the command line from sys.argv: give them ``argv``."""
    saved = sys.argv
    if argv is not None:
        sys.argv = [saved[0], *argv]
    try:
        yield
    finally:
        sys.argv = saved


def main(argv: list[str] | None = None) -> dict:
    try:
        options, flags = block_options(sys.argv[1:] if argv is None else argv)
    except ValueError as error:
        sys.exit(str(error))
    init_logging()
    if options is not None:
        try:
            return evaluate_in_blocks(flags, options["workers"], options["block"])
        except (ValueError, RuntimeError) as error:
            sys.exit(str(error))
    with _command_line(flags):
        register_third_party_plugins()
        return evaluate_main()


if __name__ == "__main__":
    main()
