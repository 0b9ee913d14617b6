"""``--env.type=chronos_aloha``: the scripted ALOHA tasks for ``lerobot-eval`` and ``lerobot-train``.

Importing this module registers the draccus choice ``chronos_aloha`` on LeRobot's ``EnvConfig``
and the gymnasium id ``GYM_ID`` (entry point ``lerobot_chronos.sim.gym_env:ChronosAlohaEnv``).
It loads no simulator: MuJoCo is imported when an env is built. ``lerobot_chronos/__init__.py``
imports it, and LeRobot's CLIs import ``lerobot_chronos`` through the ``lerobot_policy_chronos``
distribution (``register_third_party_plugins``), so the choice is there in every LeRobot CLI.
The stock ``--env.type=aloha`` is untouched.

Observations match the recorder's features (``lerobot-chronos-record``), so the same flags describe
a dataset and its env::

    state only (no rendering)    --env.type=chronos_aloha --env.task=transfer_cube
    top camera, no object poses  --env.type=chronos_aloha --env.task=insertion \\
                                 --env.cameras='[top]' --env.environment_state=false \\
                                 --env.observation_height=240 --env.observation_width=320
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_chronos.sim.aloha_tasks import EPISODE_LENGTH, FPS, get_task
from lerobot_chronos.sim.rendering import RENDER_QUALITIES

GYM_ID = "lerobot_chronos/Aloha-v0"

if GYM_ID not in gym.registry:
    gym.register(
        id=GYM_ID,
        entry_point="lerobot_chronos.sim.gym_env:ChronosAlohaEnv",
        max_episode_steps=EPISODE_LENGTH,
    )


def check_sizes(config: EnvConfig) -> None:
    """Raise unless the config's observation and visualization sizes are positive."""
    for size in ("observation_height", "observation_width", "visualization_height", "visualization_width"):
        if getattr(config, size) < 1:
            raise ValueError(f"{size} must be positive, got {getattr(config, size)}.")


def observation_features(
    config: EnvConfig, action_dim: int, state_dim: int, env_state_dim: int | None
) -> tuple[dict[str, PolicyFeature], dict[str, str]]:
    """LeRobot's ``features`` and ``features_map`` of this package's envs: ``agent_pos``, ``environment_state``
    (when ``env_state_dim``) and ``pixels/<camera>`` for each of ``config.cameras``, at the observation size."""
    features = {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(state_dim,)),
    }
    features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
    if env_state_dim is not None:
        features["environment_state"] = PolicyFeature(type=FeatureType.ENV, shape=(env_state_dim,))
        features_map["environment_state"] = OBS_ENV_STATE
    for camera in config.cameras:
        key = f"pixels/{camera}"
        features[key] = PolicyFeature(
            type=FeatureType.VISUAL, shape=(config.observation_height, config.observation_width, 3)
        )
        features_map[key] = f"{OBS_IMAGES}.{camera}"
    return features, features_map


@EnvConfig.register_subclass("chronos_aloha")
@dataclass
class ChronosAlohaEnvConfig(EnvConfig):
    """Scripted ALOHA task in joint space, observed as the recorder records it.

    Args:
        task: a task of ``lerobot_chronos.sim.aloha_tasks.TASKS`` (``transfer_cube``, ``insertion``).
        fps: control rate; the simulation runs at 50 Hz.
        episode_length: control steps before truncation; None: the task's own length (400 for
            transfer_cube and insertion, where gym-aloha's registered 300 cuts insertion short).
        cameras: scene cameras observed as ``observation.images.<camera>``; empty: no rendering.
        environment_state: observe the object poses as ``observation.environment_state``.
        observation_height, observation_width: size of the observed images.
        render_quality: ``fast`` or ``stock``, as in the recorder (see ``sim/rendering.py``).
        visualization_height, visualization_width: size of ``render()`` frames (eval videos).
    """

    task: str | None = "transfer_cube"
    fps: int = FPS
    episode_length: int | None = None
    cameras: list[str] = field(default_factory=list)
    environment_state: bool = True
    observation_height: int = 480
    observation_width: int = 640
    render_quality: str = "fast"
    visualization_height: int = 480
    visualization_width: int = 640

    def __post_init__(self):
        task = get_task(self.task)  # raises on an unknown name
        if self.fps != FPS:
            raise ValueError(f"The ALOHA simulation runs at {FPS} Hz; fps={self.fps} is not supported.")
        if self.episode_length is not None and self.episode_length < 1:
            raise ValueError(f"episode_length must be positive, got {self.episode_length}.")
        if self.render_quality not in RENDER_QUALITIES:
            raise ValueError(
                f"render_quality must be one of {RENDER_QUALITIES}, got {self.render_quality!r}."
            )
        if len(set(self.cameras)) != len(self.cameras) or not all(self.cameras):
            raise ValueError(f"cameras must be distinct, non-empty names, got {self.cameras}.")
        check_sizes(self)
        # Derived from the fields above, so a config loaded from a checkpoint cannot keep stale keys.
        self.features, self.features_map = observation_features(
            self, action_dim=14, state_dim=14, env_state_dim=task.env_state_dim if self.environment_state else None
        )

    @property
    def max_episode_steps(self) -> int:
        return self.episode_length if self.episode_length is not None else get_task(self.task).episode_length

    @property
    def package_name(self) -> str:
        """Module whose import registers ``GYM_ID`` (LeRobot imports it if the id is missing)."""
        return __name__

    @property
    def gym_id(self) -> str:
        return GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "task": self.task,
            "cameras": list(self.cameras),
            "environment_state": self.environment_state,
            "observation_height": self.observation_height,
            "observation_width": self.observation_width,
            "render_quality": self.render_quality,
            "visualization_height": self.visualization_height,
            "visualization_width": self.visualization_width,
            "render_mode": "rgb_array",
            "max_episode_steps": self.max_episode_steps,
        }
