"""Scripted ALOHA demonstrations: waypoint experts in the end-effector scene, replayed in joint space.

The recipe is ACT's (Zhao et al., 2023, sim data collection), rebuilt on gym-aloha's MJCF files
and dm_control:

1. ``run_expert``: the task's mocap scene is reset from ``task.sample_object_poses(seed)``; the
   mocap bodies start where the welds already hold the grippers. ``task.plan`` turns that initial
   state into waypoints per arm, and ``ScriptedExpert`` interpolates them into one 16-d mocap
   command per control step (positions and gripper linearly, orientations by slerp). After every
   step the 14 joint positions are recorded, with the two gripper entries replaced by the
   commanded normalised opening (the fingers' measured positions lag and saturate on contact).
2. ``replay``: the joint trajectory is replayed as position targets in the task's joint-space
   scene, from the same object poses. Frame ``t`` pairs the state before step ``t`` with the
   target for step ``t``, which is the joint configuration the expert reached after its own step
   ``t``, rounded to float32 so that the stored actions replay to the stored states. (ACT pairs
   it with the configuration before the step, one control step behind; on seeds 0-49 both
   pairings succeed on the same seeds.)
3. ``scripted_episode`` runs both; an episode is kept only if the replay's reward reaches
   ``task.max_reward``, which is what ``lerobot-eval`` counts as a success.

Both phases read the physics directly; nothing is rendered here (``replay`` keeps ``qpos`` per
frame, from which ``rendering.CameraRig`` renders images exactly, after the fact).

MuJoCo 3 fix: gym-aloha's welds were tuned for MuJoCo 2.3.7 and under 3.x no longer hold the
grippers' orientation; ``load_mocap_physics`` sets their torque scale to ``WELD_TORQUESCALE``.

Adding a task needs no change here: define a ``task_types.AlohaTask`` and list it in
``aloha_tasks.TASKS``; the recorder (``--task``), the env config (``--env.task``) and
``scripted_episode`` then know it. ``memory_tasks`` is a worked example: scenes of its own
(``sim/assets/aloha_*.xml``, including gym-aloha's arms and table by file name), waypoints built
from the initial object poses, and rewards that keep episode memory in a closure made at every reset.

A scene's ``<include>`` and mesh files are looked up by name in ``task.asset_dirs`` (gym-aloha's
``scene.xml``, ``vx300s_*.xml`` and meshes by default); new XML files must be declared as package
data in ``pyproject.toml``. The mocap scene needs one weld per arm, mocap body first, as in
gym-aloha's ``*_end_effector_*.xml``. Check a new script with
``sum(scripted_episode(task, s).success for s in range(50))``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from importlib.resources.abc import Traversable
from typing import NamedTuple

import mujoco as mj
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.suite import base
from gym_aloha.constants import (
    DT,
    PUPPET_GRIPPER_POSITION_CLOSE,
    START_ARM_POSE,
    normalize_puppet_gripper_position,
    unnormalize_puppet_gripper_position,
)

from lerobot_chronos.sim.task_types import GYM_ALOHA_ASSETS, AlohaTask, InitialState, RewardFn, Waypoint

ARM_QPOS = 16  # qpos[:16]: per arm 6 joints + 2 fingers; the objects' free joints follow
MOCAP_BODIES = ("mocap_left", "mocap_right")  # welded to each arm's gripper link in an end-effector scene
WELD_TORQUESCALE = 5.0  # restores the welds' hold on orientation under MuJoCo 3 (1.0 in the XML)

# ---------------------------------------------------------------------------------------------
# Scenes.


@functools.cache
def _asset_files(folder: Traversable) -> dict[str, bytes]:
    return {f.name: f.read_bytes() for f in folder.iterdir() if f.is_file()}


def load_physics(
    scene: Traversable, asset_dirs: Sequence[Traversable] = (GYM_ALOHA_ASSETS,)
) -> dm_mujoco.Physics:
    """Compile an MJCF resource; its includes and meshes are looked up by file name in ``asset_dirs``."""
    assets = {}
    for folder in asset_dirs:
        assets.update(_asset_files(folder))
    return dm_mujoco.Physics.from_xml_string(scene.read_text(), assets=assets)


def load_mocap_physics(
    scene: Traversable, asset_dirs: Sequence[Traversable] = (GYM_ALOHA_ASSETS,)
) -> dm_mujoco.Physics:
    """``load_physics`` for an end-effector scene, with the welds' torque scale set for MuJoCo 3."""
    physics = load_physics(scene, asset_dirs)
    model = physics.model
    welds = np.flatnonzero(model.eq_type == mj.mjtEq.mjEQ_WELD)
    welded = sorted(model.id2name(model.eq_obj1id[eq], "body") for eq in welds)
    if welded != sorted(MOCAP_BODIES) or (model.body_mocapid[model.eq_obj1id[welds]] < 0).any():
        raise ValueError(
            f"An end-effector scene needs one weld per arm from a mocap body {MOCAP_BODIES} (body1) "
            f"to its gripper; this one welds {welded}."
        )
    model.eq_data[welds, 10] = WELD_TORQUESCALE  # eq_data = anchor(3), relpose(7), torquescale
    return physics


