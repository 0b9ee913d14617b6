"""Gymnasium env of the ALOHA tasks in ``aloha_tasks.TASKS``, as ``lerobot-eval`` steps it.

Observation keys follow LeRobot's conventions (``lerobot.envs.utils.preprocess_observation``
renames them):

- ``agent_pos`` (14,) -> ``observation.state``;
- ``environment_state`` (7 x n_objects,) -> ``observation.environment_state``, if enabled;
- ``pixels`` {camera: (H, W, 3) uint8} -> ``observation.images.<camera>``, if cameras are given.

Without cameras nothing is rendered on ``reset``/``step``; ``render()`` draws the top camera at
the visualisation size on demand (``lerobot-eval``'s videos). Images, observed or visualised,
use the same ``CameraRig`` and quality as the recorder. ``reset(seed=s)`` builds the scene of
seed ``s``, the same one the recorder and gym-aloha build; on a memory task,
``options={"variant": v}`` forces its start layout ``v`` (``memory_tasks.with_variant``: put-back's pad of
origin, swap's block layout) and keeps the seed's offsets. An episode terminates, with
``info["is_success"]``, when the reward reaches the task's ``max_reward``; the time limit comes
from ``gym.make(..., max_episode_steps=...)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot_chronos.sim.aloha_scripted import joint_environment, observe
from lerobot_chronos.sim.aloha_tasks import get_task
from lerobot_chronos.sim.memory_tasks import SPECS, with_variant
from lerobot_chronos.sim.rendering import RENDER_QUALITIES, CameraRig, RenderQuality
from lerobot_chronos.sim.task_types import FPS

VISUALIZATION_CAMERA = "top"


class ChronosAlohaEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}

    def __init__(
        self,
        task: str = "transfer_cube",
        cameras: Sequence[str] = (),
        environment_state: bool = True,
        observation_height: int = 480,
        observation_width: int = 640,
        render_quality: RenderQuality = "fast",
        visualization_height: int = 480,
        visualization_width: int = 640,
        render_mode: str = "rgb_array",
    ):
        super().__init__()
        if render_mode != "rgb_array":
            raise ValueError(f"Only render_mode='rgb_array' is supported, got {render_mode!r}.")
        if render_quality not in RENDER_QUALITIES:
            raise ValueError(f"render_quality must be one of {RENDER_QUALITIES}, got {render_quality!r}.")
        self.aloha_task = get_task(task)
        self.task = self.aloha_task.name
        self.task_description = self.aloha_task.description
        self.render_mode = render_mode
        self.cameras = list(cameras)
        self.environment_state = environment_state
        self.render_quality = render_quality
        self._visualization_size = (visualization_height, visualization_width)
        self._env = joint_environment(self.aloha_task)
        self._rig = (
            CameraRig(self._env.physics, self.cameras, observation_height, observation_width, render_quality)
            if self.cameras
            else None
        )
        self._visualization_rig: CameraRig | None = None

        observation = {"agent_pos": spaces.Box(-np.inf, np.inf, shape=(14,), dtype=np.float64)}
        if environment_state:
            dim = self.aloha_task.env_state_dim
            observation["environment_state"] = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float64)
        if self.cameras:
            image = spaces.Box(0, 255, shape=(observation_height, observation_width, 3), dtype=np.uint8)
            observation["pixels"] = spaces.Dict({name: image for name in self.cameras})
        self.observation_space = spaces.Dict(observation)
        # Same (nominal) bounds as gym-aloha's joint-space env.
        self.action_space = spaces.Box(low=-1.0, high=1.0, shape=(14,), dtype=np.float32)

    def _observation(self) -> dict:
        state, poses = observe(self.aloha_task, self._env.physics)
        observation = {"agent_pos": state}
        if self.environment_state:
            observation["environment_state"] = poses
        if self._rig is not None:
            observation["pixels"] = self._rig.render()
        return observation

    def object_poses(self) -> np.ndarray:
        """The objects' poses as ``environment_state`` observes them, whether or not this env observes them (the
        benchmarks read a camera-only policy's choices from them)."""
        return observe(self.aloha_task, self._env.physics)[1]

    def reset(self, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        scene_seed = seed if seed is not None else int(self.np_random.integers(2**31 - 1))
        task = self.aloha_task
        variant = (options or {}).get("variant")
        if variant is not None:
            spec = SPECS.get(task.name)
            if spec is None:
                raise ValueError(f"options['variant'] applies to the memory tasks {sorted(SPECS)}, not {task.name!r}.")
            if not 0 <= variant < spec.variants:
                raise ValueError(f"{task.name} has start layouts 0..{spec.variants - 1}, got variant {variant}.")
            task = with_variant(task, variant)
        self._env.task.set_object_poses(task.sample_object_poses(scene_seed))
        self._env.reset()
        return self._observation(), {"is_success": False}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (14,):
            raise ValueError(f"Expected a (14,) joint command, got shape {action.shape}.")
        reward = self._env.step(action).reward
        success = bool(reward >= self.aloha_task.max_reward)
        return self._observation(), reward, success, False, {"is_success": success}

    def render(self) -> np.ndarray:
        if self._visualization_rig is None:
            height, width = self._visualization_size
            self._visualization_rig = CameraRig(
                self._env.physics, [VISUALIZATION_CAMERA], height, width, self.render_quality
            )
        return self._visualization_rig.render()[VISUALIZATION_CAMERA]

    def close(self):
        self._rig = None
        self._visualization_rig = None
        self._env.physics.free()
