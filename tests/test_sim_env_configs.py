"""--env.type=chronos_aloha: registration, LeRobot's make_env, parity with recorded datasets."""

import re
import subprocess
import sys
from dataclasses import dataclass

import draccus
import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset
from lerobot.envs.configs import AlohaEnv, EnvConfig
from lerobot.envs.factory import make_env, make_env_config
from lerobot.envs.utils import env_to_policy_features, preprocess_observation
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from lerobot_chronos.sim import aloha_scripted, record
from lerobot_chronos.sim.act_tasks import INSERTION, TRANSFER_CUBE
from lerobot_chronos.sim.env_configs import ChronosAlohaEnvConfig
from lerobot_chronos.sim.gym_env import ChronosAlohaEnv
from lerobot_chronos.sim.rendering import CameraRig


@dataclass
class _Cli:
    env: EnvConfig


def _vec(cfg, n_envs=1):
    return make_env(cfg, n_envs=n_envs)[cfg.type][0]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("envcfg") / "tc"
    summary = record.record_dataset("transfer_cube", root, num_episodes=1, start_seed=2, progress=False)
    return LeRobotDataset(summary.repo_id, root=root)


SIMULATORS = ("gym_aloha", "dm_control", "mujoco", "gymnasium_robotics")


def _run(code: str, *flags: str) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, *flags, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]
    return result


def test_lerobot_plugin_discovery_registers_the_env_without_loading_a_simulator():
    """What every LeRobot CLI does: the lerobot_policy_chronos shim imports lerobot_chronos, which must
    import lerobot_chronos.sim.env_configs; the simulators are loaded only when an env is built."""
    _run(
        "import sys, gymnasium as gym\n"
        "from lerobot.utils.import_utils import register_third_party_plugins\n"
        "from lerobot.envs.configs import EnvConfig\n"
        "register_third_party_plugins()\n"
        "assert 'chronos_aloha' in EnvConfig.get_known_choices(), "
        "'lerobot_chronos/__init__.py must import lerobot_chronos.sim.env_configs'\n"
        "assert {'aloha', 'hidden_goal_maze', 'chronos_maze'} <= EnvConfig.get_known_choices().keys()\n"
        "assert 'lerobot_chronos/Aloha-v0' in gym.registry\n"
        "assert {'lerobot_chronos/AlohaPutBack-v0', 'lerobot_chronos/AlohaSwap-v0', "
        "'lerobot_chronos/HiddenGoalMaze-v0'} <= gym.registry.keys()\n"
        f"loaded = [m for m in sys.modules if m.split('.')[0] in {SIMULATORS}]\n"
        "assert not loaded, f'a simulator was loaded: {loaded}'\n"
    )


def test_importing_the_policy_imports_no_simulator():
    """``python -X importtime -c 'import lerobot_chronos'`` lists every module imported; no simulator among them."""
    log = _run("import lerobot_chronos", "-X", "importtime").stderr
    imported = re.findall(r"^import time:\s+\d+ \|\s+\d+ \|\s+(\S+)$", log, flags=re.MULTILINE)
    assert "lerobot_chronos.configuration_chronos" in imported and "lerobot_chronos.sim.env_configs" in imported
    assert not [name for name in imported if name.split(".")[0] in SIMULATORS]


def test_cli_parsing_and_validation():
    cfg = draccus.parse(_Cli, args=["--env.type=chronos_aloha"]).env
    assert isinstance(cfg, ChronosAlohaEnvConfig)
    assert cfg.task == "transfer_cube" and cfg.max_episode_steps == 400
    assert cfg.cameras == [] and cfg.environment_state
    cfg = draccus.parse(
        _Cli,
        args=[
            "--env.type=chronos_aloha",
            "--env.task=insertion",
            "--env.cameras=[top]",
            "--env.environment_state=false",
        ],
    ).env
    assert env_to_policy_features(cfg).keys() == {ACTION, OBS_STATE, "observation.images.top"}
    assert env_to_policy_features(cfg)["observation.images.top"].shape == (3, 480, 640)
    with pytest.raises(ValueError, match="known tasks"):
        ChronosAlohaEnvConfig(task="stack")
    with pytest.raises(ValueError, match="render_quality"):
        ChronosAlohaEnvConfig(render_quality="pretty")
    with pytest.raises(ValueError, match="distinct"):
        ChronosAlohaEnvConfig(cameras=["top", "top"])
    assert isinstance(draccus.parse(_Cli, args=["--env.type=aloha"]).env, AlohaEnv)


