"""What a scripted bimanual ALOHA task is: the types every task definition uses, and helpers they share.

A task is plain data plus three functions, so that defining one loads no simulator (this module
imports numpy and importlib only; the physics lives in ``aloha_scripted.py``):

- ``sample_object_poses(seed)``: the free-joint poses of the task's objects,
  ``qpos[16:]`` of the scene, ``(7 * len(objects),)`` as ``(x, y, z, qw, qx, qy, qz)`` per
  object. The same seed gives the same scene in the end-effector and the joint-space
  simulation, in the recorder and in ``lerobot-eval``.
- ``plan(start)``: the scripted expert. From the initial state (both mocap poses and the object
  poses) it returns one list of ``Waypoint`` per arm; ``aloha_scripted.ScriptedExpert``
  interpolates between them (positions and gripper linearly, orientations by slerp).
- ``make_reward(initial_object_poses)``: called at every reset; returns the per-step reward
  ``physics -> float`` for that episode. A closure may keep episode memory (for tasks whose
  success depends on the past, e.g. "put it back where it was"); ACT's tasks need none.
  An episode succeeds when the reward reaches ``max_reward``.

Poses are in the world frame, metres, quaternions ``(w, x, y, z)`` as in MuJoCo. A mocap pose
is the pose of the ``mocap_left`` / ``mocap_right`` body, which the scene's weld keeps at a
fixed offset ahead of the gripper link (about 13.5 cm, between the fingers): waypoints place
that point. The mocap frame of either arm is level and points from its base towards the table
centre when its quaternion is ``(1, 0, 0, 0)``.

The tasks themselves are defined in ``act_tasks`` (transfer_cube, insertion) and ``memory_tasks``
(put_back, put_back_long, swap), and listed in one registry, ``aloha_tasks.TASKS``; a new task is added there.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.resources.abc import Traversable
from importlib.util import find_spec
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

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


def _package_folder(package: str, folder: str) -> Path:
    """``importlib.resources.files(package) / folder`` for a package installed as files, found without
    importing it (importing gym_aloha registers its gym envs: defining a task must not)."""
    spec = find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        raise ImportError(f"The ALOHA tasks need the {package!r} package: pip install 'lerobot[aloha]'.")
    return Path(next(iter(spec.submodule_search_locations))) / folder


GYM_ALOHA_ASSETS: Traversable = _package_folder("gym_aloha", "assets")  # its arms, table and scenes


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
        name: key in ``aloha_tasks.TASKS``, used by ``--task`` / ``--env.task``.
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
