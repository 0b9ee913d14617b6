"""Scripted ALOHA experts: waypoint interpolation, MuJoCo 3 fixes, EE -> joint replay to success."""

import numpy as np
import pytest
from gym_aloha.tasks.sim import InsertionTask, TransferCubeTask

from lerobot_chronos.sim import aloha_scripted as sim
from lerobot_chronos.sim.act_tasks import INSERTION, TRANSFER_CUBE
from lerobot_chronos.sim.aloha_tasks import get_task
from lerobot_chronos.sim.task_types import Waypoint, quat_about_axis


def _wp(t, xyz, quat, gripper):
    return Waypoint(t, np.asarray(xyz, dtype=float), np.asarray(quat, dtype=float), gripper)


def test_quat_about_axis_boundary_values():
    np.testing.assert_allclose(quat_about_axis([0, 1, 0], 0), [1, 0, 0, 0])
    np.testing.assert_allclose(quat_about_axis([0, 0, 2], 180), [0, 0, 0, 1], atol=1e-12)


def test_slerp_endpoints_midpoint_and_shorter_arc():
    q0 = np.array([1.0, 0, 0, 0])
    q1 = quat_about_axis([1, 0, 0], 90)
    np.testing.assert_allclose(sim.slerp(q0, q1, 0.0), q0, atol=1e-12)
    np.testing.assert_allclose(sim.slerp(q0, q1, 1.0), q1, atol=1e-12)
    np.testing.assert_allclose(sim.slerp(q0, q1, 0.5), quat_about_axis([1, 0, 0], 45), atol=1e-12)
    # -q1 is the same rotation: the path must not go the long way round.
    np.testing.assert_allclose(sim.slerp(q0, -q1, 0.5), quat_about_axis([1, 0, 0], 45), atol=1e-12)


def test_interpolate_is_linear_between_waypoints_and_holds_after_the_last():
    level, turned = [1, 0, 0, 0], quat_about_axis([0, 1, 0], 60)
    waypoints = [_wp(0, [0, 0, 0], level, 0.0), _wp(10, [1, 2, 3], turned, 1.0)]
    mid = sim.interpolate(waypoints, 5)
    np.testing.assert_allclose(mid[:3], [0.5, 1.0, 1.5])
    np.testing.assert_allclose(mid[3:7], quat_about_axis([0, 1, 0], 30), atol=1e-12)
    assert mid[7] == pytest.approx(0.5)
    np.testing.assert_allclose(sim.interpolate(waypoints, 0), np.r_[0, 0, 0, level, 0.0])
    np.testing.assert_allclose(sim.interpolate(waypoints, 10), sim.interpolate(waypoints, 400))
    np.testing.assert_allclose(sim.interpolate(waypoints, 400)[:3], [1, 2, 3])


def test_expert_rejects_bad_waypoint_times():
    good = [_wp(0, [0, 0, 0], [1, 0, 0, 0], 0), _wp(5, [0, 0, 0], [1, 0, 0, 0], 0)]
    with pytest.raises(ValueError, match="start at t=0"):
        sim.ScriptedExpert(good[1:], good)
    with pytest.raises(ValueError, match="increase strictly"):
        sim.ScriptedExpert(good, [good[0], good[0]])


def test_mocap_weld_fix_and_start_pose():
    env = sim.mocap_environment(TRANSFER_CUBE)
    welds = env.physics.model.eq_type == 1  # mjEQ_WELD
    np.testing.assert_array_equal(env.physics.model.eq_data[welds, 10], sim.WELD_TORQUESCALE)
    env.task.set_object_poses(TRANSFER_CUBE.sample_object_poses(0))
    env.reset()
    start = env.task.initial_state(env.physics)
    grippers = env.physics.named.data.xpos[["vx300s_left/gripper_link", "vx300s_right/gripper_link"]].copy()
    hold = np.r_[start.left, 0.0, start.right, 0.0]
    for _ in range(25):
        env.step(hold)
    # The mocap bodies start where the welds hold the grippers: commanding the start pose moves nothing.
    moved = env.physics.named.data.xpos[["vx300s_left/gripper_link", "vx300s_right/gripper_link"]] - grippers
    assert np.abs(moved).max() < 2e-3


def test_set_object_poses_checks_shape():
    env = sim.joint_environment(INSERTION)
    with pytest.raises(ValueError, match=r"shape \(14,\)"):
        env.task.set_object_poses(np.zeros(7))


@pytest.mark.parametrize("task", [TRANSFER_CUBE, INSERTION], ids=lambda t: t.name)
def test_recorded_episode_replays_to_success(task):
    episode = sim.scripted_episode(task, seed=0)
    assert episode.success
    T = task.episode_length
    assert episode.expert.joint_trajectory.shape == (T + 1, 14)
    replay = episode.replay
    assert replay.states.shape == (T, 14) and replay.actions.shape == (T, 14)
    assert replay.env_states.shape == (T, task.env_state_dim)
    np.testing.assert_array_equal(replay.env_states[0], task.sample_object_poses(0))
    assert replay.rewards.max() == task.max_reward
    # Replayed and commanded joint paths agree closely (the joint-space PD tracks the expert).
    assert np.abs(replay.states[1:, :6] - replay.actions[:-1, :6]).max() < 0.1
    # Determinism: the same seed gives the same episode.
    again = sim.replay(task, episode.expert.object_poses, replay.actions)
    np.testing.assert_array_equal(again.states, replay.states)


@pytest.mark.parametrize(("task", "stock"), [(TRANSFER_CUBE, TransferCubeTask), (INSERTION, InsertionTask)])
def test_reward_matches_gym_aloha(task, stock):
    """Success here must mean success in --env.type=aloha: same stage reward at every step."""
    episode = sim.scripted_episode(task, seed=1)
    env = sim.joint_environment(task)
    env.task.set_object_poses(episode.expert.object_poses)
    env.reset()
    reference = stock()
    rewards = []
    for action in episode.replay.actions:
        rewards.append(env.step(action).reward)
        assert rewards[-1] == reference.get_reward(env.physics)
    assert set(rewards) >= {0.0, task.max_reward}


def test_get_task_names_the_known_tasks():
    assert get_task("insertion") is INSERTION
    with pytest.raises(ValueError, match="known tasks"):
        get_task("no_such_task")
