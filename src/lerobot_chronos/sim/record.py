"""Record scripted ALOHA demonstrations as a LeRobotDataset v3: ``lerobot-chronos-record``.

Examples::

    # state only (no rendering, about a second per episode on a 2-core CPU)
    lerobot-chronos-record --task transfer_cube --num-episodes 50 --root data/transfer_cube

    # with the top camera at 240x320, fast render quality, without object poses
    lerobot-chronos-record --task insertion --num-episodes 50 --root data/insertion_top \\
        --cameras top --image-size 240 320 --no-environment-state

Episodes come from ``aloha_scripted.scripted_episode``: seeds ``start_seed, start_seed + 1, ...``
are tried in order and an episode is kept only if its joint-space replay reaches the task's
maximum reward, until ``num_episodes`` are kept (or ``max_attempts`` seeds were tried, which is
an error). Seed ``s`` is the scene ``reset(seed=s)`` builds in ``--env.type=chronos_aloha`` and in
gym-aloha, so evaluate on seeds the recording did not use.

Features use the names of LeRobot's ALOHA datasets, so one training command serves both:
``observation.state`` (14,) and ``action`` (14,) float32, ``observation.images.<camera>``
(H, W, 3) stored as PNG (``dtype: image``, no video codec), plus
``observation.environment_state`` (7 x n_objects,) float32 unless ``--no-environment-state``.
``meta/chronos_sim.json`` records how the dataset was made (task, kept and skipped seeds,
cameras, image size, render quality, versions).

Crash safety: the dataset is written into a hidden temporary folder beside ``root`` and moved to
``root`` only after ``finalize()``, so ``root`` either holds a complete dataset or does not exist.
An existing ``root`` is refused unless ``--overwrite`` (it is then replaced only once the new
dataset is complete). A run killed outright can leave a ``.<name>.partial-*`` folder beside
``root``; nothing reads it and it can be deleted. There is no resume: recording is cheap.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import datasets
import numpy as np
from lerobot.datasets import LeRobotDataset
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE
from tqdm import tqdm

from lerobot_chronos.sim.aloha_scripted import (
    WELD_TORQUESCALE,
    Replay,
    joint_environment,
    load_physics,
    mocap_environment,
    scripted_episode,
    set_configuration,
)
from lerobot_chronos.sim.aloha_tasks import FPS, MOTOR_NAMES, TASKS, AlohaTask, get_task
from lerobot_chronos.sim.rendering import RENDER_QUALITIES, CameraRig, RenderQuality

logger = logging.getLogger(__name__)

ROBOT_TYPE = "aloha"
SIDECAR = "meta/chronos_sim.json"


def dataset_features(
    task: AlohaTask,
    cameras: Sequence[str] = (),
    image_height: int = 480,
    image_width: int = 640,
    environment_state: bool = True,
) -> dict[str, dict]:
    """LeRobotDataset features of a recording (LeRobot's ALOHA names; images as PNG)."""
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (14,), "names": list(MOTOR_NAMES)},
        ACTION: {"dtype": "float32", "shape": (14,), "names": list(MOTOR_NAMES)},
    }
    if environment_state:
        features[OBS_ENV_STATE] = {
            "dtype": "float32",
            "shape": (task.env_state_dim,),
            "names": task.env_state_names,
        }
    for camera in cameras:
        features[f"{OBS_IMAGES}.{camera}"] = {
            "dtype": "image",
            "shape": (image_height, image_width, 3),
            "names": ["height", "width", "channel"],
        }
    return features


