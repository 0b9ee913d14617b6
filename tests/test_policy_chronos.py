"""ChronosPolicy: whole-episode training batches, gradients, deployment state, checkpoints, bad input."""

import math

import pytest
import torch
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from lerobot_chronos.modeling_chronos import ChronosPolicy, action_chunks, episodes_from_windows
from lerobot_chronos.training_noise import TrainingDraws
from tests.helpers import assert_deployment_equals_parallel_pass, config_for, episode_dataset, first_frames_batch


@pytest.fixture()
def policy_and_dataset(reach_dataset_root):
    cfg = config_for(reach_dataset_root)
    return ChronosPolicy(cfg), episode_dataset(reach_dataset_root, cfg)


def test_every_sampled_frame_yields_its_whole_episode(policy_and_dataset):
    policy, dataset = policy_and_dataset
    T = policy.config.max_episode_length
    keys = list(policy.config.input_features)
    eps = dataset.meta.episodes
    for e in range(dataset.meta.total_episodes):
        start, stop = int(eps["dataset_from_index"][e]), int(eps["dataset_to_index"][e])
        truth = torch.stack([dataset.hf_dataset[i][OBS_STATE] for i in range(start, stop)])
        for frame in (start, (start + stop) // 2, stop - 1):
            batch = torch.utils.data.default_collate([dataset[frame]])
            obs, actions, valid = episodes_from_windows(batch, keys, T)
            assert int(valid.sum()) == stop - start
            torch.testing.assert_close(obs[OBS_STATE][0, : stop - start], truth, rtol=0, atol=0)


def test_episode_longer_than_window_is_refused(reach_dataset_root):
    cfg = config_for(reach_dataset_root, max_episode_length=10)
    dataset = episode_dataset(reach_dataset_root, cfg)
    batch = torch.utils.data.default_collate([dataset[int(dataset.meta.episodes["dataset_from_index"][2]) + 15]])
    with pytest.raises(ValueError, match="longer than max_episode_length=10"):
        ChronosPolicy(cfg).forward(batch)


def test_chunks_past_the_end_repeat_the_last_action():
    actions = torch.arange(6.0).view(1, 6, 1)  # (B, T, A), episode of length 4, two padded steps
    valid = torch.tensor([[True, True, True, True, False, False]])
    chunks = action_chunks(actions, valid, horizon=3)  # (1, 6, 3, 1)
    assert chunks[0, 0, :, 0].tolist() == [0, 1, 2]
    assert chunks[0, 2, :, 0].tolist() == [2, 3, 3]
    assert chunks[0, 3, :, 0].tolist() == [3, 3, 3]


def test_forward_loss_is_finite_and_reports_components(policy_and_dataset):
    policy, dataset = policy_and_dataset
    loss, info = policy.forward(first_frames_batch(dataset, [0, 1, 2]))
    assert loss.ndim == 0 and math.isfinite(loss.item())
    assert set(info) == {"loss_imle", "loss_acc", "loss_bc"} and all(isinstance(v, float) for v in info.values())


def test_gradient_from_the_last_step_reaches_the_first_token(policy_and_dataset):
    policy, dataset = policy_and_dataset
    batch = first_frames_batch(dataset, [2])
    obs, actions, valid = episodes_from_windows(batch, list(policy.config.input_features), 24)
    x = policy.model.tokenizer(obs).detach().requires_grad_(True)
    y = policy.model.ssm(x)
    last = int(valid.sum()) - 1
    (y[0, last] * torch.randn_like(y[0, last])).sum().backward()  # not .sum(): LayerNorm outputs sum to a constant
    assert x.grad[0, 0].abs().sum() > 0  # eq. full_temporal_gradient: credit reaches t = 1
    assert x.grad[0, last + 1 :].abs().sum() == 0  # and nothing flows from the future


def _episodes(policy, dataset, episodes):
    """Observations, expert chunks, valid mask and the frame indices of whole episodes, as ``forward`` makes them."""
    batch = first_frames_batch(dataset, episodes)
    obs, actions, valid = episodes_from_windows(batch, list(policy.config.input_features), policy.config.max_episode_length)
    return obs, action_chunks(actions, valid, policy.config.chunk_size), valid, batch["index"]


def test_the_head_loss_of_every_subset_averages_to_the_every_step_loss(reach_dataset_root):
    """Closed form of the estimator (ChronosConfig.head_loss_steps): with a deterministic head (regression, no
    bridge) and one step taken per episode, the weighted loss averaged over all L_1 * L_2 subsets equals the
    every-step loss, for episodes of unequal length (9 and 12 steps: an unweighted mean would miss by 2%)."""
    cfg = config_for(reach_dataset_root, action_generator="regression", use_bridge=False)
    policy, dataset = ChronosPolicy(cfg), episode_dataset(reach_dataset_root, cfg)
    obs, chunks, valid, index = _episodes(policy, dataset, [3, 0])
    lengths = valid.sum(dim=1)
    every = policy.training_noise.draw(index, lengths, cfg.imle_samples, cfg.chunk_size, 3)
    n, (l1, l2) = int(lengths.sum()), lengths.tolist()
    with torch.no_grad():
        full, _ = policy.model.loss(obs, chunks, valid, every)
        subset_losses = []
        for t1 in range(l1):
            for t2 in range(l1, l1 + l2):
                steps = torch.tensor([t1, t2])
                draws = TrainingDraws(every.latents[steps], every.times[steps], every.bridge_noise[steps], steps,
                                      torch.tensor([l1 / n, l2 / n]))
                subset_losses.append(policy.model.loss(obs, chunks, valid, draws)[0])
    torch.testing.assert_close(torch.stack(subset_losses).mean(), full, rtol=1e-5, atol=1e-7)
    assert subset_losses[0] != full  # one subset alone is not the every-step loss


def test_the_sampled_loss_of_the_full_model_has_the_every_step_loss_as_its_mean(reach_dataset_root):
    """IMLE prior + bridge, m = 2 of 9 and 12 steps: over 300 training draws each, the mean sampled loss lies within
    4 standard errors of the mean every-step loss (both random: latents, s and eps; the sampled one also its steps)."""
    cfg = config_for(reach_dataset_root)
    policy, dataset = ChronosPolicy(cfg), episode_dataset(reach_dataset_root, cfg)
    obs, chunks, valid, index = _episodes(policy, dataset, [3, 0])
    lengths = valid.sum(dim=1)
    losses = {None: [], 2: []}
    with torch.no_grad():
        for step in range(300):
            policy.training_noise.step.fill_(step)
            for m in losses:
                draws = policy.training_noise.draw(index, lengths, cfg.imle_samples, cfg.chunk_size, 3, head_loss_steps=m)
                losses[m].append(policy.model.loss(obs, chunks, valid, draws)[0])
    every, sampled = torch.stack(losses[None]), torch.stack(losses[2])
    standard_error = (every.var() / len(every) + sampled.var() / len(sampled)).sqrt()
    assert sampled.var() > every.var()  # the estimate is noisier: it does sample
    assert (sampled.mean() - every.mean()).abs() < 4 * standard_error, (sampled.mean(), every.mean(), standard_error)


def test_a_sampled_late_step_sends_gradient_to_the_first_token_and_none_to_later_ones(policy_and_dataset):
    """Only step 15 of a 20-step episode takes the head's losses: its gradient reaches the observation at t = 0
    through the SSM (eq. full_temporal_gradient), and the steps after 15, valid but not taken, get none."""
    policy, dataset = policy_and_dataset
    obs, chunks, valid, index = _episodes(policy, dataset, [2])
    cfg = policy.config
    every = policy.training_noise.draw(index, valid.sum(dim=1), cfg.imle_samples, cfg.chunk_size, 3)
    steps = torch.tensor([15])
    draws = TrainingDraws(every.latents[steps], every.times[steps], every.bridge_noise[steps], steps, torch.ones(1))
    obs = {k: v.clone().requires_grad_(True) for k, v in obs.items()}
    policy.model.loss(obs, chunks, valid, draws)[0].backward()
    grad = obs[OBS_STATE].grad[0]  # (T, state_dim)
    assert int(valid.sum()) == 20 and grad[0].abs().sum() > 0 and grad[15].abs().sum() > 0
    assert grad[16:].abs().sum() == 0


def test_padded_steps_change_no_gradient(policy_and_dataset):
    """Same episode, once short window and once with garbage appended after its end: same gradients."""
    policy, dataset = policy_and_dataset
    batch = first_frames_batch(dataset, [3])  # length 9
    keys = list(policy.config.input_features)
    obs, actions, valid = episodes_from_windows(batch, keys, 24)
    chunks = action_chunks(actions, valid, policy.config.chunk_size)
    cfg = policy.config
    draws = policy.training_noise.draw(batch["index"], valid.sum(dim=1), cfg.imle_samples, cfg.chunk_size, 3)

    def grads(observations):
        policy.zero_grad()
        loss, _ = policy.model.loss(observations, chunks, valid, draws)
        loss.backward()
        return {n: p.grad.clone() for n, p in policy.named_parameters() if p.grad is not None}

    reference = grads(obs)
    corrupted = {k: v.clone() for k, v in obs.items()}
    for v in corrupted.values():
        v[:, 9:] = 1e3 * torch.randn_like(v[:, 9:])
    for name, g in grads(corrupted).items():
        torch.testing.assert_close(g, reference[name], rtol=1e-5, atol=1e-6, msg=name)


def test_step_by_step_deployment_equals_the_parallel_pass(policy_and_dataset):
    policy, dataset = policy_and_dataset
    batch = first_frames_batch(dataset, [0, 4])
    keys = list(policy.config.input_features)
    obs, _, _ = episodes_from_windows(batch, keys, 24)
    with torch.no_grad():
        y = policy.model.ssm(policy.model.tokenizer(obs))
    assert_deployment_equals_parallel_pass(policy, obs, keys, y, steps=12)


def test_last_step_holds_the_token_and_context_of_the_latest_control_step(policy_and_dataset):
    policy, dataset = policy_and_dataset
    policy.eval()
    keys = list(policy.config.input_features)
    obs, _, _ = episodes_from_windows(first_frames_batch(dataset, [0, 4]), keys, 24)
    with torch.no_grad():
        x = policy.model.tokenizer(obs)
        y = policy.model.ssm(x)
    policy.reset()
    assert policy.last_step is None
    for t in range(5):
        policy.select_action({k: obs[k][:, t] for k in keys})
        torch.testing.assert_close(policy.last_step.x, x[:, t], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(policy.last_step.y, y[:, t], rtol=1e-4, atol=1e-4)
    policy.reset()
    assert policy.last_step is None


def test_markovian_ablation_sees_the_present_token_only_and_deploys_as_it_trains(reach_dataset_root):
    cfg = config_for(reach_dataset_root, markovian=True)
    policy, dataset = ChronosPolicy(cfg), episode_dataset(reach_dataset_root, cfg)
    keys = list(policy.config.input_features)
    obs, _, _ = episodes_from_windows(first_frames_batch(dataset, [0, 4]), keys, 24)
    x = policy.model.tokenizer(obs).detach().requires_grad_(True)
    y = policy.model.context(x)
    (y[:, 8] * torch.randn_like(y[:, 8])).sum().backward()
    assert x.grad[:, 8].abs().sum() > 0 and x.grad[:, :8].abs().sum() == 0  # eq. markov_policy: no history
    torch.testing.assert_close(y[:, 8], policy.model.ssm(x[:, 8:9])[:, 0], rtol=1e-5, atol=1e-5)
    assert (y[:, 8] - policy.model.ssm(x)[:, 8]).abs().max() > 1e-3  # the full-history context differs
    policy.reset()
    with torch.no_grad():
        for t in range(12):
            x_t, y_t = policy._observe({k: obs[k][:, t] for k in keys})
            torch.testing.assert_close(y_t, y[:, t], rtol=1e-4, atol=1e-4)


def test_select_action_shapes_reset_and_queue(reach_dataset_root):
    policy = ChronosPolicy(config_for(reach_dataset_root, temporal_ensemble_coeff=None, n_action_steps=3)).eval()
    obs = {OBS_STATE: torch.zeros(2, 3), OBS_ENV_STATE: torch.zeros(2, 2)}
    actions = [policy.select_action(obs) for _ in range(4)]
    assert all(a.shape == (2, 3) for a in actions)
    assert len(policy._action_queue) == 2  # 3 from the first chunk popped, one new chunk after that
    assert policy._caches is not None and policy._latent is not None
    policy.reset()
    assert policy._caches is None and policy._latent is None and not policy._action_queue
    assert policy.predict_action_chunk(obs).shape == (2, 4, 3)


def test_same_noise_same_actions_and_batch_size_change_refused(policy_and_dataset):
    policy, _ = policy_and_dataset
    policy.eval()
    obs = {OBS_STATE: torch.randn(2, 3), OBS_ENV_STATE: torch.randn(2, 2)}
    noise = torch.randn(2, 4, 3)
    torch.manual_seed(3)
    a = policy.predict_action_chunk(obs, noise=noise)
    policy.reset()
    torch.manual_seed(3)
    b = policy.predict_action_chunk(obs, noise=noise)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    with pytest.raises(ValueError, match="Batch size changed from 2 to 3"):
        policy.select_action({OBS_STATE: torch.randn(3, 3), OBS_ENV_STATE: torch.randn(3, 2)})


@pytest.mark.parametrize(
    ("observation", "message"),
    [
        ({OBS_STATE: torch.zeros(2, 4), OBS_ENV_STATE: torch.zeros(2, 2)}, "trailing shape \\(3,\\)"),
        ({OBS_STATE: torch.zeros(3), OBS_ENV_STATE: torch.zeros(2)}, "has shape \\(3,\\)"),
        ({OBS_STATE: torch.tensor([[0.0, float("nan"), 0.0]]), OBS_ENV_STATE: torch.zeros(1, 2)}, "NaN or inf"),
        ({OBS_STATE: torch.tensor([[0.0, float("inf"), 0.0]]), OBS_ENV_STATE: torch.zeros(1, 2)}, "NaN or inf"),
    ],
)
def test_bad_observations_get_clear_errors(policy_and_dataset, observation, message):
    policy, _ = policy_and_dataset
    with pytest.raises(ValueError, match=message):
        policy.select_action(observation)


def test_missing_observation_key_is_named(policy_and_dataset):
    policy, _ = policy_and_dataset
    with pytest.raises(KeyError, match="observation.environment_state"):
        policy.select_action({OBS_STATE: torch.zeros(1, 3)})


def test_training_batch_without_episode_window_is_refused(policy_and_dataset):
    policy, dataset = policy_and_dataset
    batch = first_frames_batch(dataset, [0])
    del batch[f"{ACTION}_is_pad"]
    with pytest.raises(ValueError, match="whole episodes"):
        policy.forward(batch)


def test_save_load_round_trip_is_exact(policy_and_dataset, tmp_path):
    policy, _ = policy_and_dataset
    policy.save_pretrained(tmp_path)
    loaded = ChronosPolicy.from_pretrained(tmp_path)
    for (name, a), (_, b) in zip(policy.state_dict().items(), loaded.state_dict().items(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=name)
    obs = {OBS_STATE: torch.randn(1, 3), OBS_ENV_STATE: torch.randn(1, 2)}
    noise = torch.randn(1, 4, 3)
    policy.eval().reset()
    torch.manual_seed(0)
    expected = policy.predict_action_chunk(obs, noise=noise)
    torch.manual_seed(0)
    torch.testing.assert_close(loaded.predict_action_chunk(obs, noise=noise), expected, rtol=0, atol=0)


def test_checkpoint_that_does_not_match_its_config_fails_loudly(policy_and_dataset, tmp_path):
    policy, _ = policy_and_dataset
    policy.save_pretrained(tmp_path)
    policy.config.ssm_layers = 3  # config now names one more SSM layer than the weights hold
    policy.config._save_pretrained(tmp_path)
    with pytest.raises(RuntimeError, match="missing=.*ssm"):
        ChronosPolicy.from_pretrained(tmp_path)
