"""ALOHA task catalogue: what a scripted bimanual task is, and the two built-in ones.

A task is plain data plus three functions, so that defining one needs no simulator import
(this module imports numpy, ``importlib.resources`` and gym-aloha's pose samplers; the physics
lives in ``aloha_scripted.py``):

- ``sample_object_poses(seed)``: the free-joint poses of the task's objects,
  ``qpos[16:]`` of the scene, ``(7 * len(objects),)`` as ``(x, y, z, qw, qx, qy, qz)`` per
  object. The same seed gives the same scene in the end-effector and the joint-space
  simulation, in the recorder and in ``lerobot-eval``.
- ``plan(start)``: the scripted expert. From the initial state (both mocap poses and the object
  poses) it returns one list of ``Waypoint`` per arm; ``aloha_scripted.ScriptedExpert``
  interpolates between them (positions and gripper linearly, orientations by slerp).
- ``make_reward(initial_object_poses)``: called at every reset; returns the per-step reward
  ``physics -> float`` for that episode. A closure may keep episode memory (for tasks whose
  success depends on the past, e.g. "put it back where it was"); the built-in rewards need none.
  An episode succeeds when the reward reaches ``max_reward``.

Poses are in the world frame, metres, quaternions ``(w, x, y, z)`` as in MuJoCo. A mocap pose
is the pose of the ``mocap_left`` / ``mocap_right`` body, which the scene's weld keeps at a
fixed offset ahead of the gripper link (about 13.5 cm, between the fingers): waypoints place
that point. The mocap frame of either arm is level and points from its base towards the table
centre when its quaternion is ``(1, 0, 0, 0)``.

The built-in scripts follow the waypoint schedules of ACT's scripted policies (Zhao et al.,
2023, "Learning Fine-Grained Bimanual Manipulation with Low-Cost Hardware", sim tasks), with
one change noted at ``INSERTION_MEET_OFFSET``. The rewards follow gym-aloha's stage rewards, so
that success here is success in ``--env.type=aloha``.

To add a task (e.g. a memory task), define an ``AlohaTask`` and add it to ``TASKS``; the module
docstring of ``aloha_scripted`` has a worked sketch.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.resources import files
from importlib.resources.abc import Traversable
from typing import Any, NamedTuple

import numpy as np
from gym_aloha.utils import sample_box_pose, sample_insertion_pose

# Control rate and episode length of the ALOHA sim tasks (LeRobot's `episode_length` 400:
# gym-aloha's registered cap of 300 steps truncates insertion before it succeeds).
FPS = 50
EPISODE_LENGTH = 400

# Order of `observation.state` and `action`, as in LeRobot's ALOHA datasets.
MOTOR_NAMES = [
    f"{side}_{joint}"
    for side in ("left", "right")
    for joint in ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate", "gripper")
]
POSE_COMPONENTS = ("x", "y", "z", "qw", "qx", "qy", "qz")

GYM_ALOHA_ASSETS: Traversable = files("gym_aloha") / "assets"


class Waypoint(NamedTuple):
    """One arm's target at control step ``t``: mocap position and orientation, gripper opening.

    ``gripper`` is normalised: 0 closed, 1 open (gym-aloha's convention).
    """

    t: int
    xyz: np.ndarray  # (3,)
    quat: np.ndarray  # (4,) w, x, y, z
    gripper: float


class InitialState(NamedTuple):
    """What a script sees at reset: both mocap poses (7,) and the object poses (7 * n_objects,)."""

    left: np.ndarray
    right: np.ndarray
    objects: np.ndarray


RewardFn = Callable[[Any], float]


class SensorResolution(NamedTuple):
    """Steps in which a task reports its observations, as real sensors would.

    A simulator's exact values can carry traces of the past that no camera or encoder would see
    (a block carried from one pad rests tilted by a quarter of a degree more than one carried from
    another); a memory task must not leak its answer through them.
    """

    state: float  # observation.state: joint angles (rad) and normalised gripper openings
    position: float  # m, the objects' positions in observation.environment_state
    orientation: float  # the objects' quaternion components

    def pose_steps(self, n_objects: int = 1) -> np.ndarray:
        """The step of each coordinate of ``n_objects`` poses, ``(7 * n_objects,)``."""
        return np.tile(np.r_[np.full(3, self.position), np.full(4, self.orientation)], n_objects)

    def quantize(self, state: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(state, poses)`` rounded to the nearest step; ``poses`` is ``(7 * n_objects,)``."""
        return _round_to(state, self.state), _round_to(poses, self.pose_steps(len(poses) // 7))


def _round_to(values: np.ndarray, step: float | np.ndarray) -> np.ndarray:
    return np.round(values / step) * step


@dataclass(frozen=True)
class AlohaTask:
    """A scripted bimanual ALOHA task.

    Args:
        name: registry key, used by ``--task`` / ``--env.task``.
        description: the natural-language task stored with every frame (LeRobot's ``task``).
        objects: names of the free bodies whose poses form ``observation.environment_state``,
            in ``qpos`` order.
        joint_scene: MJCF of the joint-space scene (12 arm position actuators + 4 fingers).
        mocap_scene: MJCF of the end-effector scene (mocap bodies welded to the grippers).
        sample_object_poses: seed -> object poses, see the module docstring.
        plan: initial state -> (left waypoints, right waypoints).
        make_reward: initial object poses -> per-step reward.
        max_reward: reward that marks success.
        episode_length: control steps per recorded episode.
        asset_dirs: folders whose files the scenes may include or reference by name.
        sensor_resolution: steps in which observations are reported; None: the simulator's values.
    """

    name: str
    description: str
    objects: tuple[str, ...]
    joint_scene: Traversable
    mocap_scene: Traversable
    sample_object_poses: Callable[[int], np.ndarray]
    plan: Callable[[InitialState], tuple[Sequence[Waypoint], Sequence[Waypoint]]]
    make_reward: Callable[[np.ndarray], RewardFn]
    max_reward: float = 4.0
    episode_length: int = EPISODE_LENGTH
    asset_dirs: tuple[Traversable, ...] = (GYM_ALOHA_ASSETS,)
    sensor_resolution: SensorResolution | None = None

    @property
    def env_state_dim(self) -> int:
        return 7 * len(self.objects)

    @property
    def env_state_names(self) -> list[str]:
        return [f"{obj}_{c}" for obj in self.objects for c in POSE_COMPONENTS]


# ---------------------------------------------------------------------------------------------
# Small helpers shared by task definitions.


def quat_about_axis(axis: Sequence[float], degrees: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation by ``degrees`` about ``axis``; 0 degrees -> identity."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    half = np.deg2rad(degrees) / 2
    return np.concatenate([[np.cos(half)], np.sin(half) * axis])


def contact_pairs(physics) -> set[frozenset[str]]:
    """Names of the geom pairs in contact, each pair unordered."""
    data, model = physics.data, physics.model
    return {
        frozenset((model.id2name(g1, "geom"), model.id2name(g2, "geom")))
        for g1, g2 in zip(data.contact.geom1[: data.ncon], data.contact.geom2[: data.ncon], strict=True)
    }


def touching(pairs: set[frozenset[str]], a: str, b: str | Sequence[str]) -> bool:
    """Whether geom ``a`` touches ``b`` (or any geom of a sequence ``b``)."""
    others = [b] if isinstance(b, str) else b
    return any(frozenset((a, other)) in pairs for other in others)


def stateless(reward: RewardFn) -> Callable[[np.ndarray], RewardFn]:
    """``make_reward`` for a reward that needs neither the initial poses nor memory."""
    return lambda initial_object_poses: reward


def _wp(t: int, xyz, quat, gripper: float) -> Waypoint:
    return Waypoint(t, np.asarray(xyz, dtype=np.float64), np.asarray(quat, dtype=np.float64), float(gripper))


LEFT_FINGER = "vx300s_left/10_left_gripper_finger"
RIGHT_FINGER = "vx300s_right/10_right_gripper_finger"
LEVEL = np.array([1.0, 0.0, 0.0, 0.0])

# ---------------------------------------------------------------------------------------------
# Transfer cube: the right arm picks the cube and hands it to the left arm in mid-air.

TRANSFER_MEET_XYZ = np.array([0.0, 0.5, 0.25])


def transfer_cube_plan(start: InitialState) -> tuple[list[Waypoint], list[Waypoint]]:
    box = start.objects[:3]
    meet = TRANSFER_MEET_XYZ
    pick = quat_about_axis([0, 1, 0], -60)  # right gripper pitched down towards the cube
    meet_left = quat_about_axis([1, 0, 0], 90)  # left gripper rolled to take the cube from the side
    left = [
        _wp(0, start.left[:3], start.left[3:], 0),
        _wp(100, meet + [-0.1, 0, -0.02], meet_left, 1),  # approach the meeting point
        _wp(260, meet + [0.02, 0, -0.02], meet_left, 1),  # around the cube
        _wp(310, meet + [0.02, 0, -0.02], meet_left, 0),  # close
        _wp(360, meet + [-0.1, 0, -0.02], meet_left, 0),  # pull away
        _wp(400, meet + [-0.1, 0, -0.02], meet_left, 0),
    ]
    right = [
        _wp(0, start.right[:3], start.right[3:], 0),
        _wp(90, box + [0, 0, 0.08], pick, 1),  # above the cube
        _wp(130, box + [0, 0, -0.015], pick, 1),  # down
        _wp(170, box + [0, 0, -0.015], pick, 0),  # close
        _wp(200, meet + [0.05, 0, 0], pick, 0),  # towards the meeting point
        _wp(220, meet, pick, 0),
        _wp(310, meet, pick, 1),  # release once the left gripper holds
        _wp(360, meet + [0.1, 0, 0], pick, 1),  # pull away
        _wp(400, meet + [0.1, 0, 0], pick, 1),
    ]
    return left, right


def transfer_cube_reward(physics) -> float:
    """gym-aloha's stages: 1 right touches, 2 lifted, 3 left touches, 4 left holds it off the table."""
    pairs = contact_pairs(physics)
    right = touching(pairs, "red_box", RIGHT_FINGER)
    left = touching(pairs, "red_box", LEFT_FINGER)
    on_table = touching(pairs, "red_box", "table")
    if left:
        return 3.0 if on_table else 4.0
    if right:
        return 1.0 if on_table else 2.0
    return 0.0


# ---------------------------------------------------------------------------------------------
# Insertion: the left arm takes the socket, the right arm the peg; they meet and insert.

INSERTION_MEET_XYZ = np.array([0.0, 0.5, 0.15])
INSERTION_LIFT_RIGHT = 0.00715  # the peg is held slightly higher than the socket's centre
# ACT brings the grippers to 5 cm either side of the meeting point. Under MuJoCo 3 the peg then
# stops about 1 mm short of the pin; meeting 4.5 cm either side reaches it (46/50 seeds checked).
INSERTION_MEET_OFFSET = 0.045
SOCKET_WALLS = ("socket-1", "socket-2", "socket-3", "socket-4")


def insertion_plan(start: InitialState) -> tuple[list[Waypoint], list[Waypoint]]:
    peg = start.objects[:3]
    socket = start.objects[7:10]
    meet = INSERTION_MEET_XYZ
    lift = INSERTION_LIFT_RIGHT
    near = INSERTION_MEET_OFFSET
    pick_left = quat_about_axis([0, 1, 0], 60)
    pick_right = quat_about_axis([0, 1, 0], -60)
    left = [
        _wp(0, start.left[:3], start.left[3:], 0),
        _wp(120, socket + [0, 0, 0.08], pick_left, 1),  # above the socket
        _wp(170, socket + [0, 0, -0.03], pick_left, 1),  # down
        _wp(220, socket + [0, 0, -0.03], pick_left, 0),  # close
        _wp(285, meet + [-0.1, 0, 0], pick_left, 0),  # lift to the meeting height
        _wp(340, meet + [-near, 0, 0], pick_left, 0),  # insert
        _wp(400, meet + [-near, 0, 0], pick_left, 0),
    ]
    right = [
        _wp(0, start.right[:3], start.right[3:], 0),
        _wp(120, peg + [0, 0, 0.08], pick_right, 1),
        _wp(170, peg + [0, 0, -0.03], pick_right, 1),
        _wp(220, peg + [0, 0, -0.03], pick_right, 0),
        _wp(285, meet + [0.1, 0, lift], pick_right, 0),
        _wp(340, meet + [near, 0, lift], pick_right, 0),
        _wp(400, meet + [near, 0, lift], pick_right, 0),
    ]
    return left, right


def insertion_reward(physics) -> float:
    """gym-aloha's stages: 1 both grippers touch, 2 both lift, 3 peg meets socket aloft, 4 peg touches pin."""
    pairs = contact_pairs(physics)
    if touching(pairs, "red_peg", "pin"):
        return 4.0
    left = any(touching(pairs, wall, LEFT_FINGER) for wall in SOCKET_WALLS)
    right = touching(pairs, "red_peg", RIGHT_FINGER)
    lifted = not touching(pairs, "red_peg", "table") and not any(
        touching(pairs, wall, "table") for wall in SOCKET_WALLS
    )
    if lifted and touching(pairs, "red_peg", SOCKET_WALLS):
        return 3.0
    if left and right:
        return 2.0 if lifted else 1.0
    return 0.0


def _insertion_poses(seed: int) -> np.ndarray:
    return np.concatenate(sample_insertion_pose(seed))


TRANSFER_CUBE = AlohaTask(
    name="transfer_cube",
    description="Pick up the cube with the right arm and transfer it to the left arm.",
    objects=("red_box",),
    joint_scene=GYM_ALOHA_ASSETS / "bimanual_viperx_transfer_cube.xml",
    mocap_scene=GYM_ALOHA_ASSETS / "bimanual_viperx_end_effector_transfer_cube.xml",
    sample_object_poses=sample_box_pose,
    plan=transfer_cube_plan,
    make_reward=stateless(transfer_cube_reward),
)

INSERTION = AlohaTask(
    name="insertion",
    description="Insert the peg into the socket.",
    objects=("peg", "socket"),
    joint_scene=GYM_ALOHA_ASSETS / "bimanual_viperx_insertion.xml",
    mocap_scene=GYM_ALOHA_ASSETS / "bimanual_viperx_end_effector_insertion.xml",
    sample_object_poses=_insertion_poses,
    plan=insertion_plan,
    make_reward=stateless(insertion_reward),
)

TASKS: dict[str, AlohaTask] = {task.name: task for task in (TRANSFER_CUBE, INSERTION)}


def get_task(name: str) -> AlohaTask:
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(f"Unknown ALOHA task {name!r}; known tasks: {sorted(TASKS)}.") from None


# The memory-dependent tasks (put-back, swap) are built from the definitions above and add
# themselves to TASKS; imported last for that reason.
from lerobot_chronos.sim import memory_tasks as _memory_tasks  # noqa: E402, F401
