"""2,000 control steps of the CPU preset in one episode, without an env: the actions stay finite and every SSM
layer's recurrent state stays bounded (the selective SSM is contractive: exp(Delta A) < 1 for A < 0, so with
bounded inputs h_t cannot grow). The 10,000-step run in an env is ``python -m benchmarks.long_rollout``."""

import torch

from benchmarks import common

STEPS = 2000


def test_two_thousand_steps_keep_actions_finite_and_the_ssm_state_bounded():
    policy = common.make_chronos(False, "cpu", queue=True)  # a chunk every chunk_size steps: the SSM steps each one
    generator = torch.Generator().manual_seed(0)
    norms = []  # (STEPS, layers)
    with torch.inference_mode():
        for _ in range(STEPS):
            observation = {  # a new, bounded observation every step (z-scored units)
                key: torch.randn(1, *feature.shape, generator=generator).clamp(-3, 3)
                for key, feature in policy.config.input_features.items()
            }
            action = policy.select_action(observation)
            assert bool(torch.isfinite(action).all())
            norms.append([float(cache.ssm_state.norm()) for cache in policy.ssm_state])
    norms = torch.tensor(norms)
    assert bool(torch.isfinite(norms).all())
    first, second = norms[: STEPS // 2].amax(0), norms[STEPS // 2 :].amax(0)
    assert bool((first > 0).all())
    # Not growing: the second thousand steps stay within the first thousand's range (iid inputs, stationary state).
    assert bool((second <= 1.25 * first).all()), (first, second)
    assert policy.last_step is not None and len(policy.ssm_state) == policy.config.ssm_layers
    policy.reset()
    assert policy.ssm_state is None
