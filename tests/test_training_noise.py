"""Training draws keyed on (seed, step, sample): the same whatever the rest of the batch and the global RNG,
advanced by training steps, saved with the weights."""

import pytest
import torch
from safetensors.torch import load_file, save_file

from lerobot_chronos.modeling_chronos import ChronosPolicy
from lerobot_chronos.training_noise import TrainingNoise
from tests.helpers import config_for, episode_dataset, first_frames_batch

SHAPE = dict(k=2, horizon=4, action_dim=3)


def test_a_samples_draws_do_not_depend_on_the_rest_of_the_batch():
    noise = TrainingNoise()
    both = noise.draw(torch.tensor([5, 9]), torch.tensor([3, 4]), **SHAPE)
    first = noise.draw(torch.tensor([5]), torch.tensor([3]), **SHAPE)
    second = noise.draw(torch.tensor([9]), torch.tensor([4]), **SHAPE)
    assert both.latents.shape == (7, 2, 4, 3) and both.times.shape == (7,) and both.bridge_noise.shape == (7, 4, 3)
    for field in ("latents", "times", "bridge_noise"):  # steps and weights index and weigh within the batch
        assert torch.equal(getattr(both, field), torch.cat([getattr(first, field), getattr(second, field)]))


def test_draws_follow_seed_step_and_sample_and_not_the_global_rng():
    noise, other_seed = TrainingNoise(), TrainingNoise()
    assert int(noise.seed) != int(other_seed.seed)
    sample, length = torch.tensor([5]), torch.tensor([3])
    reference = noise.draw(sample, length, **SHAPE).latents
    torch.manual_seed(123)
    assert torch.equal(noise.draw(sample, length, **SHAPE).latents, reference)
    assert not torch.equal(noise.draw(torch.tensor([6]), length, **SHAPE).latents, reference)
    assert not torch.equal(other_seed.draw(sample, length, **SHAPE).latents, reference)
    noise.advance()
    assert int(noise.step) == 1 and not torch.equal(noise.draw(sample, length, **SHAPE).latents, reference)


def test_draws_are_standard_normal_and_uniform():
    """z ~ N(0, I) (eq. imle_samples), s ~ U(0, 1) and eps ~ N(0, I) (eq. noisy_bridge): 8000 steps, so the
    sample means and standard deviations lie within 0.03 of 0, 1 and 1/2, 1/sqrt(12) (the standard error of the
    mean of s is 0.003)."""
    draws = TrainingNoise().draw(torch.arange(100), torch.full((100,), 80), **SHAPE)
    for normal in (draws.latents, draws.bridge_noise):
        assert abs(normal.mean().item()) < 0.03 and abs(normal.std().item() - 1) < 0.03
    assert 0 <= draws.times.min() and draws.times.max() < 1
    assert abs(draws.times.mean().item() - 0.5) < 0.03 and abs(draws.times.std().item() - 12**-0.5) < 0.03


def test_a_head_loss_subset_takes_m_distinct_steps_per_episode_weighted_to_the_every_step_mean():
    """head_loss_steps = m: m distinct steps of each longer episode, every step of an episode of at most m steps,
    weights L_b / (m_b n) summing to 1; the subset is keyed like the other draws."""
    noise = TrainingNoise()
    lengths = torch.tensor([10, 3, 7])
    draws = noise.draw(torch.tensor([0, 10, 13]), lengths, head_loss_steps=4, **SHAPE)
    steps = draws.steps.tolist()
    assert len(steps) == 4 + 3 + 4 and draws.latents.shape == (11, 2, 4, 3) and draws.times.shape == (11,)
    first, second, third = steps[:4], steps[4:7], steps[7:]
    assert first == sorted(set(first)) and all(0 <= t < 10 for t in first)
    assert second == [10, 11, 12]  # the 3-step episode takes all its steps
    assert third == sorted(set(third)) and all(13 <= t < 20 for t in third)
    expected = [10 / (4 * 20)] * 4 + [1 / 20] * 3 + [7 / (4 * 20)] * 4
    torch.testing.assert_close(draws.weights, torch.tensor(expected))
    assert torch.equal(noise.draw(torch.tensor([0, 10, 13]), lengths, head_loss_steps=4, **SHAPE).steps, draws.steps)
    noise.advance()
    assert not torch.equal(noise.draw(torch.tensor([0, 10, 13]), lengths, head_loss_steps=4, **SHAPE).steps, draws.steps)


