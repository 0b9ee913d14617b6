"""ACT's two sim tasks on gym-aloha's scenes: transfer_cube and insertion.

The scripts follow the waypoint schedules of ACT's scripted policies (Zhao et al., 2023,
"Learning Fine-Grained Bimanual Manipulation with Low-Cost Hardware", sim tasks), with one change
noted at ``INSERTION_MEET_OFFSET``. The rewards follow gym-aloha's stage rewards, so that success
here is success in ``--env.type=aloha``. What the fields of a task mean: ``task_types``.
"""

from __future__ import annotations

import numpy as np

from lerobot_chronos.sim.task_types import (
    GYM_ALOHA_ASSETS,
    AlohaTask,
    InitialState,
    Waypoint,
    contact_pairs,
    quat_about_axis,
    stateless,
    touching,
)


def _wp(t: int, xyz, quat, gripper: float) -> Waypoint:
    return Waypoint(t, np.asarray(xyz, dtype=np.float64), np.asarray(quat, dtype=np.float64), float(gripper))


LEFT_FINGER = "vx300s_left/10_left_gripper_finger"
RIGHT_FINGER = "vx300s_right/10_right_gripper_finger"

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


# gym-aloha's pose samplers, so that a seed builds the same scene here and in --env.type=aloha. Imported
# when called: importing gym_aloha registers its gym envs, and defining a task must load nothing.
def transfer_cube_poses(seed: int) -> np.ndarray:
    from gym_aloha.utils import sample_box_pose

    return sample_box_pose(seed)


def insertion_poses(seed: int) -> np.ndarray:
    from gym_aloha.utils import sample_insertion_pose

    return np.concatenate(sample_insertion_pose(seed))


TRANSFER_CUBE = AlohaTask(
    name="transfer_cube",
    description="Pick up the cube with the right arm and transfer it to the left arm.",
    objects=("red_box",),
    joint_scene=GYM_ALOHA_ASSETS / "bimanual_viperx_transfer_cube.xml",
    mocap_scene=GYM_ALOHA_ASSETS / "bimanual_viperx_end_effector_transfer_cube.xml",
    sample_object_poses=transfer_cube_poses,
    plan=transfer_cube_plan,
    make_reward=stateless(transfer_cube_reward),
)

INSERTION = AlohaTask(
    name="insertion",
    description="Insert the peg into the socket.",
    objects=("peg", "socket"),
    joint_scene=GYM_ALOHA_ASSETS / "bimanual_viperx_insertion.xml",
    mocap_scene=GYM_ALOHA_ASSETS / "bimanual_viperx_end_effector_insertion.xml",
    sample_object_poses=insertion_poses,
    plan=insertion_plan,
    make_reward=stateless(insertion_reward),
)
