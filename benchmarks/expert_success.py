"""Success rate of the scripted experts over a range of seeds (the figures quoted in docs/results.md).

    .venv/bin/python -m benchmarks.expert_success --task put_back --seeds 100
    .venv/bin/python -m benchmarks.expert_success --task hidden_goal_maze --seeds 200
"""

import argparse

from lerobot_chronos.sim.aloha_scripted import joint_environment, mocap_environment, scripted_episode
from lerobot_chronos.sim.aloha_tasks import TASKS, get_task
from lerobot_chronos.sim.hidden_goal_maze.env import HiddenGoalMazeEnv
from lerobot_chronos.sim.hidden_goal_maze.expert import expert_episode


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True, choices=[*sorted(TASKS), "hidden_goal_maze"])
    parser.add_argument("--seeds", type=int, default=50, help="seeds 0 .. N-1")
    args = parser.parse_args(argv)
    if args.task == "hidden_goal_maze":
        env = HiddenGoalMazeEnv()
        failed = [s for s in range(args.seeds) if not expert_episode(s, env=env).success]
    else:
        task = get_task(args.task)
        mocap, joint = mocap_environment(task), joint_environment(task)
        failed = [s for s in range(args.seeds) if not scripted_episode(task, s, mocap, joint).success]
    print(f"{args.task}: {args.seeds - len(failed)}/{args.seeds} expert successes over seeds 0-{args.seeds - 1}; failed seeds: {failed}")


if __name__ == "__main__":
    main()