@dataclass
class RecordSummary:
    root: str
    repo_id: str
    task: str
    num_episodes: int
    num_frames: int
    seeds: list[int]  # seed of each kept episode, in episode order
    failed_seeds: list[int]  # seeds whose replay did not succeed
    seconds: float

    @property
    def success_rate(self) -> float:
        return len(self.seeds) / (len(self.seeds) + len(self.failed_seeds))

    def describe(self) -> str:
        tried = len(self.seeds) + len(self.failed_seeds)
        lines = [
            f"Recorded {self.num_episodes} {self.task} episodes ({self.num_frames} frames) to {self.root}",
            f"  scripted successes: {len(self.seeds)}/{tried} seeds tried ({100 * self.success_rate:.0f}%)",
            f"  seeds kept: {_ranges(self.seeds)}",
            f"  seeds skipped (failed replay): {_ranges(self.failed_seeds) or 'none'}",
            f"  time: {self.seconds:.1f} s, {self.seconds / max(tried, 1):.2f} s per episode tried",
            f"  load with: LeRobotDataset({self.repo_id!r}, root={self.root!r})",
        ]
        return "\n".join(lines)


def _ranges(values: Sequence[int]) -> str:
    """[0, 1, 2, 5] -> '0-2, 5'."""
    parts, start = [], None
    for i, v in enumerate(values):
        if start is None:
            start = v
        if i + 1 == len(values) or values[i + 1] != v + 1:
            parts.append(str(start) if start == v else f"{start}-{v}")
            start = None
    return ", ".join(parts)


def record_dataset(
    task: str | AlohaTask,
    root: str | Path,
    repo_id: str | None = None,
    num_episodes: int = 50,
    start_seed: int = 0,
    max_attempts: int | None = None,
    cameras: Sequence[str] = (),
    image_height: int = 480,
    image_width: int = 640,
    render_quality: RenderQuality = "fast",
    environment_state: bool = True,
    overwrite: bool = False,
    progress: bool = True,
) -> RecordSummary:
    """Record ``num_episodes`` successful scripted episodes of ``task`` into a new dataset at ``root``.

    Args:
        task: a name of ``aloha_tasks.TASKS``, or an ``AlohaTask``.
        root: dataset folder; must not exist unless ``overwrite``.
        repo_id: LeRobot repo id stored in the metadata; default ``local/aloha_sim_<task>_scripted``.
        num_episodes: episodes to keep.
        start_seed: first seed tried; later seeds follow consecutively.
        max_attempts: seeds tried at most (default ``2 * num_episodes``); reaching it raises.
        cameras: scene cameras to record as ``observation.images.<camera>``; none: no rendering.
        image_height, image_width: image size (at most 480 x 640, the scenes' offscreen buffer).
        render_quality: ``fast`` or ``stock`` (see ``rendering.py``).
        environment_state: record ``observation.environment_state`` (object poses).
        overwrite: replace an existing ``root`` once the new dataset is complete.
        progress: show a progress bar.
    """
    spec = task if isinstance(task, AlohaTask) else get_task(task)
    root = Path(root).expanduser().resolve()
    repo_id = repo_id or f"local/aloha_sim_{spec.name}_scripted"
    max_attempts = max_attempts if max_attempts is not None else 2 * num_episodes
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be at least 1, got {num_episodes}.")
    if max_attempts < num_episodes:
        raise ValueError(f"max_attempts ({max_attempts}) must be at least num_episodes ({num_episodes}).")
    if start_seed < 0:
        raise ValueError(f"start_seed must be non-negative, got {start_seed}.")
    if root.exists() and not overwrite:
        raise FileExistsError(
            f"{root} already exists. Choose another --root, or pass --overwrite to replace it "
            "once the new recording is complete."
        )
    if render_quality not in RENDER_QUALITIES:
        raise ValueError(f"render quality must be one of {RENDER_QUALITIES}, got {render_quality!r}.")
    cameras = list(cameras)
    render = _image_renderer(spec, cameras, image_height, image_width, render_quality) if cameras else None

    root.parent.mkdir(parents=True, exist_ok=True)
    holder = Path(tempfile.mkdtemp(prefix=f".{root.name}.partial-", dir=root.parent))
    staging = holder / root.name
    dataset = None
    completed = False
    start = time.perf_counter()
    try:
        dataset = LeRobotDataset.create(
            repo_id=repo_id,
            fps=FPS,
            features=dataset_features(spec, cameras, image_height, image_width, environment_state),
            root=staging,
            robot_type=ROBOT_TYPE,
            use_videos=False,
            image_writer_threads=4 if cameras else 0,
        )
        mocap_env, joint_env = mocap_environment(spec), joint_environment(spec)
        kept, failed = [], []
        seed = start_seed
        bar = tqdm(total=num_episodes, desc=f"recording {spec.name}", unit="episode", disable=not progress)
        with bar:
            while len(kept) < num_episodes:
                if len(kept) + len(failed) >= max_attempts:
                    raise RuntimeError(
                        f"Only {len(kept)} of {num_episodes} episodes succeeded in {max_attempts} seeds "
                        f"({start_seed}-{seed - 1}); raise --max-attempts or check the task's script."
                    )
                episode = scripted_episode(spec, seed, mocap_env=mocap_env, joint_env=joint_env)
                if episode.success:
                    _write_episode(dataset, spec, episode.replay, render, environment_state)
                    kept.append(seed)
                    bar.update(1)
                else:
                    failed.append(seed)
                bar.set_postfix(seed=seed, failed=len(failed))
                seed += 1
        dataset.finalize()
        sidecar = {
            "task": spec.name,
            "description": spec.description,
            "seeds": kept,
            "failed_seeds": failed,
            "episode_length": spec.episode_length,
            "fps": FPS,
            "cameras": cameras,
            "image_height": image_height if cameras else None,
            "image_width": image_width if cameras else None,
            "render_quality": render_quality if cameras else None,
            "environment_state": environment_state,
            "weld_torquescale": WELD_TORQUESCALE,
            "versions": {name: version(name) for name in ("lerobot", "gym-aloha", "mujoco", "dm-control")},
        }
        (staging / SIDECAR).write_text(json.dumps(sidecar, indent=2) + "\n")
        _remove_empty_dirs(staging / "images")  # PNGs are embedded into the parquet files by now
        _move_into_place(staging, root, overwrite)
        completed = True
    finally:
        try:
            if not completed:
                logger.warning("Recording did not complete; %s was not written.", root)
                if dataset is not None:
                    dataset.finalize()  # stops the image writer threads; their files are discarded below
        finally:
            shutil.rmtree(holder, ignore_errors=True)

    return RecordSummary(
        root=str(root),
        repo_id=repo_id,
        task=spec.name,
        num_episodes=len(kept),
        num_frames=len(kept) * spec.episode_length,
        seeds=kept,
        failed_seeds=failed,
        seconds=time.perf_counter() - start,
    )


