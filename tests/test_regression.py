"""Chronos's numbers against a stored artifact: a change that alters the loss or the actions of a fixed
model on fixed inputs fails here. Regenerate deliberately with `python -m tests.artifacts.make_regression_artifact`."""

from pathlib import Path

import torch
from safetensors.torch import load_file

from tests.regression_case import make_case

ARTIFACT = Path(__file__).parent / "artifacts" / "chronos_regression.safetensors"


def test_loss_and_actions_match_the_stored_artifact():
    stored = load_file(ARTIFACT)
    policy, batch, observation, noise = make_case()
    weights = {k.removeprefix("weights/"): v for k, v in stored.items() if k.startswith("weights/")}
    policy.load_state_dict(weights, strict=True)
    torch.manual_seed(1)
    loss, _ = policy.forward(batch)
    torch.testing.assert_close(loss.detach().reshape(1), stored["expected/loss"], rtol=1e-5, atol=1e-6)
    policy.eval()
    torch.testing.assert_close(policy.predict_action_chunk(observation, noise=noise), stored["expected/chunk"], rtol=1e-5, atol=1e-6)
