"""The window baseline (ChronosConfig.history_window_frames, eq. window_policy): y_t reads only the k frames
t - (k-1)s, ..., t - s, t from the zero state, in training and at deployment alike, and survives save/reload."""

import math

import draccus
import pytest
import torch

from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.modeling_chronos import ChronosPolicy, episodes_from_windows
from tests.helpers import assert_deployment_equals_parallel_pass, config_for, episode_dataset, first_frames_batch

K, S = 3, 2  # frames, stride: the window spans (K-1)S + 1 = 5 steps


@pytest.fixture()
def window_policy_and_dataset(reach_dataset_root):
    cfg = config_for(reach_dataset_root, history_window_frames=K, history_window_stride=S)
    return ChronosPolicy(cfg), episode_dataset(reach_dataset_root, cfg)


def _observations(policy, dataset, episodes):
    keys = list(policy.config.input_features)
    obs, _, valid = episodes_from_windows(first_frames_batch(dataset, episodes), keys, policy.config.max_episode_length)
    return keys, obs, valid


def test_y_t_reads_exactly_the_frames_of_its_window(window_policy_and_dataset):
    """The gradient of y_9 reaches x_5, x_7, x_9 and no other token: x_4 (older than (K-1)S = 4 steps) and the steps
    between the frames (x_6, x_8) cannot change it; and each y_t equals the SSM run from the zero state over its own
    window, the frames before the episode start skipped (y_0 is the full history's, y_1 the present token alone)."""
    policy, dataset = window_policy_and_dataset
    _, obs, _ = _observations(policy, dataset, [0, 4])
    x = policy.model.tokenizer(obs).detach().requires_grad_(True)
    y = policy.model.context(x)  # (B, T, d)
    (y[:, 9] * torch.randn_like(y[:, 9])).sum().backward()
    reached = (x.grad.abs().sum(dim=(0, 2)) > 0).nonzero().flatten().tolist()
    assert reached == [5, 7, 9]
    ssm = policy.model.ssm
    with torch.no_grad():
        for t in range(12):
            frames = [t - j * S for j in range(K - 1, -1, -1) if t - j * S >= 0]
            torch.testing.assert_close(y[:, t], ssm(x[:, frames])[:, -1], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(y[:, 0], ssm(x)[:, 0], rtol=1e-5, atol=1e-5)
        assert (y[:, 9] - ssm(x)[:, 9]).abs().max() > 1e-3  # the full-history context differs


@pytest.mark.parametrize("variant", [{}, {"markovian": True}, {"history_window_frames": K, "history_window_stride": S}],
                         ids=["full-history", "markovian", "window"])
def test_y_at_chosen_steps_is_y_of_the_whole_pass_there(reach_dataset_root, variant):
    """The training loss asks y_t only at the steps its head's losses are taken at (``context(x, at)``): the same
    values as the whole pass gives at those steps, for the full history and both baselines."""
    cfg = config_for(reach_dataset_root, **variant)
    policy = ChronosPolicy(cfg)
    _, obs, _ = _observations(policy, episode_dataset(reach_dataset_root, cfg), [0, 4])
    with torch.no_grad():
        x = policy.model.tokenizer(obs)
        rows, steps = torch.tensor([1, 0, 1, 0, 1]), torch.tensor([0, 3, 4, 9, 11])
        torch.testing.assert_close(policy.model.context(x, (rows, steps)), policy.model.context(x)[rows, steps],
                                   rtol=1e-5, atol=1e-6)


def test_an_observation_older_than_the_window_cannot_change_the_chunk_and_one_inside_can(window_policy_and_dataset):
    """Two rollouts of the same episode and noise, the observation at step 3 changed in the second: the chunk generated
    at step t differs exactly where 3 is a frame of t's window (t = 3, 5, 7), and is bit-identical elsewhere, at t >= 8
    (older than (K-1)S steps) and at t = 4, 6 (step 3 falls between their frames)."""
    policy, dataset = window_policy_and_dataset
    policy.eval()
    keys, obs, _ = _observations(policy, dataset, [2])
    changed = {k: v.clone() for k, v in obs.items()}
    for v in changed.values():
        v[:, 3] += 1.0
    noise = torch.randn(12, 1, policy.config.chunk_size, policy.config.action_feature.shape[0])

    def rollout(observations):
        policy.reset()
        torch.manual_seed(0)  # the initial latent z_0 (eq. latent_ar2)
        return [policy.predict_action_chunk({k: observations[k][:, t] for k in keys}, noise=noise[t]) for t in range(12)]

    differs = [not torch.equal(a, b) for a, b in zip(rollout(obs), rollout(changed), strict=True)]
    assert [t for t, d in enumerate(differs) if d] == [3, 5, 7]


def test_step_by_step_deployment_equals_the_parallel_pass(window_policy_and_dataset):
    """Every control step, the first four (the window not yet full) included, gives the training pass's x_t and y_t."""
    policy, dataset = window_policy_and_dataset
    keys, obs, _ = _observations(policy, dataset, [0, 4])
    with torch.no_grad():
        y = policy.model.context(policy.model.tokenizer(obs))
    assert_deployment_equals_parallel_pass(policy, obs, keys, y, steps=12)
    assert len(policy._window) == (K - 1) * S + 1 and policy.ssm_state is None
    policy.reset()
    assert not policy._window


def test_training_loss_is_finite_and_reaches_the_window(window_policy_and_dataset):
    policy, dataset = window_policy_and_dataset
    loss, _ = policy.forward(first_frames_batch(dataset, [0, 1, 2]))
    loss.backward()
    assert math.isfinite(loss.item())
    assert sum(p.grad.abs().sum() for p in policy.model.ssm.parameters() if p.grad is not None) > 0


def test_save_reload_gives_the_same_actions(window_policy_and_dataset, tmp_path):
    policy, dataset = window_policy_and_dataset
    policy.save_pretrained(tmp_path)
    loaded = ChronosPolicy.from_pretrained(tmp_path)
    assert (loaded.config.history_window_frames, loaded.config.history_window_stride) == (K, S)
    keys, obs, _ = _observations(policy, dataset, [0, 4])
    noise = torch.randn(8, 2, policy.config.chunk_size, policy.config.action_feature.shape[0])
    actions = []
    for p in (policy.eval(), loaded.eval()):
        p.reset()
        torch.manual_seed(0)  # the initial latent z_0 (eq. latent_ar2)
        actions.append(torch.stack([p.select_action({k: obs[k][:, t] for k in keys}, noise=noise[t]) for t in range(8)]))
    torch.testing.assert_close(actions[1], actions[0], rtol=0, atol=0)


def test_the_window_is_set_from_the_command_line():
    """lerobot-train's --policy.<field> flags are draccus's: the window's fields parse like any other."""
    cfg = draccus.parse(ChronosConfig, args=["--history_window_frames=6", "--device=cpu"])
    assert (cfg.history_window_frames, cfg.history_window_stride, cfg.history_window_span) == (6, 50, 251)
    assert ChronosConfig(device="cpu").history_window_span is None
