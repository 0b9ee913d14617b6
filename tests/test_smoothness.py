"""Tests for lerobot_chronos.smoothness against closed forms, and for benchmarks.smoothness's reduction of a
batched rollout (episode ends, success as lerobot-eval counts it, the chunks of each episode)."""

import pytest
import torch
from lerobot.configs.types import FeatureType, NormalizationMode, PolicyFeature
from lerobot.processor import PolicyProcessorPipeline, UnnormalizerProcessorStep
from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
from lerobot.utils.constants import ACTION

from benchmarks.smoothness import ChunkRecorder, action_statistics, smoothness_from_rollout, summary
from lerobot_chronos.smoothness import chunk_boundary_jump, mean_absolute_jerk, normalise_actions

F64 = torch.float64


def test_jerk_of_polynomials():
    t = torch.arange(20, dtype=F64)[:, None]  # (T, 1)
    quadratic = 2.0 + 3.0 * t - 0.5 * t**2
    assert mean_absolute_jerk(torch.cat([quadratic, -quadratic], dim=1)) == pytest.approx(0.0, abs=1e-9)
    cubic = torch.cat([0.1 * t**3, -0.3 * t**3 + t**2], dim=1)  # third differences 0.6 and -1.8
    assert mean_absolute_jerk(cubic) == pytest.approx((0.6 + 1.8) / 2, abs=1e-9)
    assert mean_absolute_jerk(cubic[:3]) is None
    with pytest.raises(ValueError, match=r"actions must have shape \(T, A\)"):
        mean_absolute_jerk(cubic[:, 0])


def test_chunk_jump_is_the_change_of_plan_for_the_same_step():
    """Chunk i, generated at step t_i, plans f(t_i + j) + offset_i: consecutive chunks disagree by the change of
    offset, whatever the gap k < H between them."""
    horizon, steps = 4, torch.tensor([0, 1, 2, 5, 8, 20])  # gaps 1, 1, 3, 3 and 12 (no overlap)
    offsets = torch.tensor([0.0, 0.5, 0.5, -1.0, 1.0, 7.0], dtype=F64)
    plan = lambda t: torch.stack([torch.sin(t), t**2], dim=-1)  # noqa: E731  (..., A = 2)
    chunks = torch.stack([plan(s + torch.arange(horizon, dtype=F64)) + o for s, o in zip(steps, offsets)])
    assert chunk_boundary_jump(chunks, steps) == pytest.approx((0.5 + 0.0 + 1.5 + 2.0) / 4, abs=1e-12)
    assert chunk_boundary_jump(chunks - offsets[:, None, None], steps) == pytest.approx(0.0, abs=1e-12)
    assert chunk_boundary_jump(chunks[4:], steps[4:]) is None  # 12 steps apart share no step
    with pytest.raises(ValueError, match="steps must increase"):
        chunk_boundary_jump(chunks[:2], torch.tensor([3, 3]))


def _unnormaliser(mean, std) -> UnnormalizerProcessorStep:
    return UnnormalizerProcessorStep(
        features={ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(2,))},
        norm_map={FeatureType.ACTION: NormalizationMode.MEAN_STD},
        stats={ACTION: {"mean": mean, "std": std}},
    )


def test_normalisation_inverts_lerobots_unnormaliser_with_the_checkpoints_statistics():
    mean, std = torch.tensor([1.0, -2.0]), torch.tensor([0.5, 3.0])
    step = _unnormaliser(mean, std)
    normalised = torch.randn(5, 2, generator=torch.Generator().manual_seed(0))
    raw = transition_to_policy_action(step(policy_action_to_transition(normalised)))
    read_mean, read_std = action_statistics(PolicyProcessorPipeline(steps=[step]))
    torch.testing.assert_close(normalise_actions(raw.double(), read_mean, read_std), normalised.double())
    with pytest.raises(KeyError, match="no `action` statistics"):
        action_statistics(PolicyProcessorPipeline(steps=[]))


class _Policy:
    last_chunk = None


