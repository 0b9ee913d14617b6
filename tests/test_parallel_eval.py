"""Merging lerobot-eval blocks (parallel_eval.py): seed order, LeRobot's aggregates, refusals. The processes
themselves run in tests/test_eval_chronos.py."""

import pytest

from lerobot_chronos.parallel_eval import blocks, evaluate, merge_blocks


def _block(seeds, successes, fingerprint="a" * 64):
    rewards = [float(10 * s) for s in seeds]
    return {"checkpoint_sha256": fingerprint, "seeds": seeds,
            "result": {"per_task": [{"metrics": {"sum_rewards": rewards, "max_rewards": [r / 10 for r in rewards],
                                                 "successes": successes}}]}}


def test_blocks_cover_the_seeds_once_in_consecutive_runs():
    assert blocks(1000, 25, 10) == [(1000, 10), (1010, 10), (1020, 5)]
    assert blocks(7, 2, 10) == [(7, 2)]


def test_blocks_merge_in_seed_order_whatever_order_they_finish():
    first, second = _block([5, 6], [True, False]), _block([7, 8, 9], [False, False, True])
    merged = merge_blocks([second, first])
    metrics = merged["per_task"][0]["metrics"]
    assert metrics["seeds"] == [5, 6, 7, 8, 9] and metrics["successes"] == [True, False, False, False, True]
    assert metrics["sum_rewards"] == [50.0, 60.0, 70.0, 80.0, 90.0]
    assert merged["overall"] == {"avg_sum_reward": 70.0, "avg_max_reward": 7.0, "pc_success": 40.0, "n_episodes": 5}
    assert merge_blocks([first, second])["per_task"] == merged["per_task"]


def test_blocks_of_different_checkpoints_are_refused():
    with pytest.raises(ValueError, match="disagree on the checkpoint"):
        merge_blocks([_block([5], [True]), _block([6], [True], fingerprint="b" * 64)])


def test_blocks_that_overlap_in_seeds_are_refused():
    with pytest.raises(ValueError, match=r"overlap in seeds \[6\]"):
        merge_blocks([_block([5, 6], [True, True]), _block([6, 7], [True, False])])


@pytest.mark.parametrize(
    "flags, workers, message",
    [
        (["--policy.path=x", "--eval.n_episodes=4", "--seed=0"], 1, "needs lerobot-eval's --output_dir"),
        (["--policy.path=x", "--eval.n_episodes=4", "--seed=0", "--output_dir=o", "--env.type"], 1, "--name=value"),
        (["--policy.path=x", "--eval.n_episodes=0", "--seed=0", "--output_dir=o"], 1, "must be positive"),
        (["--policy.path=x", "--eval.n_episodes=4", "--seed=0", "--output_dir=o"], 0, "must be positive"),
        (["--policy.path=/nonexistent", "--eval.n_episodes=4", "--seed=0", "--output_dir=o"], 1, "has no config.json"),
    ],
)
def test_bad_flags_are_refused_before_anything_runs(flags, workers, message):
    with pytest.raises(ValueError, match=message):
        evaluate(flags, workers=workers, block=2)
