"""Memory-dependent tasks: aliasing by construction, expert success, rewards, recording, env configs.

For each task, two moments from different histories have observations that match to tolerance
while the expert's next actions differ (the paper's observation aliasing), and the expert
succeeds. Success rates over many seeds are measured outside the tests (stated in the docstrings
of ``memory_tasks`` and ``hidden_goal_maze``); here one or two seeds per task keep the file at seconds.
"""

import importlib.util
import warnings
from dataclasses import dataclass
from pathlib import Path

import draccus
import gymnasium as gym
import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset
from lerobot.envs.configs import EnvConfig
from lerobot.envs.factory import make_env
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from lerobot_chronos.sim import aloha_scripted, env_configs, memory_tasks, record
from lerobot_chronos.sim.aloha_tasks import TASKS, get_task
from lerobot_chronos.sim.env_configs import GYM_ID, ChronosAlohaEnvConfig, ChronosMazeEnvConfig, HiddenGoalMazeEnvConfig
from lerobot_chronos.sim.hidden_goal_maze import env as hidden_goal_maze
from lerobot_chronos.sim.hidden_goal_maze import record as hidden_goal_maze_record
from lerobot_chronos.sim.hidden_goal_maze.expert import expert_episode
from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.feature_cache import build_feature_cache, cache_repo_id
from lerobot_chronos.sim.memory_tasks import (
    PUT_BACK,
    PUT_BACK_LONG,
    PUT_BACK_PADS,
    SWAP,
    SWAP_PADS,
    home_frames,
    with_variant,
)

SEED = 0
SWAP_JOINTS_ATOL = 1e-4  # rad; the arms at home at the aliased moments differ by about 2e-6
SWAP_POSES_ATOL = 0.005  # m / quaternion; the blocks land within 3 mm of where they would have started
ACTION_GAP = 0.3  # rad; the expert's next moves differ by about 0.6
MEM_WINDOW_FRAMES = 6  # LeRobot's MEM option: 6 frames one second (50 steps) apart


def _observation(replay: aloha_scripted.Replay, frame: int) -> np.ndarray:
    return np.concatenate([replay.states[frame], replay.env_states[frame]])


@pytest.fixture(scope="module")
def put_back_episodes():
    """Seed 0 from each origin pad: the same offset on its pad, different histories."""
    mocap_env, joint_env = aloha_scripted.mocap_environment(PUT_BACK), aloha_scripted.joint_environment(PUT_BACK)
    return [
        aloha_scripted.scripted_episode(with_variant(PUT_BACK, origin), SEED, mocap_env, joint_env)
        for origin in range(3)
    ]


@pytest.fixture(scope="module")
def put_back_long_episodes():
    """put_back_long's seed 0 from each origin pad."""
    mocap_env = aloha_scripted.mocap_environment(PUT_BACK_LONG)
    joint_env = aloha_scripted.joint_environment(PUT_BACK_LONG)
    return [
        aloha_scripted.scripted_episode(with_variant(PUT_BACK_LONG, origin), SEED, mocap_env, joint_env)
        for origin in range(3)
    ]


@pytest.fixture(scope="module")
def swap_episodes():
    """Seed 0 in both layouts (red on pad 0 / on pad 1), same offsets."""
    mocap_env, joint_env = aloha_scripted.mocap_environment(SWAP), aloha_scripted.joint_environment(SWAP)
    return [
        aloha_scripted.scripted_episode(with_variant(SWAP, layout), SEED, mocap_env, joint_env) for layout in range(2)
    ]