def test_a_subset_as_large_as_the_episode_draws_what_every_step_draws():
    noise = TrainingNoise()
    every = noise.draw(torch.tensor([5, 9]), torch.tensor([3, 4]), **SHAPE)
    for m in (4, 100):
        for taken, full in zip(noise.draw(torch.tensor([5, 9]), torch.tensor([3, 4]), head_loss_steps=m, **SHAPE), every):
            assert torch.equal(taken, full)
    assert every.steps.tolist() == list(range(7)) and torch.allclose(every.weights, torch.full((7,), 1 / 7))


def test_head_loss_subsets_are_uniform_over_the_valid_steps():
    """2000 draws of m = 2 of 8 steps: each step is taken with probability 1/4 (binomial standard error 0.0097,
    tolerance 0.04)."""
    draws = TrainingNoise().draw(torch.arange(2000), torch.full((2000,), 8), head_loss_steps=2, **SHAPE)
    frequency = torch.bincount(draws.steps % 8, minlength=8) / 2000
    assert (frequency - 0.25).abs().max() < 0.04, frequency


@pytest.fixture()
def policy_and_batch(reach_dataset_root):
    cfg = config_for(reach_dataset_root)
    return ChronosPolicy(cfg), first_frames_batch(episode_dataset(reach_dataset_root, cfg), [0, 1])


def test_training_steps_advance_the_counter_and_evaluation_does_not(policy_and_batch):
    policy, batch = policy_and_batch
    first, _ = policy.forward(batch)
    assert int(policy.training_noise.step) == 1
    policy.eval()
    torch.manual_seed(7)
    second, _ = policy.forward(batch)
    torch.manual_seed(8)
    third, _ = policy.forward(batch)
    assert int(policy.training_noise.step) == 1 and torch.equal(second, third) and not torch.equal(first, second)


def test_a_batch_without_the_frame_index_is_refused(policy_and_batch):
    policy, batch = policy_and_batch
    del batch["index"]
    with pytest.raises(KeyError, match="dataset frame `index`"):
        policy.forward(batch)


def test_a_checkpoint_without_the_training_noise_state_loads_with_a_fresh_one(policy_and_batch, tmp_path):
    policy, _ = policy_and_batch
    policy.save_pretrained(tmp_path)
    weights = load_file(tmp_path / "model.safetensors")
    save_file({k: v for k, v in weights.items() if not k.startswith("training_noise.")}, tmp_path / "model.safetensors")
    loaded = ChronosPolicy.from_pretrained(tmp_path)
    assert int(loaded.training_noise.step) == 0
    for key, value in loaded.model.state_dict().items():
        assert torch.equal(value, weights[f"model.{key}"]), key


@pytest.mark.parametrize("generator", ["imle", "regression", "diffusion", "flow_matching"])
def test_the_loss_of_every_action_head_ignores_the_global_rng(reach_dataset_root, generator):
    """The ablations' heads draw from the keyed draws too, so their runs resume exactly as the full model's."""
    cfg = config_for(reach_dataset_root, action_generator=generator, use_bridge=generator in ("imle", "regression"))
    policy = ChronosPolicy(cfg).eval()  # eval: the step counter stays, so both calls get the same draws
    batch = first_frames_batch(episode_dataset(reach_dataset_root, cfg), [0, 1])
    torch.manual_seed(7)
    first, _ = policy.forward(batch)
    torch.manual_seed(8)
    second, _ = policy.forward(batch)
    assert torch.equal(first, second)
