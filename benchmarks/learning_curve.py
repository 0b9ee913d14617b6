"""Success against optimizer steps and against training wall time, every policy of one task and one kind of input
on one figure, from the curve files that ``task_success --save-every N --curve`` writes (one point per evaluated
checkpoint, with its 95% Wilson interval as the error bar). State-only curves by default; ``--camera`` plots the
curves trained from the camera instead (rows ``<policy>-top...``).

    .venv/bin/python -m benchmarks.learning_curve --task transfer_cube --out outputs/benchmarks/curve_transfer_cube.png
    .venv/bin/python -m benchmarks.learning_curve --task transfer_cube --camera --out outputs/benchmarks/curve_top.png

Needs matplotlib (the ``bench`` extra).
"""

import argparse
import json
from pathlib import Path

import matplotlib

from benchmarks.common import wilson_interval

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

RESULTS = Path(__file__).parent / "results"


def from_camera(curve: dict) -> bool:
    """Whether the curve's policy saw a camera (its observations name an image key) rather than object poses."""
    return "observation.images" in curve["observations"]


def load_curves(task: str, results: Path = RESULTS, camera: bool = False) -> list[dict]:
    """Every curve file of ``task`` from the camera (``camera``) or from the state: its policy, schedule, batch,
    and points sorted by step."""
    curves = [json.loads(p.read_text()) for p in sorted(results.glob(f"curve_{task}_*steps.json"))]
    curves = [curve for curve in curves if from_camera(curve) == camera]
    for curve in curves:
        curve["points"] = sorted(curve["points"], key=lambda p: p["step"])
    return curves


def curve_label(curve: dict) -> str:
    """The policy, its batch and schedule, and how far a run still training (or interrupted) has been evaluated."""
    last = curve["points"][-1]["step"]
    partial = "" if last >= curve["train_steps"] else f", evaluated to step {last}"
    return f"{curve['policy']} ({curve['batch_size']} per step, {curve['train_steps']}-step schedule{partial})"


def plot(curves: list[dict], out: Path) -> None:
    if not curves:
        raise SystemExit("No curve files to plot: run task_success with --save-every N --curve first.")
    figure, (by_steps, by_time) = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for curve in curves:
        points = curve["points"]
        n = curve["eval_episodes"]
        success = [p["success_percent"] for p in points]
        bounds = [wilson_interval(round(s * n / 100), n) for s in success]
        error = [[s - 100 * low for s, (low, _) in zip(success, bounds)],
                 [100 * high - s for s, (_, high) in zip(success, bounds)]]
        label = curve_label(curve)
        by_steps.errorbar([p["step"] for p in points], success, yerr=error, marker="o", capsize=3, label=label)
        hours = [None if p["train_seconds"] is None else p["train_seconds"] / 3600 for p in points]
        by_time.errorbar(hours, success, yerr=error, marker="o", capsize=3, label=label)
    task = curves[0]["task"]
    by_steps.set(xlabel="optimizer steps", ylabel=f"success over {curves[0]['eval_episodes']} episodes (%)",
                 ylim=(-2, 102), title=f"{task}: success against steps")
    by_time.set(xlabel="training wall time (hours)", title=f"{task}: success against training time")
    by_steps.legend(fontsize=8)
    for axis in (by_steps, by_time):
        axis.grid(alpha=0.3)
    machines = "; ".join(sorted({curve["machine"] for curve in curves}))
    figure.text(0.01, 0.01, f"machine: {machines}", fontsize=7)
    figure.tight_layout(rect=(0, 0.04, 1, 1))
    figure.savefig(out, dpi=120)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True)
    parser.add_argument("--camera", action="store_true", help="the curves trained from the camera, not the state")
    parser.add_argument("--results", type=Path, default=RESULTS, help="where the curve files are")
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = parser.parse_args(argv)
    plot(load_curves(args.task, args.results, args.camera), args.out)
    print(args.out)


if __name__ == "__main__":
    main()