def test_tasks_are_registered_with_the_recorder_and_env_config():
    assert get_task("put_back") is PUT_BACK and get_task("swap") is SWAP
    assert list(TASKS) == ["transfer_cube", "insertion", "put_back", "put_back_long", "swap"]
    assert "put_back" in record.build_parser().parse_args(["--task", "put_back", "--root", "x"]).task
    for task, dim in ((PUT_BACK, 7), (PUT_BACK_LONG, 7), (SWAP, 14)):
        cfg = ChronosAlohaEnvConfig(task=task.name)
        assert cfg.features["environment_state"].shape == (dim,)
        assert env_configs.ALOHA_GYM_IDS[task.name] in gym.registry
    assert (PUT_BACK.episode_length, SWAP.episode_length) == (390, 630)
    assert get_task("put_back_long") is PUT_BACK_LONG and PUT_BACK_LONG.episode_length == 570


def test_scenes_match_the_pad_constants():
    for task, pads, blocks in ((PUT_BACK, PUT_BACK_PADS, ["block"]), (SWAP, SWAP_PADS, ["red_block", "blue_block"])):
        for scene in (task.joint_scene, task.mocap_scene):
            physics = aloha_scripted.load_physics(scene, task.asset_dirs)
            for name, xy in pads.items():
                np.testing.assert_allclose(physics.named.model.geom_pos[memory_tasks.pad_geom(name)][:2], xy)
            free_joints = range(16, 16 + len(blocks))  # after the arms' 16 joints
            assert [physics.model.id2name(physics.model.jnt_bodyid[j], "body") for j in free_joints] == blocks


def _sensor_tolerance(task, blocks: int = 1) -> np.ndarray:
    """Put-back observations (joints, each block's pose) equal to the sensors' resolution; a block's place to 2 mm."""
    sensors = task.sensor_resolution
    block = np.r_[np.full(3, 2 * sensors.position), np.full(4, sensors.orientation)]
    return np.r_[np.full(14, sensors.state), np.tile(block, blocks)]


def test_put_back_is_memory_dependent_and_the_expert_succeeds(put_back_episodes):
    """After the first move and the rest at home, the three origins look the same; the next moves differ."""
    assert all(episode.success for episode in put_back_episodes)
    frame = home_frames("put_back")[0]
    observations = [_observation(episode.replay, frame) for episode in put_back_episodes]
    # Equal to the sensors' resolution: joints and tilt to one step, the block's place to the
    # expert's placement precision (2 mm). At the simulator's precision the tilt and height told
    # the origins apart (see PUT_BACK_SENSORS).
    tolerance = _sensor_tolerance(PUT_BACK)
    for other in observations[1:]:
        assert (np.abs(other - observations[0]) <= tolerance + 1e-9).all()
    # Not trivially: the observation holds the block on the middle pad, the arm at home.
    offset = put_back_episodes[0].replay.env_states[0][:2] - PUT_BACK_PADS["origin_0"]
    np.testing.assert_allclose(observations[0][14:16], PUT_BACK_PADS["middle"] + offset, atol=0.003)
    next_move = slice(frame + 1, frame + 1 + memory_tasks.MOVE.total)
    actions = [episode.replay.actions[next_move] for episode in put_back_episodes]
    for i in range(3):
        for j in range(i + 1, 3):
            assert np.abs(actions[i] - actions[j]).max() > ACTION_GAP
    # And the block ends where it started.
    for episode in put_back_episodes:
        np.testing.assert_allclose(episode.replay.env_states[-1][:2], episode.replay.env_states[0][:2], atol=0.005)


def _aliased_stretch(episodes) -> tuple[np.ndarray, int]:
    """(whether the origins' observations agree at each frame, the end of the longest stretch of frames where they
    agree and the expert's actions differ by at most 0.01 rad: the first frame after it)."""
    observations = [np.concatenate([e.replay.states, e.replay.env_states], axis=1) for e in episodes]
    tolerance = _sensor_tolerance(PUT_BACK)
    same = np.all([(np.abs(o - observations[0]) <= tolerance + 1e-9).all(axis=1) for o in observations[1:]], axis=0)
    actions = [e.replay.actions for e in episodes]
    differ = np.max([np.abs(a - actions[0]).max(axis=1) for a in actions[1:]], axis=0) > 0.01
    aliased = np.r_[False, same & ~differ, False]
    edges = np.flatnonzero(np.diff(aliased.astype(int)))  # starts and ends of the runs of aliased frames
    starts, ends = edges[::2], edges[1::2]
    return same, int(ends[np.argmax(ends - starts)])


