"""What every recorder of this package shares: seeds tried in order, successful episodes written to a new
LeRobotDataset v3 that appears at ``root`` only once complete, a summary, and the console-script wrapper.

Crash safety (``staging.staged_directory``): the dataset is written into a hidden temporary folder beside
``root`` and moved to ``root`` only after ``finalize()``, so ``root`` either holds a complete dataset or does
not exist. An existing ``root`` is refused unless ``overwrite`` (it is then replaced only once the new dataset
is complete, and kept if the final rename fails). A run killed outright leaves a ``.<name>.partial-*`` folder
beside ``root`` that nothing reads; the next recording to the same ``root`` deletes it. There is no resume:
recording is cheap.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import datasets
from lerobot.datasets import LeRobotDataset
from lerobot.utils.constants import OBS_IMAGES
from tqdm import tqdm

from lerobot_chronos.staging import staged_directory

logger = logging.getLogger(__name__)

SIDECAR = "meta/chronos_sim.json"  # how the dataset was made: task, seeds, cameras, versions


@dataclass
class RecordSummary:
    root: str
    repo_id: str
    task: str
    num_episodes: int
    num_frames: int
    seeds: list[int]  # seed of each kept episode, in episode order
    failed_seeds: list[int]  # seeds whose episode did not succeed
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
            f"  seeds skipped (failed): {_ranges(self.failed_seeds) or 'none'}",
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


def record_episodes(
    task: str,
    root: str | Path,
    repo_id: str,
    fps: int,
    features: dict[str, dict],
    robot_type: str,
    episode_frames: Callable[[int], Iterable[dict] | None],
    sidecar: Callable[[list[int], list[int]], dict],
    num_episodes: int = 50,
    start_seed: int = 0,
    max_attempts: int | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> RecordSummary:
    """Try seeds ``start_seed, start_seed + 1, ...`` until ``num_episodes`` succeed; write them to ``root``.

    Args:
        task: task name, for the progress bar and the summary.
        features: the dataset's features; images of ``dtype: video`` are encoded by LeRobot (``use_videos``).
        episode_frames: ``seed -> frames`` of the episode (dicts for ``LeRobotDataset.add_frame``, produced
            lazily if images are rendered), or None when the seed's episode failed.
        sidecar: ``(kept seeds, failed seeds) -> dict`` written to ``SIDECAR``.
        max_attempts: seeds tried at most (default ``2 * num_episodes``); reaching it raises.
        overwrite: replace an existing ``root`` once the new dataset is complete.
    """
    root = Path(root).expanduser().resolve()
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
    videos = any(f["dtype"] == "video" for f in features.values())
    has_images = videos or any(f["dtype"] == "image" for f in features.values())
    dataset, completed = None, False
    kept, failed, num_frames = [], [], 0
    start = time.perf_counter()
    with staged_directory(root, overwrite) as staging:
        try:
            dataset = LeRobotDataset.create(
                repo_id=repo_id,
                fps=fps,
                features=features,
                root=staging,
                robot_type=robot_type,
                use_videos=videos,
                image_writer_threads=4 if has_images else 0,
                video_backend="pyav",  # LeRobot's decoder for reading back, which a recording never does
            )
            seed = start_seed
            with tqdm(total=num_episodes, desc=f"recording {task}", unit="episode", disable=not progress) as bar:
                while len(kept) < num_episodes:
                    if len(kept) + len(failed) >= max_attempts:
                        raise RuntimeError(
                            f"Only {len(kept)} of {num_episodes} episodes succeeded in {max_attempts} seeds "
                            f"({start_seed}-{seed - 1}); raise --max-attempts or check the task's script."
                        )
                    frames = episode_frames(seed)
                    if frames is None:
                        failed.append(seed)
                    else:
                        for frame in frames:
                            dataset.add_frame(frame)
                            num_frames += 1
                        dataset.save_episode()
                        kept.append(seed)
                        bar.update(1)
                    bar.set_postfix(seed=seed, failed=len(failed))
                    seed += 1
            dataset.finalize()
            (staging / SIDECAR).write_text(json.dumps(sidecar(kept, failed), indent=2) + "\n")
            _remove_empty_dirs(staging / "images")  # PNGs are in the parquet files or encoded into videos by now
            completed = True
        finally:
            if not completed:
                logger.warning("Recording did not complete; %s was not written.", root)
                if dataset is not None:
                    dataset.finalize()  # stops the image writer threads; their files are discarded with staging
    return RecordSummary(
        root=str(root),
        repo_id=repo_id,
        task=task,
        num_episodes=len(kept),
        num_frames=num_frames,
        seeds=kept,
        failed_seeds=failed,
        seconds=time.perf_counter() - start,
    )


def camera_features(cameras: Sequence[str], image_height: int, image_width: int, video: bool) -> dict[str, dict]:
    """The LeRobotDataset features of the cameras, ``observation.images.<camera>``: PNG images, or video."""
    return {
        f"{OBS_IMAGES}.{camera}": {
            "dtype": "video" if video else "image",
            "shape": (image_height, image_width, 3),
            "names": ["height", "width", "channel"],
        }
        for camera in cameras
    }


def check_video(video: bool, cameras: Sequence[str]) -> None:
    """``video`` stores camera images: refused without a camera, before anything is written."""
    if video and not cameras:
        raise ValueError("video stores camera images: give cameras (--cameras top) with it.")


def add_recorder_arguments(parser: argparse.ArgumentParser, repo_id_help: str, image_size: tuple[int, int]) -> None:
    """The arguments every recorder CLI takes; ``recorder_kwargs`` turns them into keyword arguments.
    --repo-id defaults to None: each recorder's ``record_dataset`` derives its default (``repo_id_help`` says it).
    """
    add = parser.add_argument
    add("--root", type=Path, required=True, help="dataset folder to create (must not exist)")
    add("--repo-id", help=repo_id_help)
    add("--num-episodes", type=int, default=50, help="successful episodes to keep (default: 50)")
    add("--start-seed", type=int, default=0, help="first seed; the next ones follow (default: 0)")
    add("--max-attempts", type=int, help="seeds to try at most (default: 2 x --num-episodes)")
    add("--cameras", nargs="*", default=[], metavar="CAMERA", help="e.g. top (default: none, no rendering)")
    add("--image-size", type=int, nargs=2, default=image_size, metavar=("H", "W"),
        help=f"default: {image_size[0]} {image_size[1]}")
    add("--environment-state", action=argparse.BooleanOptionalAction, default=True,
        help="record observation.environment_state (default: on); --no-environment-state, as the hub datasets")
    add("--video", action="store_true",
        help="store the camera images as AV1 video, as LeRobot's hub datasets do (default: PNG images)")
    add("--overwrite", action="store_true", help="replace an existing --root once done")
    add("--no-progress", action="store_true", help="hide the progress bar")


def recorder_kwargs(args: argparse.Namespace) -> dict:
    """The ``add_recorder_arguments`` arguments as keyword arguments of a recorder's ``record_dataset``."""
    return {
        "root": args.root,
        "repo_id": args.repo_id,
        "num_episodes": args.num_episodes,
        "start_seed": args.start_seed,
        "max_attempts": args.max_attempts,
        "cameras": args.cameras,
        "image_height": args.image_size[0],
        "image_width": args.image_size[1],
        "environment_state": args.environment_state,
        "video": args.video,
        "overwrite": args.overwrite,
        "progress": not args.no_progress,
    }


def _remove_empty_dirs(folder: Path) -> None:
    if not folder.is_dir():
        return
    for sub in sorted(folder.rglob("*"), key=lambda p: len(p.parts), reverse=True):
        if sub.is_dir() and not any(sub.iterdir()):
            sub.rmdir()
    if not any(folder.iterdir()):
        folder.rmdir()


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


def run_recorder_cli(prog: str, root: Path, record: Callable[[], RecordSummary]) -> int:
    """A recorder console script's exit code: 0 with the summary logged, 1 with the error (an existing root, a bad
    argument, no space or no permission), 130 on Ctrl-C."""
    datasets.disable_progress_bars()  # one bar per saved episode otherwise
    with _cli_logging():
        try:
            summary = record()
        except (OSError, ValueError, RuntimeError) as err:
            logger.error("%s: %s", prog, err)
            return 1
        except KeyboardInterrupt:
            logger.error("%s: interrupted; nothing was written to %s.", prog, root)
            return 130
        logger.info(summary.describe())
    return 0
