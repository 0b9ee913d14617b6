"""The ablations of the paper's ALOHA table (lerobot_chronos.presets.ALOHA_ABLATIONS) and the reference code's
integrator grid: each trains, rolls out and reloads with identical actions; each switch reaches what it claims
to change; lerobot-eval's --policy.* flags override a checkpoint's inference settings; one variant runs through
lerobot-train, lerobot-eval and benchmarks.smoothness."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
import torch.nn.functional as F
from lerobot.configs import parser
from lerobot.configs.eval import EvalPipelineConfig
from lerobot.configs.types import FeatureType
from lerobot.envs import env_to_policy_features
from lerobot.policies import make_policy
from lerobot.processor import PolicyProcessorPipeline
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE

from benchmarks import smoothness
from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.modeling_chronos import ChronosPolicy, action_chunks, episodes_from_windows
from lerobot_chronos.presets import ALOHA_ABLATIONS
from lerobot_chronos.sim.env_configs import ChronosAlohaEnvConfig
from lerobot_chronos.sim.record import record_dataset
from lerobot_chronos.smoothness import mean_absolute_jerk, normalise_actions
from tests.conftest import TINY, tiny_cli_flags
from tests.helpers import config_for, episode_dataset, first_frames_batch

VARIANTS = {**ALOHA_ABLATIONS, "left_grid": {"bridge_time_grid": "left"}}
BRIDGE_LOSSES = {"loss_acc", "loss_bc"}
LOSSES = {
    "regression": {"loss_regression"},
    "diffusion": {"loss_denoising"},
    "flow_matching": {"loss_denoising"},
    "no_bridge": {"loss_imle"},
    "regression_prior": {"loss_regression"} | BRIDGE_LOSSES,
    "first_order_schedule": {"loss_imle"} | BRIDGE_LOSSES,
    "left_grid": {"loss_imle"} | BRIDGE_LOSSES,
}
PARTS = {  # the top-level modules of ChronosModel besides tokenizer, ssm and condition
    "regression": {"generator"},
    "diffusion": {"denoising_head"},
    "flow_matching": {"denoising_head"},
    "no_bridge": {"generator"},
    "regression_prior": {"generator", "field"},
    "first_order_schedule": {"generator", "field"},
    "left_grid": {"generator", "field"},
}
BIN = Path(sys.executable).parent


def _rollout(policy: ChronosPolicy, steps: int = 3, seed: int = 0) -> torch.Tensor:
    """select_action on fixed observations, with fixed noise where the variant draws a latent: (steps, 2, A)."""
    g = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)  # the AR(2) latent's first draw comes from the global generator
    policy.eval().reset()
    actions = []
    for _ in range(steps):
        obs = {OBS_STATE: torch.randn(2, 3, generator=g), OBS_ENV_STATE: torch.randn(2, 2, generator=g)}
        noise = torch.randn(2, policy.config.chunk_size, 3, generator=g) if policy.config.draws_latent else None
        actions.append(policy.select_action(obs, noise=noise))
    return torch.stack(actions)


def _trained(reach_dataset_root, overrides: dict, steps: int = 1) -> tuple[ChronosPolicy, dict]:
    cfg = config_for(reach_dataset_root, **overrides)
    policy = ChronosPolicy(cfg)
    batch = first_frames_batch(episode_dataset(reach_dataset_root, cfg), [0, 1])
    optimizer = torch.optim.Adam(policy.get_optim_params(), lr=1e-2)
    for _ in range(steps):
        optimizer.zero_grad()
        loss, _ = policy.forward(batch)
        loss.backward()
        optimizer.step()
    return policy, batch


@pytest.mark.parametrize("name", VARIANTS)
def test_variant_trains_rolls_out_and_reloads_with_identical_actions(name, reach_dataset_root, tmp_path):
    cfg = config_for(reach_dataset_root, **VARIANTS[name])
    policy = ChronosPolicy(cfg)
    assert {n for n, _ in policy.model.named_children()} == {"tokenizer", "ssm", "condition"} | PARTS[name]
    batch = first_frames_batch(episode_dataset(reach_dataset_root, cfg), [0, 1])
    loss, info = policy.forward(batch)
    assert set(info) == LOSSES[name] and torch.isfinite(loss)
    loss.backward()
    ssm_grad = sum(p.grad.abs().sum() for p in policy.model.ssm.parameters() if p.grad is not None)
    assert ssm_grad > 0  # the head's loss trains the shared SSM
    torch.optim.Adam(policy.get_optim_params(), lr=1e-2).step()

    actions = _rollout(policy)
    assert actions.shape == (3, 2, 3) and torch.isfinite(actions).all()
    assert policy.last_chunk.shape == (2, cfg.chunk_size, 3)
    policy.save_pretrained(tmp_path)
    loaded = ChronosPolicy.from_pretrained(tmp_path)
    assert {k: getattr(loaded.config, k) for k in VARIANTS[name]} == VARIANTS[name]
    torch.testing.assert_close(_rollout(loaded), actions, rtol=0, atol=0)


def test_regression_head_is_the_generator_at_the_zero_latent_and_draws_no_noise(reach_dataset_root):
    policy, batch = _trained(reach_dataset_root, ALOHA_ABLATIONS["regression"])
    model, cfg = policy.model, policy.config
    observations, actions, valid = episodes_from_windows(batch, list(cfg.input_features), cfg.max_episode_length)
    x = model.tokenizer(observations)
    c = model.condition(model.context(x), x)[valid]
    q_star = action_chunks(actions, valid, cfg.chunk_size)[valid]
    expected = F.mse_loss(model.generator(torch.zeros_like(q_star), c), q_star)  # imle_distance="l2"
    torch.testing.assert_close(policy.forward(batch)[0], expected)
    obs = {OBS_STATE: torch.zeros(2, 3), OBS_ENV_STATE: torch.zeros(2, 2)}
    policy.reset()
    torch.manual_seed(1)
    first = policy.predict_action_chunk(obs)
    policy.reset()
    torch.manual_seed(2)
    torch.testing.assert_close(policy.predict_action_chunk(obs), first, rtol=0, atol=0)  # deterministic
    with pytest.raises(ValueError, match="draws no latent"):
        policy.select_action(obs, noise=torch.zeros(2, cfg.chunk_size, 3))


@pytest.mark.parametrize("name", ["diffusion", "flow_matching"])
def test_denoising_heads_start_from_the_latent_and_take_denoising_steps_at_inference(name, reach_dataset_root):
    policy, _ = _trained(reach_dataset_root, ALOHA_ABLATIONS[name])
    calls = []
    policy.model.denoising_head.denoiser.register_forward_hook(lambda module, args, out: calls.append(args[1][0].item()))
    obs = {OBS_STATE: torch.zeros(2, 3), OBS_ENV_STATE: torch.zeros(2, 2)}
    chunks = []
    for noise_seed in (0, 1):
        policy.eval().reset()
        torch.manual_seed(0)
        noise = torch.randn(2, 4, 3, generator=torch.Generator().manual_seed(noise_seed))
        chunks.append(policy.predict_action_chunk(obs, noise=noise))
    assert not torch.allclose(chunks[0], chunks[1])  # the AR(2) innovation reaches the sample
    assert len(calls) == 2 * policy.config.denoising_steps and calls[0] > calls[policy.config.denoising_steps - 1]
    policy.config.denoising_steps = 3
    calls.clear()
    policy.reset()
    policy.predict_action_chunk(obs)
    assert len(calls) == 3


def test_first_order_schedule_changes_the_acceleration_loss_only(reach_dataset_root):
    quartic, batch = _trained(reach_dataset_root, {})
    first_order = ChronosPolicy(config_for(reach_dataset_root, **ALOHA_ABLATIONS["first_order_schedule"]))
    first_order.load_state_dict(quartic.state_dict())
    torch.manual_seed(1)
    _, a = quartic.forward(batch)
    torch.manual_seed(1)
    _, b = first_order.forward(batch)
    assert a["loss_imle"] == b["loss_imle"] and a["loss_bc"] == b["loss_bc"]
    assert abs(a["loss_acc"] - b["loss_acc"]) > 1e-6


def test_time_grid_and_steps_reach_the_integrator(reach_dataset_root):
    policy, _ = _trained(reach_dataset_root, {})
    times = []
    policy.model.field.register_forward_hook(lambda module, args, out: times.append(round(args[2][0].item(), 6)))
    obs = {OBS_STATE: torch.zeros(2, 3), OBS_ENV_STATE: torch.zeros(2, 2)}
    noise = torch.randn(2, 4, 3, generator=torch.Generator().manual_seed(0))
    chunks = {}
    for grid, steps in (("exact_landing", 5), ("left", 5), ("left", 2)):
        policy.config.bridge_time_grid, policy.config.bridge_steps = grid, steps
        policy.eval().reset()
        torch.manual_seed(0)
        times.clear()
        chunks[grid, steps] = policy.predict_action_chunk(obs, noise=noise)
        expected = [(r + (17 / 36 if grid == "exact_landing" else 0.0)) / steps for r in range(steps)]
        assert times == [round(s, 6) for s in expected], (grid, steps)
    assert not torch.allclose(chunks["exact_landing", 5], chunks["left", 5])
    assert not torch.allclose(chunks["left", 5], chunks["left", 2])


def test_lerobot_eval_flags_override_the_checkpoints_bridge_steps(tmp_path, monkeypatch):
    """What lerobot-eval does with --policy.path and --policy.bridge_steps: EvalPipelineConfig parsed by LeRobot's
    parser, then make_policy; the loaded policy integrates N = 2 steps, with the checkpoint's weights."""
    env_cfg = ChronosAlohaEnvConfig(task="transfer_cube")
    features = env_to_policy_features(env_cfg)
    cfg = ChronosConfig(
        **TINY,
        input_features={k: f for k, f in features.items() if f.type is not FeatureType.ACTION},
        output_features={k: f for k, f in features.items() if f.type is FeatureType.ACTION},
    )
    policy = ChronosPolicy(cfg).eval()
    torch.nn.init.normal_(policy.model.field.out.weight, std=0.5)  # a field that moves the chunk
    policy.save_pretrained(tmp_path / "checkpoint")

    @parser.wrap()
    def parse(eval_cfg: EvalPipelineConfig) -> EvalPipelineConfig:
        return eval_cfg

    monkeypatch.setattr(sys, "argv", ["lerobot-eval", f"--policy.path={tmp_path / 'checkpoint'}",
                                      "--policy.bridge_steps=2", "--env.type=chronos_aloha", "--env.task=transfer_cube",
                                      f"--output_dir={tmp_path / 'eval'}"])
    eval_cfg = parse()
    loaded = make_policy(cfg=eval_cfg.policy, env_cfg=eval_cfg.env).eval()
    assert loaded.config.bridge_steps == 2
    obs = {OBS_STATE: torch.randn(1, 14), OBS_ENV_STATE: torch.randn(1, 7)}
    noise = torch.randn(1, cfg.chunk_size, 14)

    def chunk(p):
        p.reset()
        torch.manual_seed(0)
        return p.predict_action_chunk(obs, noise=noise)

    at_five = chunk(policy)
    policy.config.bridge_steps = 2
    torch.testing.assert_close(chunk(loaded), chunk(policy), rtol=0, atol=0)
    assert not torch.allclose(chunk(loaded), at_five)