def test_put_back_long_hides_the_origin_from_a_window_of_past_frames(put_back_episodes, put_back_long_episodes):
    """eq. window_policy: at the last frame where the origins still look alike (the second move, which depends on the
    origin, follows), LeRobot's MEM window (6 frames 50 steps apart) holds only frames that agree across origins in
    put_back_long, and a frame that tells them apart in put_back. Both experts succeed, and put_back_long is
    put_back until the end of put_back's rest."""
    assert all(episode.success for episode in put_back_long_episodes)
    stride = ChronosConfig().history_window_stride
    span = (MEM_WINDOW_FRAMES - 1) * stride
    same, end = _aliased_stretch(put_back_long_episodes)
    last = end - 1
    assert (last, last - span) == (473, 223)  # the numbers quoted in memory_tasks
    assert same[last - span : last + 1].all()
    assert not same[: memory_tasks.FIRST_APPROACH + memory_tasks.MOVE.total].all()  # the cue: frames that differ
    short_same, short_end = _aliased_stretch(put_back_episodes)
    short_window = range(short_end - 1 - span, short_end, stride)
    assert short_end - 1 == 293 and short_window[0] == 43 and not short_same[list(short_window)].all()
    rest_end = home_frames("put_back")[0]
    for short, long in zip(put_back_episodes, put_back_long_episodes, strict=True):
        np.testing.assert_array_equal(short.replay.actions[: rest_end + 1], long.replay.actions[: rest_end + 1])
        np.testing.assert_array_equal(short.replay.qpos[: rest_end + 1], long.replay.qpos[: rest_end + 1])


def test_put_back_observes_at_the_sensor_resolution(put_back_episodes):
    """Observed values lie on the sensors' grid, within half a step of the simulator's."""
    sensors = PUT_BACK.sensor_resolution
    replay = put_back_episodes[0].replay
    pose_steps = sensors.pose_steps()
    for values, steps in ((replay.states, sensors.state), (replay.env_states, pose_steps)):
        np.testing.assert_allclose(values / steps, np.round(values / steps), atol=1e-6)
    exact = replay.exact_object_poses
    assert (np.abs(replay.env_states - exact) <= pose_steps / 2 + 1e-12).all()
    assert not np.array_equal(replay.env_states, exact)


def test_swap_is_memory_dependent_and_the_expert_succeeds(swap_episodes):
    """Layout A after its first move is layout B after its second: the expert moves blue in A, red in B."""
    a, b = swap_episodes
    assert a.success and b.success
    frames = home_frames("swap")
    obs_a, obs_b = _observation(a.replay, frames[0]), _observation(b.replay, frames[1])
    np.testing.assert_allclose(obs_a[:14], obs_b[:14], atol=SWAP_JOINTS_ATOL)
    np.testing.assert_allclose(obs_a[14:], obs_b[14:], atol=SWAP_POSES_ATOL)
    red_offset = a.replay.env_states[0][:2] - SWAP_PADS["pad_0"]
    np.testing.assert_allclose(obs_a[14:16], SWAP_PADS["buffer"] + red_offset, atol=0.003)  # red on the buffer
    gap = np.abs(a.replay.actions[frames[0] + 1 : frames[0] + 60] - b.replay.actions[frames[1] + 1 : frames[1] + 60])
    assert gap.max() > ACTION_GAP