def test_rollout_is_cut_at_each_episodes_end_and_counted_as_lerobot_eval_counts():
    """Two envs: env 0 succeeds and ends at step 5, env 1 runs all 8 steps; a chunk every other step."""
    policy, recorder = _Policy(), ChunkRecorder()
    chunks = torch.arange(4 * 2 * 3 * 2, dtype=torch.float32).view(4, 2, 3, 2)  # 4 chunks of (B=2, H=3, A=2)
    for step in range(8):
        if step % 2 == 0:
            policy.last_chunk = chunks[step // 2]
        recorder(policy)
    t = torch.arange(8, dtype=torch.float32)
    actions = torch.stack([torch.stack([t**3, t], dim=-1), torch.stack([t**2, t], dim=-1)])  # (2, 8, 2)
    done = torch.tensor([[False] * 5 + [True] * 3, [False] * 7 + [True]])
    success = torch.zeros(2, 8, dtype=torch.bool)
    success[0, 5] = True
    data = {ACTION: actions * 2.0 + 1.0, "done": done, "success": success, "reward": success.float()}
    episodes = smoothness_from_rollout(data, recorder, torch.tensor([1.0, 1.0], dtype=F64), torch.tensor([2.0, 2.0], dtype=F64))
    assert [e["steps"] for e in episodes] == [6, 8]
    assert [e["success"] for e in episodes] == [True, False] and [e["sum_reward"] for e in episodes] == [1.0, 0.0]
    assert episodes[0]["mean_abs_jerk"] == pytest.approx(6.0 / 2, rel=1e-6)  # (jerk of t^3 + jerk of t) / 2 dims
    assert episodes[1]["mean_abs_jerk"] == pytest.approx(0.0, abs=1e-6)
    # env 0 kept the chunks of steps 0, 2 and 4; consecutive chunks differ by 12 everywhere (the arange layout).
    assert recorder.of_episode(0, 5)[1].tolist() == [0, 2, 4]
    assert episodes[0]["chunk_jump"] == pytest.approx(abs(12.0 - 4.0), abs=1e-9)  # c'_0 - c_2 = 12 - 2 * 2 * 2
    assert summary(episodes) == {"n_episodes": 2, "pc_success": 50.0,
                                 "mean_abs_jerk": pytest.approx(1.5, rel=1e-6), "chunk_jump": pytest.approx(8.0)}


def test_choice_recorder_reads_each_sub_envs_scene_and_what_its_episode_remembers():
    """On a vector env of two put_back envs and of two maze envs: the scenes after the reset and after each step
    are the object poses the env observes (the ball's arm in the maze), the targets those of the seeds, and an
    episode cut before the block reached the middle pad has made no choice."""
    import gymnasium as gym
    import numpy as np

    from benchmarks.rollouts import TASKS
    from benchmarks.smoothness import ChoiceRecorder, memory_task
    from lerobot_chronos.sim.env_configs import GYM_ID, HIDDEN_GOAL_MAZE_GYM_ID, ChronosAlohaEnvConfig, HiddenGoalMazeEnvConfig
    from lerobot_chronos.sim.hidden_goal_maze.env import GOAL_NAMES, goal_index

    env = gym.vector.SyncVectorEnv([lambda: gym.make(GYM_ID, task="put_back")] * 2)
    recorder = ChoiceRecorder("put_back", [3, 4])
    observation, _ = env.reset(seed=[3, 4])
    recorder(env)
    observed = [observation["environment_state"]]
    for _ in range(2):
        observation, *_ = env.step(observation["agent_pos"].astype(np.float32))  # hold the arms still
        recorder(env)
        observed.append(observation["environment_state"])
    env.close()
    assert recorder.targets == [TASKS["put_back"].remembered(None, 3), TASKS["put_back"].remembered(None, 4)]
    for row in range(2):
        np.testing.assert_array_equal(np.stack(recorder.scenes[row]), np.stack([o[row] for o in observed]))
    assert recorder.of_episode(1, 1, False) == {"must_choose": recorder.targets[1], "chose": [],
                                                "choice": "no choice made"}
    maze = gym.vector.SyncVectorEnv([lambda: gym.make(HIDDEN_GOAL_MAZE_GYM_ID)] * 2)
    recorder = ChoiceRecorder("hidden_goal_maze", [5, 6])
    maze.reset(seed=[5, 6])
    recorder(maze)
    maze.close()
    assert recorder.targets == [GOAL_NAMES[goal_index(5)], GOAL_NAMES[goal_index(6)]] and recorder.scenes == [[None], [None]]
    assert memory_task(ChronosAlohaEnvConfig(task="put_back_long")) == "put_back_long"
    assert memory_task(ChronosAlohaEnvConfig(task="insertion")) is None
    assert memory_task(HiddenGoalMazeEnvConfig()) == "hidden_goal_maze"


def test_a_choice_is_read_from_its_own_episode_not_from_the_scene_the_autoreset_starts():
    """LeRobot's synchronous vector envs reset a sub-env in the step that ends its episode (SAME_STEP), so the scene
    recorded after that step is the next episode's start. An episode whose block rests on the middle pad at its end
    has made no choice, though the scene after its last step shows a block on a pad of origin."""
    import gymnasium as gym
    import numpy as np

    from benchmarks.smoothness import ChoiceRecorder
    from lerobot_chronos.sim.env_configs import GYM_ID, ChronosAlohaEnvConfig
    from lerobot_chronos.sim.memory_tasks import PUT_BACK_PADS, nearest_pad

    lerobot_env = next(iter(ChronosAlohaEnvConfig(task="put_back").create_envs(n_envs=1)["chronos_aloha"].values()))
    assert lerobot_env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    lerobot_env.close()
    env = gym.vector.SyncVectorEnv([lambda: gym.make(GYM_ID, task="put_back", max_episode_steps=3)],
                                   autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    recorder = ChoiceRecorder("put_back", [3])
    observation, _ = env.reset(seed=[3])
    recorder(env)
    for last_step in range(3):
        observation, _, terminated, truncated, _ = env.step(observation["agent_pos"].astype(np.float32))
        recorder(env)
    env.close()
    assert truncated[0] and not terminated[0]
    after_end = recorder.scenes[0][last_step + 1]
    assert nearest_pad(after_end[:2], PUT_BACK_PADS) != "middle"  # the next episode's block, on a pad of origin
    for scene in recorder.scenes[0][1 : last_step + 1]:  # this episode's block moved to the middle pad and left there
        scene[:2] = PUT_BACK_PADS["middle"][:2]
    assert recorder.of_episode(0, last_step, False)["choice"] == "no choice made"


def test_a_maze_episode_ended_by_a_wrong_arm_is_a_wrong_choice_though_the_autoreset_hides_that_arm():
    """The maze ends an episode in the step the ball enters a wrong arm, and the autoreset replaces that step's
    scene with the next episode's start: no recorded scene shows the arm. Pushed straight up into the up arm
    (seed 5's goal is right), the episode still reads as a wrong choice, from the recorder and through the rollout
    dict that ``smoothness_from_rollout`` reads; a run out of steps without an arm is no choice."""
    import gymnasium as gym
    import numpy as np

    from benchmarks.memory_choices import UNSEEN_WRONG_CHOICE
    from benchmarks.smoothness import ChoiceRecorder
    from lerobot_chronos.sim.env_configs import HIDDEN_GOAL_MAZE_GYM_ID

    env = gym.vector.SyncVectorEnv([lambda: gym.make(HIDDEN_GOAL_MAZE_GYM_ID)],
                                   autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    recorder = ChoiceRecorder("hidden_goal_maze", [5])
    env.reset(seed=[5])
    recorder(env)
    assert recorder.targets == ["right"] and recorder.step_limit == 250
    for last_step in range(250):
        _, _, terminated, truncated, _ = env.step(np.array([[0.0, 1.0]], dtype=np.float32))
        recorder(env)
        if terminated[0] or truncated[0]:
            break
    env.close()
    assert terminated[0] and last_step + 1 < 250
    assert set(recorder.scenes[0]) == {None}  # the up arm was entered in the step whose scene the reset replaced
    assert recorder.of_episode(0, last_step, False) == {"must_choose": "right", "chose": [UNSEEN_WRONG_CHOICE],
                                                        "choice": "wrong choice"}
    n = last_step + 1
    done = torch.tensor([[False] * last_step + [True]])
    data = {ACTION: torch.zeros(1, n, 2), "done": done, "success": torch.zeros(1, n, dtype=torch.bool),
            "reward": torch.zeros(1, n)}
    episode, = smoothness_from_rollout(data, ChunkRecorder(), torch.zeros(2, dtype=F64), torch.ones(2, dtype=F64),
                                       recorder)
    assert episode["steps"] == n and episode["choice"] == "wrong choice"
    recorder.scenes[0] += [None] * (250 - len(recorder.scenes[0]))
    assert recorder.of_episode(0, 249, False)["choice"] == "no choice made"  # ran out of steps outside the arms


def test_smoothness_blocks_merge_in_seed_order_with_their_choices():
    """benchmarks.smoothness's blocks: merged in seed order whatever order they finish, numbered again, the choice
    lines counted over all of them; blocks of two checkpoints or sharing a seed are refused; --workers/--block are
    this command's, every other flag is lerobot-eval's."""
    from benchmarks.smoothness import block_options, merge_blocks

    def block(seeds, choices, fingerprint="a" * 64):
        episodes = [{"episode_ix": i, "seed": s, "success": c == "success", "sum_reward": float(s), "steps": 10,
                     "mean_abs_jerk": float(s), "chunk_jump": None, "choice": c}
                    for i, (s, c) in enumerate(zip(seeds, choices, strict=True))]
        return {"checkpoint_sha256": fingerprint, "seeds": seeds, "eval_s": 1.0,
                "result": {"units": "u", "per_episode": episodes}}

    late, early = block([12, 13], ["success", "wrong choice"]), block([10, 11], ["success", "success"])
    merged = merge_blocks([late, early])
    assert [e["seed"] for e in merged["per_episode"]] == [10, 11, 12, 13]
    assert [e["episode_ix"] for e in merged["per_episode"]] == [0, 1, 2, 3]
    assert merged["overall"]["pc_success"] == 75.0 and merged["overall"]["mean_abs_jerk"] == pytest.approx(11.5)
    assert merged["overall"]["choices"] == {"success": 3, "wrong choice": 1}
    assert merged["per_episode"] == merge_blocks([early, late])["per_episode"]
    with pytest.raises(ValueError, match="disagree on the checkpoint"):
        merge_blocks([early, block([12], ["success"], fingerprint="b" * 64)])
    with pytest.raises(ValueError, match=r"overlap in seeds \[11\]"):
        merge_blocks([early, block([11, 12], ["success", "success"])])

    assert block_options(["--seed=3", "--policy.path=p"]) == (None, ["--seed=3", "--policy.path=p"])
    options, flags = block_options(["--workers=2", "--seed=3"])
    assert options == {"workers": 2, "block": 10} and flags == ["--seed=3"]
    with pytest.raises(ValueError, match="numbers of processes"):
        block_options(["--block=ten"])