def mocap_indices(physics) -> tuple[int, int]:
    """Indices of the left and right mocap bodies in ``data.mocap_pos`` / ``mocap_quat``."""
    model = physics.model
    left, right = (int(model.body_mocapid[model.name2id(name, "body")]) for name in MOCAP_BODIES)
    return left, right


def joint_state(physics) -> np.ndarray:
    """The 14-d ALOHA state: 6 joint angles and the normalised gripper opening, left arm then right."""
    qpos = physics.data.qpos
    return np.concatenate(
        [
            qpos[0:6],
            [normalize_puppet_gripper_position(qpos[6])],
            qpos[8:14],
            [normalize_puppet_gripper_position(qpos[14])],
        ]
    )


def env_state(physics) -> np.ndarray:
    """The objects' free-joint poses, as the simulator has them."""
    return physics.data.qpos[ARM_QPOS:].copy()


def observe(task: AlohaTask, physics) -> tuple[np.ndarray, np.ndarray]:
    """``observation.state`` and ``observation.environment_state``, at ``task.sensor_resolution``."""
    state, poses = joint_state(physics), env_state(physics)
    return task.sensor_resolution.quantize(state, poses) if task.sensor_resolution else (state, poses)


def joint_command_to_ctrl(action: np.ndarray) -> np.ndarray:
    """14-d joint command (normalised grippers) -> the 16 position actuators (two fingers per gripper)."""
    left_grip = unnormalize_puppet_gripper_position(action[6])
    right_grip = unnormalize_puppet_gripper_position(action[13])
    return np.concatenate([action[0:6], [left_grip, -left_grip], action[7:13], [right_grip, -right_grip]])


# ---------------------------------------------------------------------------------------------
# dm_control tasks. gym-aloha's own task classes read the object poses from a module-level global
# and render three 480x640 cameras on every step; these take the poses explicitly and render
# nothing. Observations are read from the physics by the callers.


class _BimanualTask(base.Task):
    def __init__(self, task: AlohaTask):
        super().__init__()
        self.aloha_task = task
        self._object_poses: np.ndarray | None = None
        self._reward: RewardFn | None = None

    def set_object_poses(self, poses: np.ndarray) -> None:
        """Object poses for the next reset (``qpos[16:]``)."""
        poses = np.asarray(poses, dtype=np.float64)
        task = self.aloha_task
        if poses.shape != (task.env_state_dim,):
            raise ValueError(
                f"Task {task.name!r} expects object poses of shape ({task.env_state_dim},), "
                f"got {poses.shape}."
            )
        self._object_poses = poses

    def _place(self, physics) -> None:
        if self._object_poses is None:
            raise RuntimeError("Call set_object_poses() before resetting the environment.")
        if physics.model.nq != ARM_QPOS + self.aloha_task.env_state_dim:
            raise ValueError(
                f"Scene of task {self.aloha_task.name!r} has nq={physics.model.nq}, expected "
                f"{ARM_QPOS} + 7 x {len(self.aloha_task.objects)} objects."
            )
        physics.data.qpos[:ARM_QPOS] = START_ARM_POSE
        physics.data.qpos[ARM_QPOS:] = self._object_poses
        self._reward = self.aloha_task.make_reward(self._object_poses.copy())

    def get_observation(self, physics):
        return {}

    def get_reward(self, physics) -> float:
        return float(self._reward(physics))


class JointSpaceTask(_BimanualTask):
    """Action: 14-d joint position targets with normalised grippers (gym-aloha's joint-space tasks)."""

    def initialize_episode(self, physics):
        self._place(physics)
        physics.data.ctrl[:] = START_ARM_POSE
        super().initialize_episode(physics)

    def before_step(self, action, physics):
        physics.set_control(joint_command_to_ctrl(np.asarray(action, dtype=np.float64)))


