"""Smoothness of what a policy executes, the property the paper credits the second-order bridge with on ALOHA
insertion (``docs/method.md``, "Ablations"). Pure functions of one episode's tensors; ``benchmarks.smoothness``
collects them from ``lerobot-eval``'s rollouts.

Units: normalised actions (the policy's action statistics, a = (raw - mean) / std) and control steps, so that
numbers compare across tasks, robots and control rates. Multiply a jerk by fps^3 for units per second^3.

Glossary:
    actions             the executed actions a_0..a_{T-1} of one episode, shape (T, A)
    chunks              the chunks the policy generated in that episode, in order, shape (N, H, A)
    steps               the control step at which each chunk was generated, shape (N,), increasing
    H, A                chunk horizon and action dimension
"""

import torch
from torch import Tensor


def normalise_actions(actions: Tensor, mean: Tensor, std: Tensor) -> Tensor:
    """(raw - mean) / std, the MEAN_STD normalisation of LeRobot's processors (with their epsilon of 1e-8).
    actions (..., A), mean and std (A,)."""
    return (actions - mean) / (std + 1e-8)


def mean_absolute_jerk(actions: Tensor) -> float | None:
    """Mean over steps t and action dimensions j of |a_{t+3,j} - 3 a_{t+2,j} + 3 a_{t+1,j} - a_{t,j}|, the third
    finite difference of the executed actions: jerk times Delta t^3, in normalised units per step^3.

    Exact for polynomials in t: zero for degree <= 2, 6 |c| for c t^3. actions (T, A); None when T < 4.
    """
    if actions.dim() != 2:
        raise ValueError(f"actions must have shape (T, A), got {tuple(actions.shape)}.")
    if actions.shape[0] < 4:
        return None
    jerk = torch.diff(actions.double(), n=3, dim=0)  # (T - 3, A)
    return jerk.abs().mean().item()


def chunk_boundary_jump(chunks: Tensor, steps: Tensor) -> float | None:
    """Mean over consecutive generated chunks c (at step t) and c' (at step t' = t + k, k < H) of
    mean_j |c'_{0,j} - c_{k,j}|: how far a new chunk's action for step t' lies from what the chunk before it had
    planned for that same step, in normalised units.

    With temporal ensembling k = 1 (a chunk every step); with a queue of n_action_steps, k = n_action_steps.
    Pairs with k >= H share no step and are skipped. chunks (N, H, A), steps (N,) increasing; None when no
    pair overlaps.
    """
    if chunks.dim() != 3 or steps.shape != chunks.shape[:1]:
        raise ValueError(f"chunks must be (N, H, A) and steps (N,), got {tuple(chunks.shape)} and {tuple(steps.shape)}.")
    gaps = torch.diff(steps)  # (N - 1,)
    if bool((gaps <= 0).any()):
        raise ValueError(f"steps must increase, got {steps.tolist()}.")
    overlapping = torch.nonzero(gaps < chunks.shape[1]).flatten()  # indices i of pairs (i, i + 1)
    if overlapping.numel() == 0:
        return None
    planned = chunks[overlapping, gaps[overlapping]]  # (P, A): c_i at step t_{i+1}
    new = chunks[overlapping + 1, 0]  # (P, A)
    return (new.double() - planned.double()).abs().mean().item()
