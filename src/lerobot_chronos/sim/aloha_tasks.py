"""The registry of ALOHA tasks: every task of this package by name, where the recorder (``--task``),
``--env.type=chronos_aloha`` (``--env.task``), ``gym_env`` and the benchmarks look them up.

- ``transfer_cube``, ``insertion``: ACT's sim tasks (``act_tasks``);
- ``put_back``, ``put_back_long`` (the same after a 6 s hold), ``swap``: tasks whose right action depends on
  the past (``memory_tasks``).

To add a task, define an ``AlohaTask`` (``task_types``) and list it in ``TASKS``. Importing this module
loads no simulator.
"""

from __future__ import annotations

from lerobot_chronos.sim.act_tasks import INSERTION, TRANSFER_CUBE
from lerobot_chronos.sim.memory_tasks import PUT_BACK, PUT_BACK_LONG, SWAP
from lerobot_chronos.sim.task_types import AlohaTask

TASKS: dict[str, AlohaTask] = {task.name: task for task in (TRANSFER_CUBE, INSERTION, PUT_BACK, PUT_BACK_LONG, SWAP)}


def get_task(name: str) -> AlohaTask:
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(f"Unknown ALOHA task {name!r}; known tasks: {sorted(TASKS)}.") from None
