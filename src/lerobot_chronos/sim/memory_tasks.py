"""ALOHA tasks whose right action depends on the past: put-back, put-back after a long hold, and swap.

Chronos targets observation aliasing (paper, eq. aliasing): moments whose observations match
while the expert acts differently, so that only the history tells them apart. These tasks
create such moments by construction, on gym-aloha's arms and table; the right arm does all the
work and the left one stays at its start pose.

- ``put_back``: a red block starts on one of three origin pads. The arm carries it to the middle
  pad, goes home and waits there, then carries it back to the pad it came from. Once the block
  sits on the middle pad nothing shows where it came from: the origin pads look alike, and
  ``observation.environment_state`` is the block's pose only (the pads are fixed, and not
  observed), reported like the joints at a real sensor's resolution (``PUT_BACK_SENSORS``).
  Putting it down on a wrong origin pad ends any chance of success. Chance level of
  the remembered choice: 1/3.
- ``swap``: a red and a blue block sit on pads 0 and 1 (in either order), the buffer pad is
  empty. Red goes to the buffer, blue to red's pad, red to blue's pad, the arm going home between
  moves. The scene at home after the first move of one layout (red on the buffer, blue on pad 1,
  pad 0 empty) is the scene after the second move of the other layout; the expert then moves blue
  in the first case and red in the second. Red must move first (the reward checks it): without
  that rule a memoryless policy could always swap by moving the blocks round the three pads.
  Chance level of the remembered choice: 1/2.
- ``put_back_long``: put-back with a 6 s rest at home instead of 2.4 s, so that the last frame
  showing the origin lies further back from the choice than a window of 6 frames 1 s apart reaches
  (eq. window_policy; ``PUT_BACK_LONG_REST``).

All follow the recipe of ``task_types`` (end-effector waypoints, replayed in joint space by
``aloha_scripted``) and are listed in ``aloha_tasks.TASKS``, so the recorder
(``lerobot-chronos-record --task put_back``) and ``--env.type=chronos_aloha --env.task=swap``
serve them unchanged.

Only the history may tell the aliased moments apart, so their scenes must not depend on it:

- each block keeps its offset from its pad's centre (``OFFSET_RANGE``, drawn per episode) when
  it is moved, so a block placed by the arm sits where it could have started;
- blocks start unrotated, and the expert puts them down unrotated;
- between moves the arm goes to a fixed home pose, always the same way, and rests there until it
  has settled (``PUT_BACK_REST``, ``SWAP_REST``, 120 steps): the aliased moments are the ends of these
  rests. The replayed arm creeps on for about 100 steps after it arrives (0.04 rad over the first
  75, 1.4 mrad over the next 50, then under 0.1 mrad); after shorter rests (30 and 18 steps) the
  top camera, through the policy's frozen encoder, told swap's layouts apart almost without error
  and put-back's origins above chance, from the arm's settling and blocks landing up to a
  millimetre apart (``benchmarks/camera_aliasing.py``, ``tests/test_camera_aliasing.py``);
- the arm that does not work holds its start joints (``aloha_scripted.run_expert``);
- the joint-space replay's tracking error is compensated (``move_waypoints``, ``Corrections``),
  so that blocks land where planned whichever pad they came from: put-back's first move lands
  within 0.2 mm of the plan on average from each origin (spread 0.2-0.7 mm; seeds 100-129, which
  the corrections, fitted on seeds 0-15, did not see: ``scripts/calibrate_memory_tasks.py --check``,
  ``benchmarks/results/replay_landing_put_back.txt``).
  ``scripts/calibrate_memory_tasks.py`` measures what is left and fits the corrections;
  ``tests/test_memory_tasks.py`` bounds it.

Episodes: put-back 390 steps (the expert succeeds by step 352 on seed 0), put-back-long 570 (by 532),
swap 630 (by 596), at 50 Hz. Expert success, joint-space replay, measured with
``python -m benchmarks.expert_success``: 100/100 on seeds 0-99 for each of the three (MuJoCo 3.8.1,
dm-control 1.0.41).

Scene files (``assets/aloha_*.xml``) include gym-aloha's arms and table by file name and are
loaded with gym-aloha's asset folder, like the built-in tasks. The pad positions are the
constants below; a test checks the scenes against them.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping, Sequence
from importlib.resources import files
from typing import NamedTuple

import numpy as np

from lerobot_chronos.sim.task_types import (
    AlohaTask,
    InitialState,
    RewardFn,
    SensorResolution,
    Waypoint,
    contact_pairs,
    quat_about_axis,
    touching,
)

ASSETS = files("lerobot_chronos.sim") / "assets"

# Pads, (x, y) in metres, within the right arm's reach (gym-aloha's transfer-cube range).
PUT_BACK_PADS: dict[str, np.ndarray] = {
    "origin_0": np.array([0.01, 0.5]),  # the origin pads lie 13 cm around the middle one
    "origin_1": np.array([0.075, 0.387]),
    "origin_2": np.array([0.075, 0.613]),
    "middle": np.array([0.14, 0.5]),
}
PUT_BACK_ORIGINS = ("origin_0", "origin_1", "origin_2")
SWAP_PADS: dict[str, np.ndarray] = {
    "pad_0": np.array([0.02, 0.42]),
    "pad_1": np.array([0.02, 0.58]),
    "buffer": np.array([0.16, 0.5]),
}


def pad_geom(name: str) -> str:
    """The scene geom that paints pad ``name`` on the table."""
    return name if name.startswith("pad_") else f"pad_{name}"


BLOCK_HALF_SIZE = 0.02  # the blocks are 4 cm cubes, like gym-aloha's
OFFSET_RANGE = 0.01  # a block starts up to 1 cm (in x and in y) from its pad's centre
ON_PAD_RADIUS = 0.025  # a block whose centre is this close to a pad's centre is on that pad
RESTING_Z = BLOCK_HALF_SIZE + 0.005  # centre at most this high: standing on the table, not tilted

FINGERS = tuple(f"vx300s_{arm}/10_{finger}_gripper_finger" for arm in ("left", "right") for finger in ("left", "right"))

# ---------------------------------------------------------------------------------------------
# One scripted move: pick a block from one pad, place it on another, go home.

PICK_QUAT = quat_about_axis([0, 1, 0], -60)  # right gripper pitched down, fingers closing along y
HOVER = 0.06  # the grasp point travels this high above its grasp / release height
# Commanded heights of the grasp point (the mocap frame, between the fingers) when grasping and
# releasing; the block's centre is at 0.02. The replayed arm stops 4-11 mm higher (see below).
GRASP_Z = 0.026
PLACE_Z = 0.036
OPEN, CLOSED = 1.0, 0.0  # normalised gripper openings
# Home, where the arm waits between moves: above the pads, gripper pitched as for a grasp. Not the
# start pose: on the way there the wrist passes a singular configuration (wrist angle 0, forearm
# roll and wrist rotate aligned), and the expert's arm, pulled by the weld, would come back with
# those two joints wound up by up to +-2.4 rad, differently after different moves.
HOME_XYZ = np.array([0.10, 0.5, 0.15])
# Home is always reached from this point beside it, nearer the robot than every pad: the arm's
# joints, which lag their targets (see move_waypoints), then reverse and settle the same way
# whichever pad the arm comes from. From a point beyond the pads they would not: after the
# swap's second move the shoulder still differed by 0.03 rad at the end of the rest.
HOME_APPROACH = np.array([0.10, -0.08, 0.06])
FIRST_APPROACH = 8  # extra steps for the first approach, which starts from the start pose


class Corrections(NamedTuple):
    """Offsets of the expert's commands that make the joint-space replay grasp and place as planned.

    ``pick``: source pad -> (dx, dy) added to the grasp point. ``place``: (source pad, target pad)
    -> (dx, dy, dyaw) added to the release point and to the gripper's heading (radians) while it
    carries the block there. Measured and fitted by ``scripts/calibrate_memory_tasks.py``.
    """

    pick: dict[str, np.ndarray]
    place: dict[tuple[str, str], np.ndarray]


# `python scripts/calibrate_memory_tasks.py --task put_back` (or swap) reproduces these (seeds 0-15), about 15
# minutes per task on one core.
CORRECTIONS = Corrections(
    pick={
        "origin_0": np.array([0.0, -0.0001]),
        "origin_1": np.array([0.0, -0.0126]),
        "origin_2": np.array([0.0, 0.0123]),
        "middle": np.array([0.0, 0.0001]),
        "pad_0": np.array([0.0, -0.0108]),
        "pad_1": np.array([0.0, 0.0105]),
        "buffer": np.array([0.0, 0.0002]),
    },
    place={
        ("origin_0", "middle"): np.array([-0.005, -0.0003, -0.0028]),
        ("origin_1", "middle"): np.array([-0.007, 0.0112, -0.0102]),
        ("origin_2", "middle"): np.array([-0.0069, -0.012, 0.0042]),
        ("middle", "origin_0"): np.array([-0.004, -0.0005, -0.0018]),
        ("middle", "origin_1"): np.array([-0.0007, -0.0119, 0.0217]),
        ("middle", "origin_2"): np.array([-0.0012, 0.0114, -0.0269]),
        ("pad_0", "buffer"): np.array([-0.0054, 0.0112, -0.005]),
        ("pad_1", "buffer"): np.array([-0.0055, -0.0118, -0.0011]),
        ("pad_1", "pad_0"): np.array([-0.0035, -0.0098, 0.0243]),
        ("pad_0", "pad_1"): np.array([-0.004, 0.0094, -0.0303]),
        ("buffer", "pad_0"): np.array([-0.0014, -0.0104, 0.0213]),
        ("buffer", "pad_1"): np.array([-0.0016, 0.0099, -0.0275]),
    },
)


class MoveTiming(NamedTuple):
    """Control steps of each segment of one pick-and-place move (50 Hz).

    The joint-space fingers follow their commands several steps late and close slowly (about
    0.03 of their range per step), hence ``grasp`` + ``hold`` before the lift.
    """

    approach: int = 16  # home -> above the block, gripper opening (early: the fingers lag)
    descend: int = 10
    settle: int = 8  # still, gripper open: the replayed arm creeps on after stopping
    grasp: int = 16  # gripper closing
    hold: int = 6
    lift: int = 8
    carry: int = 20  # -> above the target
    lower: int = 8
    release: int = 8  # gripper opening
    rise: int = 6
    leave: int = 6  # -> HOME_APPROACH beside home, gripper closing
    home: int = 12  # -> home

    @property
    def total(self) -> int:
        return sum(self)


MOVE = MoveTiming()


class Move(NamedTuple):
    """Carry a block from pad ``source`` to pad ``target``, keeping its offset from the pad's centre."""

    source: str
    target: str


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions (w, x, y, z): rotate by ``b``, then by ``a``."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def yaw(quat: np.ndarray) -> float:
    """Rotation about the vertical of a nearly upright body's quaternion (w, x, y, z), radians."""
    return float(2 * np.arctan2(quat[3], quat[0]))


