"""A trained Chronos checkpoint through lerobot-eval on the state-only ALOHA env, and the vectorised
rollout keeping each env's SSM state, latent and action history apart."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from lerobot.envs.factory import make_env, make_env_pre_post_processors
from lerobot.policies.factory import make_pre_post_processors
from lerobot.scripts.lerobot_eval import rollout

from lerobot_chronos.modeling_chronos import ChronosPolicy
from lerobot_chronos.sim.env_configs import ChronosAlohaEnvConfig
from lerobot_chronos.sim.record import record_dataset
from tests.conftest import tiny_cli_flags

BIN = Path(sys.executable).parent
ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("aloha") / "transfer_cube"
    record_dataset("transfer_cube", root, num_episodes=2, progress=False)
    out = tmp_path_factory.mktemp("train") / "run"
    flags = [f for f in tiny_cli_flags() if not f.startswith("--policy.max_episode_length")]
    cmd = [str(BIN / "lerobot-train"), "--policy.type=chronos", "--dataset.repo_id=local/aloha_sim_transfer_cube_scripted",
           f"--dataset.root={root}", "--policy.push_to_hub=false", *flags, "--policy.max_episode_length=400",
           "--steps=4", "--batch_size=2", "--save_freq=4", "--num_workers=0", f"--output_dir={out}", "--wandb.enable=false"]
    result = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    return out / "checkpoints" / "last" / "pretrained_model"


def test_lerobot_eval_runs_a_batch_of_envs_and_reports_success(checkpoint, tmp_path):
    out = tmp_path / "eval"
    cmd = [str(BIN / "lerobot-eval"), f"--policy.path={checkpoint}", "--env.type=chronos_aloha",
           "--env.task=transfer_cube", "--env.episode_length=40", "--eval.n_episodes=2", "--eval.batch_size=2",
           "--env.visualization_height=120", "--env.visualization_width=160", f"--output_dir={out}", "--seed=7"]
    result = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    info = json.loads((out / "eval_info.json").read_text())
    assert 0.0 <= info["overall"]["pc_success"] <= 100.0
    assert info["overall"]["n_episodes"] == 2
    assert list((out / "videos").rglob("*.mp4")), "lerobot-eval wrote no rollout video"


def test_vectorised_rollout_keeps_each_env_state_apart(checkpoint):
    """Env A's actions do not depend on what runs beside it: the same seed in the same slot next to two
    different neighbours gives identical actions (the random draws of a slot repeat with the torch seed)."""
    policy = ChronosPolicy.from_pretrained(checkpoint)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    env_cfg = ChronosAlohaEnvConfig(task="transfer_cube", episode_length=25)
    env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy.config)
    envs = make_env(env_cfg, n_envs=2)
    env = next(iter(next(iter(envs.values())).values()))

    def actions(seeds: list[int]) -> torch.Tensor:
        torch.manual_seed(0)
        return rollout(env, policy, env_pre, env_post, pre, post, seeds=seeds)["action"]  # (2, T, A)

    beside_b, beside_c = actions([3, 11]), actions([3, 29])
    env.close()
    torch.testing.assert_close(beside_b[0], beside_c[0], rtol=0, atol=0)
    assert not torch.equal(beside_b[1], beside_c[1])  # the neighbours themselves did differ


def test_parallel_blocks_merge_to_the_same_episodes_as_one_process(checkpoint, tmp_path):
    """lerobot-chronos-eval-parallel, 4 episodes in blocks of 2: on 2 workers and on 1 the merged seeds, rewards and
    successes are equal, each block is what lerobot-eval gives for its seeds alone, and a rerun reuses the blocks."""
    flags = [f"--policy.path={checkpoint}", "--env.type=chronos_aloha", "--env.task=transfer_cube",
             "--env.episode_length=20", "--env.visualization_height=120", "--env.visualization_width=160",
             "--eval.n_episodes=4", "--seed=7"]
    merged = {}
    for workers in (2, 1):
        out = tmp_path / f"workers{workers}"
        cmd = [str(BIN / "lerobot-chronos-eval-parallel"), f"--workers={workers}", "--block=2", "--", *flags,
               f"--output_dir={out}"]
        result = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=600)
        assert result.returncode == 0, result.stderr[-4000:]
        merged[workers] = json.loads((out / "eval_info.json").read_text())
    assert merged[2]["per_task"] == merged[1]["per_task"] and merged[2]["overall"]["n_episodes"] == 4
    metrics = merged[2]["per_task"][0]["metrics"]
    assert metrics["seeds"] == [7, 8, 9, 10] and all(len(metrics[k]) == 4 for k in ("sum_rewards", "successes"))
    assert merged[2]["overall"]["pc_success"] == 25 * sum(metrics["successes"])

    alone = tmp_path / "alone"  # the second block, seeds 9 and 10, as one plain lerobot-eval
    cmd = [str(BIN / "lerobot-eval"), *flags[:-2], "--eval.n_episodes=2", "--eval.batch_size=2", "--seed=9",
           f"--output_dir={alone}"]
    result = subprocess.run(cmd, capture_output=True, text=True, env={"OMP_NUM_THREADS": "1", **ENV}, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    plain = json.loads((alone / "eval_info.json").read_text())["per_task"][0]["metrics"]
    assert plain["sum_rewards"] == metrics["sum_rewards"][2:] and plain["successes"] == metrics["successes"][2:]

    record = tmp_path / "workers2" / "blocks" / "7-8" / "block.json"
    written = record.stat().st_mtime_ns
    cmd = [str(BIN / "lerobot-chronos-eval-parallel"), "--workers=2", "--block=2", "--", *flags,
           f"--output_dir={tmp_path / 'workers2'}"]
    assert subprocess.run(cmd, capture_output=True, env=ENV, timeout=600).returncode == 0
    assert record.stat().st_mtime_ns == written  # reused, not evaluated again


def test_smoothness_in_parallel_blocks_merges_to_its_blocks_run_alone(checkpoint, tmp_path):
    """benchmarks.smoothness --workers --block, 4 episodes in blocks of 2: on 2 workers and on 1 the merged episodes
    (seeds, successes, rewards, jerk, chunk jump) are equal and in seed order, and the second block is what
    benchmarks.smoothness gives for its two seeds alone."""
    flags = [f"--policy.path={checkpoint}", "--env.type=chronos_aloha", "--env.task=transfer_cube",
             "--env.episode_length=20", "--eval.n_episodes=4", "--seed=7"]
    episodes = {}
    for workers in (2, 1):
        out = tmp_path / f"workers{workers}"
        cmd = [sys.executable, "-m", "benchmarks.smoothness", f"--workers={workers}", "--block=2", *flags,
               f"--output_dir={out}"]
        result = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=600)
        assert result.returncode == 0, result.stderr[-4000:]
        merged = json.loads((out / "smoothness.json").read_text())
        episodes[workers] = merged["per_episode"]
        assert merged["overall"]["n_episodes"] == 4 and [b["seeds"] for b in merged["blocks"]] == [[7, 8], [9, 10]]
    assert episodes[2] == episodes[1]
    assert [e["seed"] for e in episodes[2]] == [7, 8, 9, 10] and [e["episode_ix"] for e in episodes[2]] == [0, 1, 2, 3]

    alone = tmp_path / "alone"
    cmd = [sys.executable, "-m", "benchmarks.smoothness", *flags[:-2], "--eval.n_episodes=2", "--eval.batch_size=2",
           "--seed=9", f"--output_dir={alone}"]
    result = subprocess.run(cmd, capture_output=True, text=True, env={"OMP_NUM_THREADS": "1", **ENV}, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    plain = json.loads((alone / "smoothness.json").read_text())["per_episode"]
    keys = ("seed", "success", "sum_reward", "steps", "mean_abs_jerk", "chunk_jump")
    assert [[e[k] for k in keys] for e in plain] == [[e[k] for k in keys] for e in episodes[2][2:]]