def _image_renderer(
    spec: AlohaTask, cameras: list[str], height: int, width: int, quality: RenderQuality
) -> Callable[[np.ndarray], dict[str, np.ndarray]]:
    """qpos -> {camera: image}. Images are rendered after a successful replay, from its configurations."""
    physics = load_physics(spec.joint_scene, spec.asset_dirs)
    rig = CameraRig(physics, cameras, height, width, quality)

    def render(qpos: np.ndarray) -> dict[str, np.ndarray]:
        set_configuration(physics, qpos)
        return rig.render()

    return render


def _write_episode(
    dataset: LeRobotDataset,
    spec: AlohaTask,
    replay: Replay,
    render: Callable[[np.ndarray], dict[str, np.ndarray]] | None,
    environment_state: bool,
) -> None:
    """Add one replayed episode; ``render(qpos)`` gives the frame's images, or is None for state only."""
    for t in range(len(replay.actions)):
        frame = {
            OBS_STATE: replay.states[t].astype(np.float32),
            ACTION: replay.actions[t].astype(np.float32),
            "task": spec.description,
        }
        if environment_state:
            frame[OBS_ENV_STATE] = replay.env_states[t].astype(np.float32)
        if render is not None:
            for camera, image in render(replay.qpos[t]).items():
                frame[f"{OBS_IMAGES}.{camera}"] = image
        dataset.add_frame(frame)
    dataset.save_episode()