class MocapTask(_BimanualTask):
    """Action: per arm mocap position (3), quaternion (4) and normalised gripper (1); 16-d."""

    def initialize_episode(self, physics):
        self._place(physics)
        physics.forward()
        # Start each mocap body where its weld already holds the gripper, so nothing jumps at t=0.
        model, data = physics.model, physics.data
        for eq in np.flatnonzero(model.eq_type == mj.mjtEq.mjEQ_WELD):
            mocap_body, gripper_body = model.eq_obj1id[eq], model.eq_obj2id[eq]
            inv_pos, inv_quat = np.zeros(3), np.zeros(4)
            mj.mju_negPose(inv_pos, inv_quat, model.eq_data[eq, 3:6], model.eq_data[eq, 6:10])
            pos, quat = np.zeros(3), np.zeros(4)
            mj.mju_mulPose(pos, quat, data.xpos[gripper_body], data.xquat[gripper_body], inv_pos, inv_quat)
            mocap = model.body_mocapid[mocap_body]
            data.mocap_pos[mocap] = pos
            data.mocap_quat[mocap] = quat
        closed = PUPPET_GRIPPER_POSITION_CLOSE
        data.ctrl[:] = [closed, -closed, closed, -closed]
        super().initialize_episode(physics)

    def before_step(self, action, physics):
        action = np.asarray(action, dtype=np.float64)
        for mocap, command in zip(mocap_indices(physics), (action[:8], action[8:]), strict=True):
            physics.data.mocap_pos[mocap] = command[:3]
            physics.data.mocap_quat[mocap] = command[3:7]
        left = unnormalize_puppet_gripper_position(action[7])
        right = unnormalize_puppet_gripper_position(action[15])
        physics.data.ctrl[:] = [left, -left, right, -right]

    def initial_state(self, physics) -> InitialState:
        left, right = mocap_indices(physics)
        data = physics.data
        return InitialState(
            left=np.concatenate([data.mocap_pos[left], data.mocap_quat[left]]),
            right=np.concatenate([data.mocap_pos[right], data.mocap_quat[right]]),
            objects=env_state(physics),
        )


def joint_environment(task: AlohaTask) -> control.Environment:
    """Joint-space simulation of ``task`` at 50 Hz; ``env.task.set_object_poses`` before each ``reset``."""
    physics = load_physics(task.joint_scene, task.asset_dirs)
    return control.Environment(physics, JointSpaceTask(task), control_timestep=DT)


def mocap_environment(task: AlohaTask) -> control.Environment:
    """End-effector simulation of ``task`` at 50 Hz; ``env.task.set_object_poses`` before each ``reset``."""
    physics = load_mocap_physics(task.mocap_scene, task.asset_dirs)
    return control.Environment(physics, MocapTask(task), control_timestep=DT)


# ---------------------------------------------------------------------------------------------
# Waypoint interpolation.


