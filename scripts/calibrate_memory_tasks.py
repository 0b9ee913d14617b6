"""Fit the replay compensation of the memory tasks: ``memory_tasks.CORRECTIONS``.

The joint-space replay stops short of the expert's grasp and release points by up to 3 cm,
depending on where the arm came from (see ``memory_tasks.move_waypoints``). ``replay_errors``
measures, over a few seeds and every start layout, where the replayed arm grasps and where the
blocks land against the plan; ``calibrate`` offsets the expert's commands by those errors in
fixed-point rounds. Run it after changing a memory task's pads, timing or scenes, and paste the
printed entries into ``CORRECTIONS``::

    .venv/bin/python scripts/calibrate_memory_tasks.py --task put_back   # about 15 minutes per task on one core
    .venv/bin/python scripts/calibrate_memory_tasks.py --task swap

It starts from the current ``CORRECTIONS``, so on an unchanged task it reproduces them. ``--check`` fits
nothing: it prints where the blocks land with the current ones, on seeds they were not fitted on::

    .venv/bin/python scripts/calibrate_memory_tasks.py --task put_back --check --seeds $(seq 100 129)
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import mujoco as mj
import numpy as np

from lerobot_chronos.sim.aloha_scripted import joint_environment, mocap_environment, scripted_episode
from lerobot_chronos.sim.aloha_tasks import get_task
from lerobot_chronos.sim.memory_tasks import (
    CORRECTIONS,
    FIRST_APPROACH,
    GRASP_Z,
    MOVE,
    SPECS,
    Corrections,
    home_frames,
    move_starts,
    nearest_pad,
    with_variant,
    yaw,
)
from lerobot_chronos.sim.task_types import AlohaTask


def with_corrections(task: AlohaTask, corrections: Corrections) -> AlohaTask:
    plan = SPECS[task.name].plan
    return dataclasses.replace(task, plan=lambda start: plan(start, corrections))


class ReplayErrors(NamedTuple):
    """The replay against the plan (``replay_errors``)."""

    pick: dict[str, np.ndarray]  # source pad -> (n, 3): grasp point (m) when the fingers start closing
    place: dict[tuple[str, str], np.ndarray]  # (source, target) -> (n, 3): landing x, y (m) and yaw (rad)


def replay_errors(task: AlohaTask, seeds: Sequence[int]) -> ReplayErrors:
    """Where the replayed arm grasps and where the blocks land, minus the plan, over ``seeds`` and every layout.

    Landing is measured at the end of the rest after each move.
    """
    spec = SPECS[task.name]
    mocap_env, joint_env = mocap_environment(task), joint_environment(task)
    # The grasp point (the right mocap frame) in the right gripper link's frame, from the weld.
    model = mocap_env.physics.model
    (weld,) = (
        eq
        for eq in np.flatnonzero(model.eq_type == mj.mjtEq.mjEQ_WELD)
        if model.eq_obj1id[eq] == model.body("mocap_right").id
    )
    offset, offset_quat = np.zeros(3), np.zeros(4)
    mj.mju_negPose(offset, offset_quat, model.eq_data[weld, 3:6], model.eq_data[weld, 6:10])
    fk = joint_env.physics.copy()

    def grasp_point(qpos: np.ndarray) -> np.ndarray:
        fk.data.qpos[:] = qpos
        fk.forward()
        link = "vx300s_right/gripper_link"
        return fk.named.data.xpos[link] + fk.named.data.xmat[link].reshape(3, 3) @ offset

    pick: dict[str, list[np.ndarray]] = {}
    place: dict[tuple[str, str], list[np.ndarray]] = {}
    to_grasp = MOVE.approach + MOVE.descend + MOVE.settle
    for variant in range(spec.variants):
        forced = with_variant(task, variant)
        for seed in seeds:
            replay = scripted_episode(forced, seed, mocap_env, joint_env).replay
            poses = replay.exact_object_poses
            start = poses[0]
            steps = zip(spec.moves(start), move_starts(task.name), home_frames(task.name), strict=True)
            for k, ((block, move), begin, frame) in enumerate(steps):
                xy = start[7 * block : 7 * block + 2]
                offset_xy = xy - spec.pads[nearest_pad(xy, spec.pads)]
                grasp_frame = begin + to_grasp + (FIRST_APPROACH if k == 0 else 0)
                planned_grasp = np.r_[spec.pads[move.source] + offset_xy, GRASP_Z]
                pick.setdefault(move.source, []).append(grasp_point(replay.qpos[grasp_frame]) - planned_grasp)
                landed = poses[min(frame, len(poses) - 1), 7 * block : 7 * block + 7]
                error = np.r_[landed[:2] - (spec.pads[move.target] + offset_xy), yaw(landed[3:])]
                place.setdefault(tuple(move), []).append(error)
    return ReplayErrors(
        pick={key: np.stack(value) for key, value in pick.items()},
        place={key: np.stack(value) for key, value in place.items()},
    )


SEEDS = tuple(range(16))  # per start layout: the landings' means to about 0.2 mm (their spread is 0.2-0.7 mm)


def calibrate(
    name: str, corrections: Corrections, seeds: Sequence[int] = SEEDS, pick_rounds: int = 3, place_rounds: int = 4
) -> Corrections:
    """Fit ``Corrections`` for task ``name`` by fixed-point rounds, starting from ``corrections``.

    First the grasp points' y (the fingers close along y: an off-centre grasp pushes and tilts
    the block), then the landing x, y and yaw. A move's landing inherits the error of the moves
    before it, so later moves settle a round later. Zero corrections converge too, in more rounds.
    """
    task = get_task(name)
    pick = {pad: value.copy() for pad, value in corrections.pick.items()}
    place = {move: value.copy() for move, value in corrections.place.items()}
    for _ in range(pick_rounds):
        errors = replay_errors(with_corrections(task, Corrections(pick, place)), seeds)
        for pad, error in errors.pick.items():
            pick[pad][1] -= error[:, 1].mean()
    for _ in range(place_rounds):
        errors = replay_errors(with_corrections(task, Corrections(pick, place)), seeds)
        for move, error in errors.place.items():
            place[move] -= error.mean(axis=0)
    return Corrections(pick, place)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True, choices=sorted(SPECS))
    parser.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS), help="seeds replayed per round (default: 0-15)")
    parser.add_argument("--check", action="store_true",
                        help="fit nothing: print each move's landing error with the current corrections")
    args = parser.parse_args(argv)
    if args.check:
        errors = replay_errors(get_task(args.task), args.seeds)
        print(f"{args.task}, seeds {args.seeds[0]}-{args.seeds[-1]}: landing minus plan, mean (std) of x, y (mm), yaw (deg)")
        for move, error in errors.place.items():
            scaled = error * [1000, 1000, np.degrees(1)]
            print(f"    {move}: " + ", ".join(f"{m:+.2f} ({s:.2f})" for m, s in zip(scaled.mean(0), scaled.std(0))))
        return
    fitted = calibrate(args.task, CORRECTIONS, args.seeds)
    sources = {move.source for move in _moves(args.task)}
    print("pick={")
    for pad in (pad for pad in SPECS[args.task].pads if pad in sources):
        print(f'    "{pad}": np.array({_rounded(fitted.pick[pad])}),')
    print("},\nplace={")
    for move in _moves(args.task):
        print(f"    {tuple(move)}: np.array({_rounded(fitted.place[tuple(move)])}),")
    print("},")


def _moves(name: str) -> list:
    """Every move of task ``name`` over its start layouts, in order, each once."""
    spec = SPECS[name]
    moves = [move for variant in range(spec.variants) for _, move in spec.moves(spec.poses(0, variant))]
    return list(dict.fromkeys(moves))


def _rounded(values: np.ndarray) -> list[float]:
    return [round(float(v), 4) for v in values]


if __name__ == "__main__":
    main()
