"""README's results figure: success with its 95% Wilson interval, Chronos against LeRobot's ACT and Diffusion Policy,
state only and from the camera, one bar per headline result file (several files of one bar are training seeds,
pooled). Each bar is labelled with its episodes and optimizer steps; memory tasks show their chance level.

    .venv/bin/python -m benchmarks.results_figure --out benchmarks/results/success_overview.png
"""

import argparse
import json
from pathlib import Path

import matplotlib

from benchmarks.common import wilson_interval
from lerobot_chronos.sim.env_configs import CHANCE_LEVELS

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

RESULTS = Path(__file__).parent / "results"
# (panel, task, bar label, result file stems pooled into the bar)
HEADLINE = [
    ("state", "transfer_cube", "Chronos", ["transfer_cube_chronos_1000steps"]),
    ("state", "transfer_cube", "ACT", ["transfer_cube_act_1000steps"]),
    ("state", "transfer_cube", "Diffusion", ["transfer_cube_diffusion_1000steps"]),
    ("state", "insertion", "Chronos (3 seeds)", ["insertion_chronos_3000steps", "insertion_chronos-seed1_3000steps",
                                                 "insertion_chronos-seed2_3000steps"]),
    ("state", "insertion", "ACT", ["insertion_act_1000steps"]),
    ("state", "insertion", "Diffusion", ["insertion_diffusion_1000steps"]),
    ("state", "hidden_goal_maze", "Chronos (K = 1)", ["hidden_goal_maze_chronos-k1_15000steps"]),
    ("state", "hidden_goal_maze", "ACT", ["hidden_goal_maze_act_1000steps"]),
    ("state", "hidden_goal_maze", "Diffusion", ["hidden_goal_maze_diffusion_2000steps"]),
    ("camera", "transfer_cube", "Chronos", ["transfer_cube_chronos-top_2000steps"]),
    ("camera", "transfer_cube", "ACT (equal compute)", ["transfer_cube_act-top_400steps"]),
    ("camera", "insertion", "Chronos", ["insertion_chronos-top_2000steps"]),
    ("camera", "put_back", "Chronos", ["put_back_chronos-k1-h100-top_4000steps"]),
    ("camera", "put_back", "Chronos (6-frame window)", ["put_back_chronos-k1-h100-window6x50-top_4000steps"]),
    ("camera", "put_back", "Chronos without history", ["put_back_chronos-k1-h100-markovian-top_4000steps"]),
    ("camera", "put_back_long", "Chronos", ["put_back_long_chronos-k1-h100-top_4000steps"]),
    ("camera", "put_back_long", "Chronos (6-frame window)", ["put_back_long_chronos-k1-h100-window6x50-top_4000steps"]),
    ("camera", "put_back_long", "Chronos without history", ["put_back_long_chronos-k1-h100-markovian-top_4000steps"]),
    ("camera", "swap", "Chronos", ["swap_chronos-k1-h100-top_4000steps"]),
    ("camera", "swap", "Chronos (6-frame window)", ["swap_chronos-k1-h100-window6x50-top_4000steps"]),
    ("camera", "swap", "Chronos without history", ["swap_chronos-k1-h100-markovian-top_4000steps"]),
    ("camera", "hidden_goal_maze", "Chronos (backbone 120x120)", ["hidden_goal_maze_chronos-k1-h100-top-img120x120_10000steps"]),
    ("camera", "hidden_goal_maze", "Chronos without history (120x120)",
     ["hidden_goal_maze_chronos-k1-h100-markovian-top-img120x120_10000steps"]),
]
COLOURS = {"Chronos": "tab:blue", "ACT": "tab:orange", "Diffusion": "tab:green"}


def bar(stems: list[str], results: Path = RESULTS) -> dict:
    """Successes, episodes and steps of the pooled result files."""
    rows = [json.loads((results / f"{stem}.json").read_text()) for stem in stems]
    successes = sum(round(r["success_percent"] * r["eval_episodes"] / 100) for r in rows)
    episodes = sum(r["eval_episodes"] for r in rows)
    steps = sorted({r["train_steps"] for r in rows})
    return {"successes": successes, "episodes": episodes, "steps": steps}


def plot(out: Path, results: Path = RESULTS) -> None:
    panels = [p for p in ("state", "camera") if any(h[0] == p for h in HEADLINE)]
    heights = [sum(h[0] == p for h in HEADLINE) for p in panels]
    figure, axes = plt.subplots(len(panels), 1, figsize=(8, 0.32 * sum(heights) + 1.6),
                                gridspec_kw={"height_ratios": heights})
    for axis, panel in zip(axes, panels, strict=True):
        rows = [h for h in HEADLINE if h[0] == panel]
        for y, (_, task, name, stems) in enumerate(rows):
            b = bar(stems, results)
            rate = 100 * b["successes"] / b["episodes"]
            low, high = wilson_interval(b["successes"], b["episodes"])
            colour = COLOURS[name.split()[0]]
            axis.barh(y, rate, color=colour, alpha=0.45 if any(w in name for w in ("without", "equal", "window")) else 0.9,
                      xerr=[[rate - 100 * low], [100 * high - rate]], capsize=3)
            steps = "/".join(map(str, b["steps"]))
            axis.text(101, y, f"{rate:.0f}%  ({b['successes']}/{b['episodes']}, {steps} steps)", va="center", fontsize=7)
            if task in CHANCE_LEVELS:
                axis.plot([100 * CHANCE_LEVELS[task]] * 2, [y - 0.4, y + 0.4], color="black", linewidth=1)
        axis.set_yticks(range(len(rows)), [f"{task}: {name}" for _, task, name, _ in rows], fontsize=7)
        axis.invert_yaxis()
        axis.set_xlim(0, 100)
        axis.set_title("state only (joints + object poses)" if panel == "state" else
                       "from the camera (top camera + joints, hub format)", fontsize=9)
        axis.grid(axis="x", alpha=0.3)
    axes[-1].set_xlabel("success (%), 95% Wilson interval; black tick: chance of the remembered choice")
    figure.tight_layout()
    figure.subplots_adjust(right=0.78)
    figure.savefig(out, dpi=120)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = parser.parse_args(argv)
    plot(args.out)
    print(args.out)


if __name__ == "__main__":
    main()