def slerp(q0: np.ndarray, q1: np.ndarray, fraction: float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions along the shorter arc; 0 -> q0, 1 -> q1."""
    q0 = q0 / np.linalg.norm(q0)
    q1 = q1 / np.linalg.norm(q1)
    cos = float(np.dot(q0, q1))
    if cos < 0.0:  # q and -q are the same rotation: take the shorter way round
        q1, cos = -q1, -cos
    if cos > 1.0 - 1e-9:
        q = q0 + fraction * (q1 - q0)
        return q / np.linalg.norm(q)
    angle = np.arccos(cos)
    return (np.sin((1.0 - fraction) * angle) * q0 + np.sin(fraction * angle) * q1) / np.sin(angle)


def interpolate(waypoints: Sequence[Waypoint], t: float) -> np.ndarray:
    """One arm's command at step ``t``: (xyz, quat, gripper), 8-d; held at the last waypoint after it."""
    if t >= waypoints[-1].t:
        last = waypoints[-1]
        return np.concatenate([last.xyz, last.quat / np.linalg.norm(last.quat), [last.gripper]])
    nxt = next(i for i, wp in enumerate(waypoints) if wp.t > t)
    a, b = waypoints[nxt - 1], waypoints[nxt]
    f = (t - a.t) / (b.t - a.t)
    xyz = a.xyz + f * (b.xyz - a.xyz)
    gripper = a.gripper + f * (b.gripper - a.gripper)
    return np.concatenate([xyz, slerp(a.quat, b.quat, f), [gripper]])


def check_waypoints(waypoints: Sequence[Waypoint], arm: str) -> None:
    times = [wp.t for wp in waypoints]
    if not waypoints or times[0] != 0:
        raise ValueError(f"The {arm} arm's waypoints must start at t=0, got times {times}.")
    if any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise ValueError(f"The {arm} arm's waypoint times must increase strictly, got {times}.")
    for wp in waypoints:
        if np.shape(wp.xyz) != (3,) or np.shape(wp.quat) != (4,):
            raise ValueError(f"Waypoint at t={wp.t} of the {arm} arm needs xyz (3,) and quat (4,).")


class ScriptedExpert:
    """Open-loop bimanual expert: ``expert(t)`` is the 16-d mocap command for control step ``t``."""

    def __init__(self, left: Sequence[Waypoint], right: Sequence[Waypoint]):
        check_waypoints(left, "left")
        check_waypoints(right, "right")
        self.left = list(left)
        self.right = list(right)

    def __call__(self, t: int) -> np.ndarray:
        return np.concatenate([interpolate(self.left, t), interpolate(self.right, t)])


# ---------------------------------------------------------------------------------------------
# Rollouts.


class ExpertRollout(NamedTuple):
    """The scripted expert's episode in the end-effector scene.

    ``joint_trajectory`` is (T + 1, 14): row 0 at reset, row t + 1 after step t; the gripper
    entries are the commanded normalised openings. An arm given a single waypoint holds its start
    pose: its joints stay those of row 0 (pulled by the weld, the simulated arm's wrist would wind
    slowly, by up to 11 mrad over a memory task's episode: a clock visible from the camera).
    """

    object_poses: np.ndarray
    joint_trajectory: np.ndarray
    rewards: np.ndarray  # (T,)


class Replay(NamedTuple):
    """A joint-space episode, one row per frame: the observation before step t and action t."""

    states: np.ndarray  # (T, 14) observation.state
    env_states: np.ndarray  # (T, 7 * n_objects) observation.environment_state
    actions: np.ndarray  # (T, 14) action
    rewards: np.ndarray  # (T,) reward after step t
    qpos: np.ndarray  # (T, nq) full configuration at each frame (exact), to render it afterwards
    success: bool  # reward reached task.max_reward at some step

    @property
    def exact_object_poses(self) -> np.ndarray:
        """(T, 7 * n_objects) the objects' poses as simulated, not at the task's sensor resolution."""
        return self.qpos[:, ARM_QPOS:]


class ScriptedEpisode(NamedTuple):
    seed: int
    expert: ExpertRollout
    replay: Replay

    @property
    def success(self) -> bool:
        return self.replay.success


def run_expert(task: AlohaTask, seed: int, env: control.Environment | None = None) -> ExpertRollout:
    """Run ``task``'s scripted expert from the scene of ``seed`` in the end-effector simulation."""
    env = env if env is not None else mocap_environment(task)
    poses = task.sample_object_poses(seed)
    env.task.set_object_poses(poses)
    env.reset()
    expert = ScriptedExpert(*task.plan(env.task.initial_state(env.physics)))
    trajectory = [joint_state(env.physics)]
    rewards = []
    for t in range(task.episode_length):
        command = expert(t)
        timestep = env.step(command)
        row = joint_state(env.physics)
        row[6], row[13] = command[7], command[15]  # commanded, not measured, gripper openings
        trajectory.append(row)
        rewards.append(timestep.reward)
    trajectory = np.stack(trajectory)
    for waypoints, joints in ((expert.left, slice(0, 6)), (expert.right, slice(7, 13))):
        if len(waypoints) == 1:
            trajectory[:, joints] = trajectory[0, joints]
    return ExpertRollout(np.asarray(poses), trajectory, np.asarray(rewards, dtype=np.float64))


def replay(
    task: AlohaTask, object_poses: np.ndarray, actions: np.ndarray, env: control.Environment | None = None
) -> Replay:
    """Apply ``actions`` (T, 14) as joint targets in the joint-space simulation from ``object_poses``."""
    env = env if env is not None else joint_environment(task)
    env.task.set_object_poses(object_poses)
    env.reset()
    states, env_states, qpos, rewards = [], [], [], []
    for action in actions:
        state, poses = observe(task, env.physics)
        states.append(state)
        env_states.append(poses)
        qpos.append(env.physics.data.qpos.copy())
        rewards.append(env.step(action).reward)
    rewards = np.asarray(rewards, dtype=np.float64)
    return Replay(
        states=np.stack(states),
        env_states=np.stack(env_states),
        actions=np.asarray(actions, dtype=np.float64),
        rewards=rewards,
        qpos=np.stack(qpos),
        success=bool((rewards >= task.max_reward).any()),
    )


def scripted_episode(
    task: AlohaTask,
    seed: int,
    mocap_env: control.Environment | None = None,
    joint_env: control.Environment | None = None,
) -> ScriptedEpisode:
    """Expert in the end-effector scene, then its joint trajectory replayed in the joint-space scene.

    Pass environments made by ``mocap_environment`` / ``joint_environment`` to reuse them.
    """
    expert = run_expert(task, seed, mocap_env)
    # Target of step t = configuration the expert reached after step t, rounded to float32 (the
    # dataset's precision) so that replaying the stored actions reproduces the stored states.
    actions = expert.joint_trajectory[1:].astype(np.float32).astype(np.float64)
    return ScriptedEpisode(seed, expert, replay(task, expert.object_poses, actions, joint_env))


def set_configuration(physics, qpos: np.ndarray) -> None:
    """Put ``physics`` in configuration ``qpos`` (positions only), e.g. to render a recorded frame."""
    physics.data.qpos[:] = qpos
    physics.forward()
