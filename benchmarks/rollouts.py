"""Closed-loop episodes of a trained policy on the memory tasks (put-back, swap, the hidden-goal maze), as
memory_choices, memory_probe and representation_figure run them: each task's env capped as ``lerobot-eval``
runs it, what an episode must remember, and the episode loop, optionally recording Chronos's x_t and y_t.
"""

from collections.abc import Callable
from typing import NamedTuple

import gymnasium as gym
import numpy as np
import torch
from lerobot.envs.utils import preprocess_observation
from lerobot.utils.constants import OBS_IMAGES

from lerobot_chronos.modeling_chronos import ChronosPolicy
from lerobot_chronos.sim.env_configs import GYM_ID, HIDDEN_GOAL_MAZE_GYM_ID
from lerobot_chronos.sim.hidden_goal_maze.env import GOAL_NAMES
from lerobot_chronos.sim.memory_tasks import PUT_BACK, PUT_BACK_LONG, SWAP, put_back_origin, put_back_poses, swap_layout, swap_poses

ALIASED = 0.01  # largest coordinate difference (m or rad) between two observations called aliased


class MemoryTask(NamedTuple):
    make_env: Callable[[list[str]], gym.Env]  # cameras -> env, each camera at the recorder's 240x320
    remembered: Callable[[gym.Env, int], str]  # what episode `seed` must remember, after env.reset(seed)


def policy_cameras(config) -> list[str]:
    """The cameras a policy reads (``observation.images.<camera>``), to render in its env."""
    return [key.removeprefix(f"{OBS_IMAGES}.") for key in config.image_features]


def aloha_env(task, cameras: list[str]) -> gym.Env:
    """The memory task's env as lerobot-eval runs it; with ``cameras``, rendered as a hub-format recording of the task
    (240x320, fast quality). The object poses are observed either way (the choices are read from them); a policy
    trained without them does not read them."""
    size = {"observation_height": 240, "observation_width": 320} if cameras else {}
    return gym.make(GYM_ID, task=task.name, max_episode_steps=task.episode_length, cameras=list(cameras), **size)


TASKS = {
    "put_back": MemoryTask(
        lambda cameras: aloha_env(PUT_BACK, cameras),
        lambda env, seed: put_back_origin(put_back_poses(seed)),
    ),
    "put_back_long": MemoryTask(
        lambda cameras: aloha_env(PUT_BACK_LONG, cameras),
        lambda env, seed: put_back_origin(put_back_poses(seed)),
    ),
    "swap": MemoryTask(
        lambda cameras: aloha_env(SWAP, cameras),
        lambda env, seed: swap_layout(swap_poses(seed))[0],
    ),
    "hidden_goal_maze": MemoryTask(
        lambda cameras: gym.make(HIDDEN_GOAL_MAZE_GYM_ID, cameras=list(cameras)),
        lambda env, seed: GOAL_NAMES[env.unwrapped.goal_arm],
    ),
}


def batched(observation: dict) -> dict:
    """One env's observation as a batch of one, camera images (``pixels``: {camera: image}) included, each array
    contiguous (as a vector env stacks them; a rendered image may come flipped, with negative strides)."""
    return {k: batched(v) if isinstance(v, dict) else np.ascontiguousarray(v[None]) for k, v in observation.items()}


def run_episode(policy, pre, post, env: gym.Env, seed: int, options: dict | None = None,
                on_step: Callable[[], None] | None = None,
                leading_actions: np.ndarray | None = None) -> tuple[list[dict], bool]:
    """One closed-loop episode from ``reset(seed, options)`` until the env ends it, with ``torch.manual_seed(seed)``
    so the policy's own sampling (diffusion noise, IMLE latents) repeats; ``on_step`` is called after every
    ``select_action``. ``leading_actions`` (T, action dim), a demonstration's first T actions: the env executes
    them for the first T steps instead of the policy's, which still reads every observation, so its history up
    to step T is the demonstration's; the policy acts from step T. Returns the observations (the first and one
    after every step) and whether the episode succeeded at any step, as lerobot-eval counts it."""
    observation, _ = env.reset(seed=seed, options=options)
    policy.reset()
    torch.manual_seed(seed)
    success, observations = False, [observation]
    while True:
        batch = preprocess_observation(batched(observation))
        with torch.inference_mode():
            action = post(policy.select_action(pre(batch)))[0].numpy()
        if on_step is not None:
            on_step()
        step = len(observations) - 1
        if leading_actions is not None and step < len(leading_actions):
            action = np.asarray(leading_actions[step], dtype=action.dtype)
        observation, _, terminated, truncated, info = env.step(action)
        observations.append(observation)
        success = success or bool(info.get("is_success", False))
        if terminated or truncated:
            return observations, success


def record_episode(policy: ChronosPolicy, pre, post, env: gym.Env, seed: int, options: dict | None = None,
                   leading_actions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x_t, y_t, raw observation o_t = [joint positions, environment state]) at every control step of one
    ``run_episode`` of a Chronos policy (``leading_actions`` as there), each (T, d)."""
    tokens, contexts = [], []

    def record() -> None:
        step = policy.last_step
        tokens.append(step.x[0].clone())
        contexts.append(step.y[0].clone())

    observations, _ = run_episode(policy, pre, post, env, seed, options, on_step=record,
                                  leading_actions=leading_actions)
    raw = np.stack([np.concatenate([o["agent_pos"], o["environment_state"]]) for o in observations[: len(tokens)]])
    return torch.stack(tokens).numpy(), torch.stack(contexts).numpy(), raw