def block_pose(xy: Sequence[float]) -> np.ndarray:
    """Free-joint pose (x, y, z, qw, qx, qy, qz) of an unrotated block standing at ``xy``."""
    return np.array([xy[0], xy[1], BLOCK_HALF_SIZE, 1.0, 0.0, 0.0, 0.0])


def move_waypoints(
    t: int,
    home: np.ndarray,
    source: np.ndarray,
    target: np.ndarray,
    pick_offset: np.ndarray,
    place_offset: np.ndarray,
    timing: MoveTiming = MOVE,
    departure: np.ndarray | None = None,
) -> list[Waypoint]:
    """Right-arm waypoints of one move that starts at step ``t`` with the arm at ``home`` (mocap pose (7,)).

    ``source`` and ``target`` are the block's centre (x, y) before and after. The offsets are
    those of ``Corrections``. The arm leaves from ``departure`` (default ``home``). The list
    leaves out the waypoint at ``t`` itself and ends at home, gripper closed, at ``t + timing.total``.

    Replay compensation: the replay (``aloha_scripted.replay``) servos the joints to the
    configurations the expert reached, and joint friction makes them stop short, by up to 3 cm
    at the grasp point depending on where the arm came from, and creep on afterwards. A
    dataset's block must still land where planned to about a millimetre, whatever its history,
    or its place on the middle pad would tell which pad it came from. So the arm waits at the
    grasp point before closing (``settle``), always returns home the same way
    (``HOME_APPROACH``), and the expert's grasp and release commands are offset per pad and per
    move by the replay's measured error (``Corrections``): in the end-effector scene the expert
    grasps slightly off-centre, so that the replay grasps centred.
    """
    up = np.array([0.0, 0.0, HOVER])
    grasp = np.r_[source + pick_offset, GRASP_Z]
    release = np.r_[target + place_offset[:2], PLACE_Z]
    place_quat = quat_multiply(quat_about_axis([0, 0, 1], np.rad2deg(place_offset[2])), PICK_QUAT)
    departure = home if departure is None else departure
    segments = [
        (timing.approach // 2, (departure[:3] + grasp + up) / 2, PICK_QUAT, OPEN),  # open early: the fingers lag
        (timing.approach - timing.approach // 2, grasp + up, PICK_QUAT, OPEN),
        (timing.descend, grasp, PICK_QUAT, OPEN),
        (timing.settle, grasp, PICK_QUAT, OPEN),
        (timing.grasp, grasp, PICK_QUAT, CLOSED),
        (timing.hold, grasp, PICK_QUAT, CLOSED),
        (timing.lift, grasp + up, PICK_QUAT, CLOSED),
        (timing.carry, release + up, place_quat, CLOSED),
        (timing.lower, release, place_quat, CLOSED),
        (timing.release, release, place_quat, OPEN),
        (timing.rise, release + up, place_quat, OPEN),
        (timing.leave, home[:3] + HOME_APPROACH, home[3:], CLOSED),
        (timing.home, home[:3], home[3:], CLOSED),
    ]
    waypoints = []
    for steps, xyz, quat, gripper in segments:
        t += steps
        waypoints.append(Waypoint(t, np.asarray(xyz, dtype=np.float64), np.asarray(quat, dtype=np.float64), gripper))
    return waypoints


def moves_plan(
    start: InitialState,
    pads: Mapping[str, np.ndarray],
    blocks: Sequence[np.ndarray],
    moves: Sequence[tuple[int, Move]],
    rest: int,
    corrections: Corrections,
) -> tuple[list[Waypoint], list[Waypoint]]:
    """Both arms' waypoints: the right arm makes ``moves`` (block index, move), resting ``rest`` steps after each.

    ``blocks`` are the blocks' start positions (x, y); each keeps its offset from its pad. The
    left arm holds its start pose.
    """
    home = np.r_[HOME_XYZ, PICK_QUAT]
    offsets = [np.asarray(xy) - pads[nearest_pad(xy, pads)] for xy in blocks]
    right = [Waypoint(0, start.right[:3].copy(), start.right[3:].copy(), CLOSED)]
    for block, move in moves:
        source, target = pads[move.source] + offsets[block], pads[move.target] + offsets[block]
        pick, place = corrections.pick[move.source], corrections.place[tuple(move)]
        if len(right) == 1:  # the first move leaves from the start pose, further away
            first = MOVE._replace(approach=MOVE.approach + FIRST_APPROACH)
            right += move_waypoints(0, home, source, target, pick, place, first, departure=start.right)
        else:
            right += move_waypoints(right[-1].t, home, source, target, pick, place)
        right.append(Waypoint(right[-1].t + rest, home[:3].copy(), home[3:].copy(), CLOSED))
    left = [Waypoint(0, start.left[:3].copy(), start.left[3:].copy(), CLOSED)]
    return left, right


def nearest_pad(xy: np.ndarray, pads: Mapping[str, np.ndarray]) -> str:
    return min(pads, key=lambda name: float(np.linalg.norm(pads[name] - np.asarray(xy)[:2])))


def stands_on(xyz: np.ndarray, pad_xy: np.ndarray) -> bool:
    """Whether a block centred at ``xyz`` stands upright on the pad at ``pad_xy``."""
    return bool(np.linalg.norm(xyz[:2] - pad_xy) < ON_PAD_RADIUS and xyz[2] < RESTING_Z)


def rests_on_pad(physics, pairs: set[frozenset[str]], block: str, pad_xy: np.ndarray) -> bool:
    """Whether ``block`` stands upright on the pad at ``pad_xy``, released by both grippers."""
    return stands_on(physics.named.data.xpos[block], pad_xy) and not touching(pairs, block, FINGERS)


# ---------------------------------------------------------------------------------------------
# Put-back.

PUT_BACK_REST = 120  # steps at home with the block on the middle pad, the arm settling: the aliased stretch
PUT_BACK_EPISODE_LENGTH = 390
# Joints in ALOHA's encoder steps (Dynamixel, 4096 counts per turn), the block's pose to 1 mm and
# 0.01: at the simulator's precision the resting block's tilt and height (0.25 deg, 0.1 mm) and the
# arm's joints told the origins apart in the recorded demonstrations.
PUT_BACK_SENSORS = SensorResolution(state=2 * np.pi / 4096, position=0.001, orientation=0.01)


def put_back_poses(seed: int, origin: int | None = None) -> np.ndarray:
    """The block's start pose for ``seed``: on a random origin pad (or origin pad ``origin``), at a random offset.

    The offset is drawn after the pad whatever ``origin`` is, so forcing the origin keeps the offset.
    """
    rng = np.random.default_rng(seed)
    drawn = int(rng.integers(len(PUT_BACK_ORIGINS)))
    offset = rng.uniform(-OFFSET_RANGE, OFFSET_RANGE, size=2)
    pad = PUT_BACK_ORIGINS[drawn if origin is None else origin]
    return block_pose(PUT_BACK_PADS[pad] + offset)


def put_back_origin(object_poses: np.ndarray) -> str:
    """The origin pad of a put-back scene: what the expert remembers."""
    return nearest_pad(object_poses[:2], {name: PUT_BACK_PADS[name] for name in PUT_BACK_ORIGINS})


def put_back_moves(object_poses: np.ndarray) -> list[tuple[int, Move]]:
    origin = put_back_origin(object_poses)
    return [(0, Move(origin, "middle")), (0, Move("middle", origin))]


def put_back_plan(
    start: InitialState, corrections: Corrections = CORRECTIONS, rest: int = PUT_BACK_REST
) -> tuple[list[Waypoint], list[Waypoint]]:
    moves = put_back_moves(start.objects)
    return moves_plan(start, PUT_BACK_PADS, [start.objects[:2]], moves, rest, corrections)


class PutBackStage(NamedTuple):
    """Stages of the put-back reward; the reward is the stage reached so far."""

    LEFT_ORIGIN: int = 1  # the block is no longer on its origin pad
    ON_MIDDLE: int = 2  # then stands, released, on the middle pad
    LEFT_MIDDLE: int = 3  # then leaves it
    BACK: int = 4  # then stands, released, on its origin pad: success


PUT_BACK_STAGES = PutBackStage()


def make_put_back_reward(initial_object_poses: np.ndarray) -> RewardFn:
    """Reward with episode memory: the stage reached so far (``PutBackStage``).

    Putting the block down on a wrong origin pad after the middle one locks the reward at
    ``LEFT_MIDDLE``: the choice is made once, so trying the pads in turn cannot succeed.
    """
    origin = put_back_origin(initial_object_poses)
    wrong = [PUT_BACK_PADS[name] for name in PUT_BACK_ORIGINS if name != origin]
    stage, failed = 0, False

    def reward(physics) -> float:
        nonlocal stage, failed
        pairs = contact_pairs(physics)
        if stage == 0 and not rests_on_pad(physics, pairs, "block", PUT_BACK_PADS[origin]):
            stage = PUT_BACK_STAGES.LEFT_ORIGIN
        elif stage == PUT_BACK_STAGES.LEFT_ORIGIN and rests_on_pad(physics, pairs, "block", PUT_BACK_PADS["middle"]):
            stage = PUT_BACK_STAGES.ON_MIDDLE
        elif stage == PUT_BACK_STAGES.ON_MIDDLE and not rests_on_pad(physics, pairs, "block", PUT_BACK_PADS["middle"]):
            stage = PUT_BACK_STAGES.LEFT_MIDDLE
        elif stage == PUT_BACK_STAGES.LEFT_MIDDLE and not failed:
            if any(rests_on_pad(physics, pairs, "block", pad) for pad in wrong):
                failed = True
            elif rests_on_pad(physics, pairs, "block", PUT_BACK_PADS[origin]):
                stage = PUT_BACK_STAGES.BACK
        return float(stage)

    return reward


PUT_BACK = AlohaTask(
    name="put_back",
    description="Move the block to the middle pad, then put it back on the pad it came from.",
    objects=("block",),
    joint_scene=ASSETS / "aloha_put_back.xml",
    mocap_scene=ASSETS / "aloha_put_back_end_effector.xml",
    sample_object_poses=put_back_poses,
    plan=put_back_plan,
    make_reward=make_put_back_reward,
    max_reward=float(PUT_BACK_STAGES.BACK),
    episode_length=PUT_BACK_EPISODE_LENGTH,
    sensor_resolution=PUT_BACK_SENSORS,
)

# Put-back after a long hold: the same scene, expert and reward, with the rest at home made 300 steps
# (6 s) instead of 120, longer than the window of past frames LeRobot users can pick (6 frames 1 s
# apart, eq. window_policy, a span of 250 steps). Measured on seed 0 from the three origins: the
# observations agree to the sensors' resolution from step 136 (the arm back home after the first
# move) to step 473, in the second move's descent to the block, after which they depend on the
# origin; a window at step 473 reaches back to step 223, inside the stretch. In ``put_back`` the
# stretch is steps 136-293, and a window at step 293 reaches back to step 43, when the block is
# still on its way from the origin.
PUT_BACK_LONG_REST = 300
PUT_BACK_LONG_EPISODE_LENGTH = PUT_BACK_EPISODE_LENGTH + PUT_BACK_LONG_REST - PUT_BACK_REST
put_back_long_plan = functools.partial(put_back_plan, rest=PUT_BACK_LONG_REST)


PUT_BACK_LONG = dataclasses.replace(
    PUT_BACK,
    name="put_back_long",
    description="Move the block to the middle pad, wait six seconds, then put it back on the pad it came from.",
    plan=put_back_long_plan,
    episode_length=PUT_BACK_LONG_EPISODE_LENGTH,
)

# ---------------------------------------------------------------------------------------------
# Swap.

SWAP_LAYOUTS: tuple[tuple[str, str], ...] = (("pad_0", "pad_1"), ("pad_1", "pad_0"))  # (red's pad, blue's pad)
SWAP_REST = 120
SWAP_EPISODE_LENGTH = 630


def swap_poses(seed: int, layout: int | None = None) -> np.ndarray:
    """Red then blue block poses for ``seed``: a random layout (or ``SWAP_LAYOUTS[layout]``), random offsets.

    The offsets are drawn after the layout whatever ``layout`` is, so forcing it keeps them.
    """
    rng = np.random.default_rng(seed)
    drawn = int(rng.integers(len(SWAP_LAYOUTS)))
    offsets = rng.uniform(-OFFSET_RANGE, OFFSET_RANGE, size=(2, 2))
    red, blue = SWAP_LAYOUTS[drawn if layout is None else layout]
    return np.concatenate([block_pose(SWAP_PADS[red] + offsets[0]), block_pose(SWAP_PADS[blue] + offsets[1])])


def swap_layout(object_poses: np.ndarray) -> tuple[str, str]:
    """(red's pad, blue's pad) of a swap scene."""
    return nearest_pad(object_poses[0:2], SWAP_PADS), nearest_pad(object_poses[7:9], SWAP_PADS)


def swap_moves(object_poses: np.ndarray) -> list[tuple[int, Move]]:
    red, blue = swap_layout(object_poses)
    return [(0, Move(red, "buffer")), (1, Move(blue, red)), (0, Move("buffer", blue))]


def swap_plan(start: InitialState, corrections: Corrections = CORRECTIONS) -> tuple[list[Waypoint], list[Waypoint]]:
    blocks = [start.objects[0:2], start.objects[7:9]]
    return moves_plan(start, SWAP_PADS, blocks, swap_moves(start.objects), SWAP_REST, corrections)


def make_swap_reward(initial_object_poses: np.ndarray) -> RewardFn:
    """Reward with episode memory: 1 red on the buffer, 2 blue on red's pad, 4 swapped (success).

    Red must leave its pad first; if blue does, the reward stays 0 for the rest of the episode.
    """
    red_start, blue_start = (SWAP_PADS[name] for name in swap_layout(initial_object_poses))
    order_checked, failed = False, False

    def reward(physics) -> float:
        nonlocal order_checked, failed
        pairs = contact_pairs(physics)
        if not order_checked:
            red_home = rests_on_pad(physics, pairs, "red_block", red_start)
            blue_home = rests_on_pad(physics, pairs, "blue_block", blue_start)
            if not (red_home and blue_home):  # the first block has left its pad
                order_checked, failed = True, red_home  # failed if it was blue
        if failed:
            return 0.0
        red_swapped = rests_on_pad(physics, pairs, "red_block", blue_start)
        blue_swapped = rests_on_pad(physics, pairs, "blue_block", red_start)
        if red_swapped and blue_swapped:
            return 4.0
        if blue_swapped:
            return 2.0
        return 1.0 if rests_on_pad(physics, pairs, "red_block", SWAP_PADS["buffer"]) else 0.0

    return reward


SWAP = AlohaTask(
    name="swap",
    description="Swap the red and blue blocks through the buffer pad, moving red first.",
    objects=("red_block", "blue_block"),
    joint_scene=ASSETS / "aloha_swap.xml",
    mocap_scene=ASSETS / "aloha_swap_end_effector.xml",
    sample_object_poses=swap_poses,
    plan=swap_plan,
    make_reward=make_swap_reward,
    max_reward=4.0,
    episode_length=SWAP_EPISODE_LENGTH,
)

# ---------------------------------------------------------------------------------------------
# The structure of an episode: forced start layouts (the env's `variant` option), the tests, the calibration.


class MemoryTaskSpec(NamedTuple):
    """How a memory task's episode unfolds."""

    pads: dict[str, np.ndarray]
    moves: Callable[[np.ndarray], list[tuple[int, Move]]]  # start object poses -> [(block index, move)]
    rest: int  # steps at home after each move
    variants: int  # start layouts: origin pads (put-back) or block layouts (swap)
    poses: Callable[[int, int], np.ndarray]  # (seed, variant) -> start object poses
    plan: Callable[[InitialState, Corrections], tuple[list[Waypoint], list[Waypoint]]]


SPECS: dict[str, MemoryTaskSpec] = {
    "put_back": MemoryTaskSpec(PUT_BACK_PADS, put_back_moves, PUT_BACK_REST, 3, put_back_poses, put_back_plan),
    "put_back_long": MemoryTaskSpec(
        PUT_BACK_PADS, put_back_moves, PUT_BACK_LONG_REST, 3, put_back_poses, put_back_long_plan
    ),
    "swap": MemoryTaskSpec(SWAP_PADS, swap_moves, SWAP_REST, 2, swap_poses, swap_plan),
}


def move_starts(name: str) -> list[int]:
    """Step at which each move starts; the first one at 0, from the start pose."""
    spec = SPECS[name]
    n_moves = len(spec.moves(spec.poses(0, 0)))
    return [0] + [FIRST_APPROACH + k * (MOVE.total + spec.rest) for k in range(1, n_moves)]


def home_frames(name: str) -> list[int]:
    """Frame index at the end of the rest at home after each move: the aliased moments."""
    return [start - 1 for start in move_starts(name)[1:]] + [
        FIRST_APPROACH + len(move_starts(name)) * (MOVE.total + SPECS[name].rest) - 1
    ]


def with_variant(task: AlohaTask, variant: int) -> AlohaTask:
    """``task`` with its start layout forced to ``variant``; the offsets still come from the seed."""
    poses = SPECS[task.name].poses
    return dataclasses.replace(task, sample_object_poses=lambda seed: poses(seed, variant))