def test_state_env_observation_matches_dataset_features(dataset):
    cfg = make_env_config("chronos_aloha", task="transfer_cube")
    for key, feature in env_to_policy_features(cfg).items():
        assert tuple(dataset.meta.features[key]["shape"]) == feature.shape, key
    vec = _vec(cfg, n_envs=2)
    try:
        assert vec.call("_max_episode_steps") == (400, 400)
        assert vec.call("task_description")[0] == TRANSFER_CUBE.description == dataset[0]["task"]
        observation, _ = vec.reset(seed=[2, 3])
        assert "pixels" not in observation
        batch = preprocess_observation(observation)
        assert batch.keys() == {OBS_STATE, OBS_ENV_STATE}
        np.testing.assert_allclose(batch[OBS_STATE][0], dataset[0][OBS_STATE], atol=1e-6)
        np.testing.assert_allclose(batch[OBS_ENV_STATE][0], dataset[0][OBS_ENV_STATE], atol=1e-6)
        assert not np.allclose(batch[OBS_ENV_STATE][0], batch[OBS_ENV_STATE][1])  # seed 3 is another scene
        observation, reward, terminated, truncated, info = vec.step(np.zeros((2, 14), dtype=np.float32))
        assert reward.shape == (2,) and not terminated.any() and not truncated.any()
    finally:
        vec.close()


def test_dataset_actions_replayed_through_make_env_succeed(dataset):
    """The recorded episode, stepped through lerobot's make_env, revisits the recorded states and succeeds."""
    vec = _vec(make_env_config("chronos_aloha", task="transfer_cube"))
    try:
        observation, _ = vec.reset(seed=[2])
        frames = dataset.hf_dataset.with_format("numpy")
        states, actions = np.stack(frames[OBS_STATE]), np.stack(frames[ACTION])
        success = False
        for t, action in enumerate(actions):
            np.testing.assert_allclose(observation["agent_pos"][0], states[t], rtol=0, atol=1e-6)
            observation, reward, terminated, truncated, info = vec.step(action[None].astype(np.float64))
            if terminated[0]:
                success = bool(info["final_info"]["is_success"][0]) if "final_info" in info else True
                break
        assert success
    finally:
        vec.close()


def test_pixel_env_renders_like_the_recorder():
    cfg = ChronosAlohaEnvConfig(
        task="insertion",
        cameras=["top"],
        environment_state=False,
        observation_height=48,
        observation_width=64,
    )
    vec = _vec(cfg)
    try:
        observation, _ = vec.reset(seed=[0])
        batch = preprocess_observation(observation)
        assert batch.keys() == {OBS_STATE, "observation.images.top"}
        assert batch["observation.images.top"].shape == (1, 3, 48, 64)
        frame = vec.envs[0].render()
        assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    finally:
        vec.close()
    # The recorder renders a frame from the replay's configuration; at reset that is seed 0's scene.
    replay = aloha_scripted.replay(INSERTION, INSERTION.sample_object_poses(0), np.zeros((1, 14)))
    physics = aloha_scripted.load_physics(INSERTION.joint_scene, INSERTION.asset_dirs)
    aloha_scripted.set_configuration(physics, replay.qpos[0])
    recorded = CameraRig(physics, ["top"], 48, 64, "fast").render()["top"]
    np.testing.assert_array_equal(recorded, observation["pixels"]["top"][0])


def test_a_kept_camera_observation_is_not_overwritten_by_the_next_step():
    env = ChronosAlohaEnv(task="transfer_cube", cameras=["top"], observation_height=48, observation_width=64)
    try:
        first, _ = env.reset(seed=0)
        kept = first["pixels"]["top"].copy()
        frame = env.render()
        kept_frame = frame.copy()
        for _ in range(10):
            later, *_ = env.step(np.ones(14, dtype=np.float32) * 0.3)
        env.render()
        assert not np.array_equal(later["pixels"]["top"], kept), "the arms moved: the camera must see it"
        np.testing.assert_array_equal(first["pixels"]["top"], kept)
        np.testing.assert_array_equal(frame, kept_frame)
    finally:
        env.close()


def test_stock_aloha_env_still_works_and_stock_quality_renders_its_images():
    """--env.type=aloha builds and steps; render_quality=stock reproduces its images of the same seed."""
    stock = _vec(AlohaEnv(task="AlohaTransferCube-v0"))
    ours = _vec(ChronosAlohaEnvConfig(task="transfer_cube", cameras=["top"], render_quality="stock"))
    try:
        stock_obs, _ = stock.reset(seed=[4])
        our_obs, _ = ours.reset(seed=[4])
        np.testing.assert_array_equal(our_obs["pixels"]["top"], stock_obs["pixels"]["top"])
        np.testing.assert_allclose(our_obs["agent_pos"], stock_obs["agent_pos"])
        action = stock_obs["agent_pos"].astype(np.float32)
        stock_obs, *_ = stock.step(action)
        our_obs, *_ = ours.step(action)
        np.testing.assert_allclose(our_obs["agent_pos"], stock_obs["agent_pos"])
    finally:
        stock.close()
        ours.close()
