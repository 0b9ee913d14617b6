"""Regenerates tests/artifacts/chronos_regression.safetensors, the numbers test_regression.py pins.

    .venv/bin/python -m tests.artifacts.make_regression_artifact

Run it only when a change is meant to alter Chronos's numerics, and say so in the commit message.
"""

from pathlib import Path

import torch
from safetensors.torch import save_file

from tests.regression_case import make_case

if __name__ == "__main__":
    policy, batch, observation, noise = make_case()
    weights = {f"weights/{k}": v.clone().contiguous() for k, v in policy.state_dict().items()}  # before the step
    torch.manual_seed(1)
    loss, _ = policy.forward(batch)
    policy.eval()
    chunk = policy.predict_action_chunk(observation, noise=noise)
    tensors = dict(weights)
    tensors["expected/loss"] = loss.detach().reshape(1)
    tensors["expected/chunk"] = chunk
    save_file(tensors, Path(__file__).with_name("chronos_regression.safetensors"))
    print(f"loss {loss.item():.6f}, chunk[0, 0] {chunk[0, 0].tolist()}")