def _remove_empty_dirs(folder: Path) -> None:
    if not folder.is_dir():
        return
    for sub in sorted(folder.rglob("*"), key=lambda p: len(p.parts), reverse=True):
        if sub.is_dir() and not any(sub.iterdir()):
            sub.rmdir()
    if not any(folder.iterdir()):
        folder.rmdir()


def _move_into_place(staging: Path, root: Path, overwrite: bool) -> None:
    if root.exists():
        if not overwrite:  # appeared while recording
            raise FileExistsError(f"{root} appeared while recording; the new dataset was discarded.")
        old = staging.parent / f"{root.name}.replaced"
        os.replace(root, old)
    os.replace(staging, root)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lerobot-chronos-record",
        description=(
            "Record scripted ALOHA demonstrations (ACT's recipe: end-effector waypoints replayed in joint "
            "space, failed replays skipped) as a LeRobotDataset v3. Headless rendering uses MUJOCO_GL=egl "
            "unless MUJOCO_GL is set."
        ),
    )
    add = parser.add_argument
    add("--task", choices=sorted(TASKS), default="transfer_cube", help="default: transfer_cube")
    add("--root", type=Path, required=True, help="dataset folder to create (must not exist)")
    add("--repo-id", help="repo id in the metadata (default: local/aloha_sim_<task>_scripted)")
    add("--num-episodes", type=int, default=50, help="successful episodes to keep (default: 50)")
    add("--start-seed", type=int, default=0, help="first seed; the next ones follow (default: 0)")
    add("--max-attempts", type=int, help="seeds to try at most (default: 2 x --num-episodes)")
    add("--cameras", nargs="*", default=[], metavar="CAMERA", help="e.g. top (default: none, no rendering)")
    add("--image-size", type=int, nargs=2, default=(480, 640), metavar=("H", "W"), help="default: 480 640")
    add("--render-quality", choices=RENDER_QUALITIES, default="fast", help="default: fast")
    add(
        "--environment-state",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="record observation.environment_state, the object poses (default: on)",
    )
    add("--overwrite", action="store_true", help="replace an existing --root once done")
    add("--no-progress", action="store_true", help="hide the progress bar")
    return parser


@contextlib.contextmanager
def _cli_logging():
    """Send this package's INFO messages to stdout while the CLI runs (the root logger shows WARNING+)."""
    package = logging.getLogger("lerobot_chronos")
    handler = logging.StreamHandler(sys.stdout)
    handler.setFormatter(logging.Formatter("%(message)s"))
    saved = package.level, package.propagate
    package.addHandler(handler)
    package.setLevel(logging.INFO)
    package.propagate = False
    try:
        yield
    finally:
        package.removeHandler(handler)
        package.setLevel(saved[0])
        package.propagate = saved[1]


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    datasets.disable_progress_bars()  # one bar per saved episode otherwise
    with _cli_logging():
        return run_recorder_cli(
            "lerobot-chronos-record",
            args.root,
            lambda: record_dataset(
                task=args.task,
                root=args.root,
                repo_id=args.repo_id,
                num_episodes=args.num_episodes,
                start_seed=args.start_seed,
                max_attempts=args.max_attempts,
                cameras=args.cameras,
                image_height=args.image_size[0],
                image_width=args.image_size[1],
                render_quality=args.render_quality,
                environment_state=args.environment_state,
                overwrite=args.overwrite,
                progress=not args.no_progress,
            ),
        )


def run_recorder_cli(prog: str, root: Path, record: Callable[[], RecordSummary]) -> int:
    """A recorder console script's exit code: 0 with the summary logged, 1 with the error, 130 on Ctrl-C."""
    try:
        summary = record()
    except (FileExistsError, ValueError, RuntimeError) as err:
        logger.error("%s: %s", prog, err)
        return 1
    except KeyboardInterrupt:
        logger.error("%s: interrupted; nothing was written to %s.", prog, root)
        return 130
    logger.info(summary.describe())
    return 0


if __name__ == "__main__":
    sys.exit(main())