def test_swap_shows_its_cue_inside_a_window_of_past_frames(swap_episodes):
    """eq. window_policy on swap: going back from the aliased moments (layout A after its first move, B after its
    second), the two histories' observations agree to put-back's sensor resolution for 91 steps only, fewer than
    LeRobot's MEM window (6 frames 50 steps apart) spans: the window sees the last move, as in put_back."""
    a, b = swap_episodes
    tolerance = _sensor_tolerance(PUT_BACK, blocks=2)
    obs_a, obs_b = (np.concatenate([e.replay.states, e.replay.env_states], axis=1) for e in (a, b))
    frame_a, frame_b = home_frames("swap")[:2]
    agree = 0
    while (np.abs(obs_a[frame_a - agree] - obs_b[frame_b - agree]) <= tolerance + 1e-9).all():
        agree += 1
    assert agree == 91  # the number quoted in README's camera memory table
    assert agree < (MEM_WINDOW_FRAMES - 1) * ChronosConfig().history_window_stride


@pytest.fixture(scope="module")
def sampled_episodes():
    """Seed 1 of each task, its scene drawn by the task's own sampler (as the recorder and the env do)."""
    return {task.name: aloha_scripted.scripted_episode(task, 1) for task in (PUT_BACK, SWAP)}


def test_expert_succeeds_from_sampled_scenes(sampled_episodes):
    assert all(episode.success for episode in sampled_episodes.values())


def test_put_back_reward_locks_after_a_wrong_pad():
    env = aloha_scripted.joint_environment(PUT_BACK)
    poses = memory_tasks.put_back_poses(0, origin=1)
    env.task.set_object_poses(poses)
    env.reset()
    reward = PUT_BACK.make_reward(poses)
    physics = env.physics

    def put(xy, z=memory_tasks.BLOCK_HALF_SIZE):
        physics.data.qpos[16:19] = [xy[0], xy[1], z]
        physics.forward()
        return reward(physics)

    assert put(PUT_BACK_PADS["origin_1"]) == 0
    assert put(PUT_BACK_PADS["origin_1"], z=0.1) == 1  # lifted
    assert put(PUT_BACK_PADS["middle"]) == 2
    assert put(PUT_BACK_PADS["middle"], z=0.1) == 3
    assert put(PUT_BACK_PADS["origin_2"]) == 3  # a wrong pad: locked
    assert put(PUT_BACK_PADS["origin_1"]) == 3
    fresh = PUT_BACK.make_reward(poses)  # a new episode, the right sequence
    for xy, z in ((PUT_BACK_PADS["origin_1"], 0.1), (PUT_BACK_PADS["middle"], 0.02), (PUT_BACK_PADS["middle"], 0.1)):
        physics.data.qpos[16:19] = [xy[0], xy[1], z]
        physics.forward()
        fresh(physics)
    physics.data.qpos[16:19] = [*PUT_BACK_PADS["origin_1"], 0.02]
    physics.forward()
    assert fresh(physics) == PUT_BACK.max_reward


def test_swap_reward_requires_red_first():
    env = aloha_scripted.joint_environment(SWAP)
    poses = memory_tasks.swap_poses(0, layout=0)  # red on pad 0, blue on pad 1
    env.task.set_object_poses(poses)
    env.reset()
    physics = env.physics

    def place(reward, red, blue):
        physics.data.qpos[16:19] = [*red, memory_tasks.BLOCK_HALF_SIZE]
        physics.data.qpos[23:26] = [*blue, memory_tasks.BLOCK_HALF_SIZE]
        physics.forward()
        return reward(physics)

    good = SWAP.make_reward(poses)
    assert place(good, SWAP_PADS["pad_0"], SWAP_PADS["pad_1"]) == 0
    assert place(good, SWAP_PADS["buffer"], SWAP_PADS["pad_1"]) == 1
    assert place(good, SWAP_PADS["buffer"], SWAP_PADS["pad_0"]) == 2
    assert place(good, SWAP_PADS["pad_1"], SWAP_PADS["pad_0"]) == 4
    blue_first = SWAP.make_reward(poses)
    assert place(blue_first, SWAP_PADS["pad_0"], SWAP_PADS["buffer"]) == 0
    assert place(blue_first, SWAP_PADS["pad_1"], SWAP_PADS["pad_0"]) == 0  # swapped, but in the wrong order