@pytest.fixture(scope="module")
def diffusion_checkpoint(tmp_path_factory) -> Path:
    """The diffusion-head variant trained with lerobot-train on two scripted transfer-cube episodes."""
    root = tmp_path_factory.mktemp("aloha") / "transfer_cube"
    record_dataset("transfer_cube", root, num_episodes=2, progress=False)
    out = tmp_path_factory.mktemp("train") / "run"
    flags = [f for f in tiny_cli_flags() if not f.startswith("--policy.max_episode_length")]
    variant = [f"--policy.{k}={v}" for k, v in ALOHA_ABLATIONS["diffusion"].items()]
    cmd = [str(BIN / "lerobot-train"), "--policy.type=chronos", "--dataset.repo_id=local/aloha_sim_transfer_cube_scripted",
           f"--dataset.root={root}", "--policy.push_to_hub=false", *flags, *variant, "--policy.max_episode_length=400",
           "--steps=2", "--batch_size=2", "--save_freq=2", "--num_workers=0", f"--output_dir={out}",
           "--wandb.enable=false"]
    result = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"}, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    return out / "checkpoints" / "last" / "pretrained_model"


def test_a_variant_through_lerobot_train_lerobot_eval_and_the_smoothness_benchmark(diffusion_checkpoint, tmp_path):
    """lerobot-eval with --policy.denoising_steps=3 over the checkpoint's 10 and its recording of the executed
    actions; benchmarks.smoothness with the same flags runs the same episodes (same rewards, and the jerk of
    the actions lerobot-eval recorded)."""
    config = json.loads((diffusion_checkpoint / "config.json").read_text())
    assert (config["action_generator"], config["use_bridge"], config["denoising_steps"]) == ("diffusion", False, 10)
    flags = [f"--policy.path={diffusion_checkpoint}", "--policy.denoising_steps=3", "--env.type=chronos_aloha",
             "--env.task=transfer_cube", "--env.episode_length=20", "--eval.n_episodes=2", "--eval.batch_size=2",
             "--eval.use_async_envs=false",
             "--seed=7"]
    result = subprocess.run([str(BIN / "lerobot-eval"), *flags, "--eval.recording=true", f"--output_dir={tmp_path / 'eval'}"],
                            capture_output=True, text=True, env={**os.environ, "HF_HUB_OFFLINE": "1"}, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    assert "'denoising_steps': 3" in result.stdout + result.stderr  # the config lerobot-eval logged and used
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())["per_task"][0]["metrics"]

    report = smoothness.main([*flags, f"--output_dir={tmp_path / 'smoothness'}"])
    assert json.loads((tmp_path / "smoothness" / smoothness.RESULT_FILE).read_text())["overall"] == report["overall"]
    episodes = report["per_episode"]
    assert [e["seed"] for e in episodes] == [7, 8] and [e["steps"] for e in episodes] == [20, 20]
    assert [e["sum_reward"] for e in episodes] == info["sum_rewards"]
    assert [e["success"] for e in episodes] == info["successes"]

    post = PolicyProcessorPipeline.from_pretrained(diffusion_checkpoint, config_filename="policy_postprocessor.json")
    mean, std = smoothness.action_statistics(post)
    for row, episode in enumerate(episodes):
        files = sorted((tmp_path / "eval" / "recordings").glob(f"*/env_{row}/data/*/*.parquet"))
        recorded = torch.from_numpy(np.stack(pd.concat(pd.read_parquet(f) for f in files)["action"])).double()
        jerk = mean_absolute_jerk(normalise_actions(recorded, mean, std))
        assert episode["mean_abs_jerk"] == pytest.approx(jerk, rel=1e-9)
        assert episode["chunk_jump"] > 0  # a chunk every step (temporal ensembling), consecutive ones overlapping