def test_blocks_land_where_planned(put_back_episodes, swap_episodes):
    """The replay compensation holds: moves before an aliased moment put their block within 3 mm of
    the plan, unrotated; the last move (a middle->origin_1 landing varies by +-5 mm over seeds) within 1 cm."""
    for name, episodes in (("put_back", put_back_episodes), ("swap", swap_episodes)):
        spec = memory_tasks.SPECS[name]
        for episode in episodes:
            states = episode.replay.exact_object_poses
            start = states[0]
            moves = spec.moves(start)
            for k, ((block, move), frame) in enumerate(zip(moves, home_frames(name), strict=True)):
                pose = states[min(frame, len(states) - 1), 7 * block : 7 * block + 7]
                xy = start[7 * block : 7 * block + 2]
                planned = spec.pads[move.target] + xy - spec.pads[memory_tasks.nearest_pad(xy, spec.pads)]
                tolerance = 0.003 if k < len(moves) - 1 else 0.01
                assert np.abs(pose[:2] - planned).max() < tolerance, (name, move)
                assert abs(memory_tasks.yaw(pose[3:])) < np.deg2rad(1.0), (name, move)


def _calibration_script():
    path = Path(__file__).parents[1] / "scripts" / "calibrate_memory_tasks.py"
    spec = importlib.util.spec_from_file_location("calibrate_memory_tasks", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_calibration_measures_what_the_corrections_compensate():
    """scripts/calibrate_memory_tasks.py: with CORRECTIONS the replay grasps centred and lands as planned
    (its fixed point); without them blocks land a centimetre or more from the plan."""
    calibration = _calibration_script()
    calibrated = calibration.replay_errors(PUT_BACK, [SEED])
    assert set(calibrated.pick) == set(PUT_BACK_PADS) and len(calibrated.place) == 6
    assert max(np.abs(error[:, 1]).max() for error in calibrated.pick.values()) < 0.004
    for error in calibrated.place.values():
        assert np.abs(error[:, :2]).max() < 0.004 and np.abs(error[:, 2]).max() < np.deg2rad(0.5)
    zero = memory_tasks.Corrections(
        pick={pad: np.zeros(2) for pad in memory_tasks.CORRECTIONS.pick},
        place={move: np.zeros(3) for move in memory_tasks.CORRECTIONS.place},
    )
    uncorrected = calibration.replay_errors(calibration.with_corrections(PUT_BACK, zero), [SEED])
    assert max(np.abs(error[:, :2]).max() for error in uncorrected.place.values()) > 0.01


@pytest.mark.parametrize("task", [PUT_BACK, SWAP], ids=lambda task: task.name)
def test_gym_env_replays_the_expert_to_success(task, sampled_episodes):
    """The env lerobot-eval steps (reward with episode memory, built at each reset) counts the success."""
    env = gym.make(env_configs.ALOHA_GYM_IDS[task.name])
    episode = sampled_episodes[task.name]
    for _ in range(2):  # twice: the reward's memory must start afresh at every reset
        observation, _ = env.reset(seed=1)
        np.testing.assert_array_equal(observation["environment_state"], episode.replay.env_states[0])
        for t, action in enumerate(episode.replay.actions):  # noqa: B007  (t is checked below)
            _, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
        assert terminated and info["is_success"] and t < task.episode_length - 1
    env.close()


def test_gym_env_variant_option_forces_the_start_layout(put_back_episodes):
    """``reset(options={"variant": v})`` builds the recorder's scene of ``with_variant(task, v)``; bad input fails."""
    env = gym.make(env_configs.ALOHA_GYM_IDS["put_back"])
    for origin, episode in enumerate(put_back_episodes):
        observation, _ = env.reset(seed=SEED, options={"variant": origin})
        np.testing.assert_array_equal(observation["environment_state"], episode.replay.env_states[0])
    with pytest.raises(ValueError, match="start layouts 0..2, got variant 3"):
        env.reset(seed=SEED, options={"variant": 3})
    env.close()
    precision_env = gym.make(GYM_ID, task="transfer_cube")
    with pytest.raises(ValueError, match="applies to the memory tasks"):
        precision_env.reset(seed=SEED, options={"variant": 0})
    precision_env.close()


def test_put_back_records_a_dataset_that_lerobot_loads(tmp_path):
    summary = record.record_dataset("put_back", tmp_path / "pb", num_episodes=1, start_seed=SEED, progress=False)
    ds = LeRobotDataset(summary.repo_id, root=tmp_path / "pb")
    assert ds.num_episodes == 1 and len(ds) == PUT_BACK.episode_length
    assert tuple(ds.meta.features[OBS_ENV_STATE]["shape"]) == (7,)
    assert ds.meta.features[OBS_ENV_STATE]["names"][:3] == ["block_x", "block_y", "block_z"]
    frame = ds[0]
    assert frame[OBS_STATE].shape == (14,) and frame[ACTION].shape == (14,)
    assert frame["task"] == PUT_BACK.description


# ---------------------------------------------------------------------------------------------
# The hidden-goal maze.


@pytest.fixture(scope="module")
def maze_env():
    env = hidden_goal_maze.HiddenGoalMazeEnv()
    yield env
    env.close()


def test_hidden_goal_is_memory_dependent_and_the_expert_succeeds(maze_env):
    """Same seed, goals left and right: identical observations once the goal is hidden, until the junction."""
    left = expert_episode(SEED, maze_env, goal=0)
    right = expert_episode(SEED, maze_env, goal=2)
    assert left.success and right.success
    visible = maze_env.goal_visible_steps
    assert (left.env_states[:visible, 2] == 1).all() and not left.env_states[visible:].any()
    assert not np.allclose(left.env_states[0], right.env_states[0])  # the goals were shown, and differ
    switch = left.switch_step
    # Remembered for 100+ steps: longer than ACT's chunk (100 actions) planned while the goal is shown.
    assert switch == right.switch_step and switch > visible + 100
    np.testing.assert_array_equal(left.states[visible : switch + 1], right.states[visible : switch + 1])
    np.testing.assert_array_equal(left.env_states[visible : switch + 1], right.env_states[visible : switch + 1])
    gap = np.abs(left.actions[switch : switch + 20] - right.actions[switch : switch + 20]).max()
    assert gap > 0.5
    assert len(left.actions) <= hidden_goal_maze.EPISODE_LENGTH


def test_hidden_goal_wrong_arm_ends_the_episode(maze_env):
    episode = expert_episode(SEED, maze_env, goal=0)  # the expert turns left ...
    maze_env.reset(seed=SEED, options={"goal": 2})  # ... but the goal is on the right
    for t, action in enumerate(episode.actions):  # noqa: B007  (t is checked below)
        _, _, terminated, _, info = maze_env.step(action)
        if terminated:
            break
    assert terminated and not info["is_success"] and t < len(episode.actions) - 1


def test_maze_env_config_and_gym_id():
    cfg = HiddenGoalMazeEnvConfig()
    assert cfg.features["environment_state"].shape == (3,) and cfg.features["agent_pos"].shape == (4,)
    env = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    observation, _ = env.reset(seed=3)
    assert observation["agent_pos"].shape == (4,) and observation["environment_state"][2] == 1.0
    assert env.unwrapped.goal_arm == hidden_goal_maze.goal_index(3)
    env.close()
    with pytest.raises(ValueError, match="cameras"):
        HiddenGoalMazeEnvConfig(cameras=["front"])


def test_maze_images_hide_the_goal_marker():
    env = hidden_goal_maze.HiddenGoalMazeEnv(cameras=["top"], observation_height=64, observation_width=64)
    observation, _ = env.reset(seed=SEED)
    shown = observation["pixels"]["top"]
    assert shown.shape == (64, 64, 3) and shown.dtype == np.uint8
    for _ in range(env.goal_visible_steps):
        observation, *_ = env.step(np.zeros(2))
    hidden = observation["pixels"]["top"]
    red = lambda image: int(((image[..., 0] > 150) & (image[..., 1] < 80) & (image[..., 2] < 80)).sum())  # noqa: E731
    assert red(shown) > 0 and red(hidden) == 0
    env.close()


def test_maze_records_a_dataset_that_lerobot_loads(tmp_path):
    summary = hidden_goal_maze_record.record_dataset(tmp_path / "maze", num_episodes=2, start_seed=SEED, progress=False)
    ds = LeRobotDataset(summary.repo_id, root=tmp_path / "maze")
    assert ds.num_episodes == 2 and ds.fps == hidden_goal_maze.FPS and len(ds) == summary.num_frames
    assert tuple(ds.meta.features[OBS_STATE]["shape"]) == (4,) and tuple(ds.meta.features[ACTION]["shape"]) == (2,)
    first = ds[0]
    assert first[OBS_ENV_STATE][2] == 1.0 and ds[hidden_goal_maze.GOAL_VISIBLE_STEPS][OBS_ENV_STATE].abs().sum() == 0


def test_maze_in_the_hub_format_records_video_without_the_goal_and_caches(tmp_path):
    """--cameras top --video --no-environment-state: the camera as AV1 video and the ball, no shown goal; the
    feature cache builds on it; the eval env observes the same (the goal only in the first frames' images)."""
    kwargs = dict(cameras=["top"], image_height=64, image_width=64, environment_state=False, video=True)
    summary = hidden_goal_maze_record.record_dataset(
        tmp_path / "maze", num_episodes=1, start_seed=SEED, progress=False, **kwargs
    )
    ds = LeRobotDataset(summary.repo_id, root=tmp_path / "maze")
    top = "observation.images.top"
    assert set(ds.meta.features) & {OBS_STATE, OBS_ENV_STATE, ACTION, top} == {OBS_STATE, ACTION, top}
    assert ds.meta.video_keys == [top] and ds[0][top].shape == (3, 64, 64)
    build_feature_cache(summary.repo_id, tmp_path / "maze", tmp_path / "cache",
                        pretrained_backbone_weights=None, backbone_image_size=(32, 32), num_workers=0,
                        progress=False)
    cache = LeRobotDataset(cache_repo_id(summary.repo_id), root=tmp_path / "cache")
    assert len(cache) == len(ds) and OBS_ENV_STATE not in cache.meta.features

    cfg = HiddenGoalMazeEnvConfig(cameras=["top"], environment_state=False, observation_height=64,
                                  observation_width=64)
    assert set(cfg.features) == {"action", "agent_pos", "pixels/top"}
    env = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    try:
        observation, _ = env.reset(seed=SEED)
        assert set(observation) == {"agent_pos", "pixels"} and set(env.observation_space.spaces) == set(observation)
    finally:
        env.close()
    with pytest.raises(ValueError, match="only through the camera: set cameras=\\[top\\]"):
        HiddenGoalMazeEnvConfig(environment_state=False)


def test_maze_recorder_video_needs_a_camera(tmp_path, capsys):
    argv = ["--video", "--num-episodes", "1", "--root", str(tmp_path / "maze"), "--no-progress"]
    assert hidden_goal_maze_record.main(argv) == 1
    assert "give cameras" in capsys.readouterr().out and list(tmp_path.iterdir()) == []


@dataclass
class _Cli:
    env: EnvConfig


def test_maze_env_type_and_its_deprecated_name():
    """--env.type=hidden_goal_maze; the former --env.type=chronos_maze warns and builds the same env."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cfg = draccus.parse(_Cli, args=["--env.type=hidden_goal_maze"]).env
    assert type(cfg) is HiddenGoalMazeEnvConfig and cfg.type == cfg.task == "hidden_goal_maze"
    with pytest.warns(FutureWarning, match="use --env.type=hidden_goal_maze"):
        old = draccus.parse(_Cli, args=["--env.type=chronos_maze", "--env.cameras=[top]"]).env
    assert isinstance(old, HiddenGoalMazeEnvConfig) and type(old) is ChronosMazeEnvConfig
    assert old.gym_id == cfg.gym_id == env_configs.HIDDEN_GOAL_MAZE_GYM_ID
    assert old.features.keys() == cfg.features.keys() | {"pixels/top"}
    vec = make_env(cfg, n_envs=1)["hidden_goal_maze"][0]  # as lerobot-eval builds it
    try:
        observation, _ = vec.reset(seed=[3])
        assert observation["agent_pos"].shape == (1, 4) and vec.call("_max_episode_steps") == (250,)
    finally:
        vec.close()


def test_maze_recorder_cli_and_its_deprecated_name(tmp_path, capsys):
    argv = ["--num-episodes", "1", "--start-seed", str(SEED), "--no-progress"]
    assert hidden_goal_maze_record.main([*argv, "--root", str(tmp_path / "new")]) == 0
    assert "Recorded 1 hidden_goal_maze episodes" in capsys.readouterr().out
    with pytest.warns(FutureWarning, match="use lerobot-chronos-record-hidden-goal-maze"):
        assert hidden_goal_maze_record.deprecated_main([*argv, "--root", str(tmp_path / "old")]) == 0
    new = LeRobotDataset(hidden_goal_maze_record.DEFAULT_REPO_ID, root=tmp_path / "new")
    old = LeRobotDataset(hidden_goal_maze_record.DEFAULT_REPO_ID, root=tmp_path / "old")
    np.testing.assert_array_equal(np.stack(new.hf_dataset[ACTION]), np.stack(old.hf_dataset[ACTION]))


def test_choices_read_from_the_experts_episodes_are_what_they_remember(put_back_episodes, swap_episodes):
    """benchmarks.memory_choices on the expert's own scenes: each episode chooses what its start scene says it must
    remember; one that puts the block back elsewhere chose wrong; one stopped before the middle pad chose nothing."""
    from benchmarks.memory_choices import outcome, put_back_chosen, put_back_miss, swap_chosen

    for episode in put_back_episodes:
        scenes = list(episode.replay.env_states)
        target = memory_tasks.put_back_origin(scenes[0])
        assert put_back_chosen(scenes) == [target] and outcome(True, target, [target]) == "success"
        assert put_back_chosen(scenes[:20]) == []  # the block has not reached the middle pad yet
        # put back where it started, up to OFFSET_RANGE from the pad's centre in x and y
        assert put_back_miss(scenes, target) < np.sqrt(2) * memory_tasks.OFFSET_RANGE + 0.002
    first, other = put_back_episodes[0].replay.env_states, put_back_episodes[1].replay.env_states
    elsewhere = [*first[: len(first) // 2], *other[-10:]]  # from origin 0 to the middle, ending on origin 1
    target = memory_tasks.put_back_origin(first[0])
    assert put_back_chosen(elsewhere) == [memory_tasks.put_back_origin(other[0])] != [target]
    assert put_back_miss(elsewhere, target) > 0.1  # origin pads lie 13 cm apart or more
    assert outcome(False, target, put_back_chosen(elsewhere)) == "wrong choice"
    assert outcome(False, target, [target]) == "right choice, not completed"
    assert outcome(False, target, []) == "no choice made"
    for episode in swap_episodes:
        scenes = list(episode.replay.env_states)
        red_started_on = memory_tasks.swap_layout(scenes[0])[0]
        # both arrivals at the aliased scene (red on the buffer, before blue's move and after it) choose red's pad
        assert swap_chosen(scenes) == [red_started_on, red_started_on]
