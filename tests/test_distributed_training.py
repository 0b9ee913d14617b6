"""Chronos trained by several processes: LeRobot's `accelerate launch ... lerobot-train` on two CPU processes
(gloo), and two DDP processes set up as lerobot-train sets them up, against one process holding both episodes."""

import json
import os
import socket
import sys
import time
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp
from lerobot.datasets import EpisodeAwareSampler
from lerobot.policies.factory import make_pre_post_processors
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE

from lerobot_chronos.modeling_chronos import ChronosPolicy, episodes_from_windows
from tests.conftest import write_reach_dataset
from tests.helpers import LEROBOT_TRAIN, config_for, episode_dataset, first_frames_batch, lerobot_train_flags, run_command

ACCELERATE = Path(sys.executable).parent / "accelerate"
LENGTHS = [10, 10, 13, 7]
PAIRS = ((0, 1), (2, 3))  # the first two steps' episodes, one on each process: same lengths, then different ones
SAMPLED_STEPS = 2  # steps each process then takes from LeRobot's sampler


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def dataset_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("data") / "reach"
    write_reach_dataset(root, lengths=LENGTHS)
    return root


@pytest.fixture(scope="module")
def two_process_run(dataset_root, tmp_path_factory) -> tuple[Path, str]:
    """The multi-GPU command of docs/usage.md on two CPU processes: --policy.device=cpu makes lerobot-train's
    Accelerator run them as accelerate's MULTI_CPU (gloo). (`accelerate launch --cpu` would start one process.)"""
    output_dir = tmp_path_factory.mktemp("train") / "run"
    launch = [ACCELERATE, "launch", "--multi_gpu", "--num_processes=2", "--num_machines=1", "--mixed_precision=no"]
    launch += ["--dynamo_backend=no", f"--main_process_port={_free_port()}", LEROBOT_TRAIN]
    train = [*lerobot_train_flags(dataset_root, output_dir), "--steps=3", "--batch_size=1", "--save_freq=3"]
    return output_dir / "checkpoints" / "last", run_command([*launch, *train])


def test_accelerate_launch_runs_lerobot_train_on_two_processes(two_process_run):
    checkpoint, log = two_process_run
    assert "Effective batch size: 1 x 2 = 2" in log
    saved = json.loads((checkpoint / "training_state" / "training_step.json").read_text())
    assert saved == {"step": 3, "num_processes": 2, "batch_size": 1}


def test_the_main_process_checkpoint_loads_and_gives_actions(two_process_run):
    pretrained = two_process_run[0] / "pretrained_model"
    policy = ChronosPolicy.from_pretrained(pretrained)
    preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path=str(pretrained))
    assert int(policy.training_noise.step) == 3  # the training steps taken, saved with the weights
    policy.eval().reset()
    observation = {OBS_STATE: torch.zeros(3), OBS_ENV_STATE: torch.tensor([0.5, -0.5])}
    actions = torch.stack([postprocessor(policy.select_action(preprocessor(observation))) for _ in range(3)])
    assert actions.shape == (3, 1, 3) and bool(torch.isfinite(actions).all())


def _ddp_worker(rank: int, port: int, dataset_root: Path, out: Path) -> None:
    """One of two processes, set up as lerobot-train sets them up (accelerate's Accelerator and DDP wrapper,
    LeRobot's EpisodeAwareSampler sharded by accelerate, batch 1), except find_unused_parameters=False (LeRobot
    passes True): DDP then raises at the next step if a parameter got no gradient. Steps: episode pair[rank] of
    each of PAIRS, then SAMPLED_STEPS from the sampler, no optimizer step. Writes what it saw and, on rank 0, the
    gradients of the PAIRS steps."""
    from accelerate import Accelerator
    from accelerate.utils import DistributedDataParallelKwargs

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), LOCAL_RANK=str(rank))
    os.environ.update(WORLD_SIZE="2", LOCAL_WORLD_SIZE="2", OMP_NUM_THREADS="1")
    torch.set_num_threads(1)
    accelerator = Accelerator(cpu=True, kwargs_handlers=[DistributedDataParallelKwargs(find_unused_parameters=False)])
    cfg = config_for(dataset_root)
    torch.manual_seed(0)
    policy = ChronosPolicy(cfg)
    dataset = episode_dataset(dataset_root, cfg)
    episodes = dataset.meta.episodes
    sampler = EpisodeAwareSampler(episodes["dataset_from_index"], episodes["dataset_to_index"], shuffle=True, seed=0)
    ddp_policy, loader = accelerator.prepare(policy, torch.utils.data.DataLoader(dataset, batch_size=1, sampler=sampler))
    trainable = [(name, p) for name, p in policy.named_parameters() if p.requires_grad]

    def step(batch) -> tuple[list[str], dict[str, torch.Tensor]]:
        loss, _ = ddp_policy(batch)
        accelerator.backward(loss)
        without_gradient = [name for name, p in trainable if p.grad is None]
        gradients = {name: p.grad.clone() for name, p in trainable if p.grad is not None}
        ddp_policy.zero_grad(set_to_none=True)
        return without_gradient, gradients

    record = {"without_gradient": [], "gradients": [], "items": []}
    for pair in PAIRS:
        without_gradient, gradients = step(first_frames_batch(dataset, [pair[rank]]))
        record["without_gradient"].append(without_gradient)
        record["gradients"].append(gradients if rank == 0 else None)
    for batch, _ in zip(loader, range(SAMPLED_STEPS)):
        observations, _, valid = episodes_from_windows(batch, list(cfg.input_features), cfg.max_episode_length)
        length = int(valid.sum())
        record["items"].append(
            {"index": int(batch["index"]), "episode": int(batch["episode_index"]), "length": length,
             "states": observations[OBS_STATE][0, :length].clone()}
        )
        record["without_gradient"].append(step(batch)[0])
    torch.save(record, out / f"rank{rank}.pt")
    accelerator.end_training()


@pytest.fixture(scope="module")
def ddp_records(dataset_root, tmp_path_factory) -> list[dict]:
    out = tmp_path_factory.mktemp("ddp")
    workers = mp.start_processes(
        _ddp_worker, args=(_free_port(), dataset_root, out), nprocs=2, join=False, start_method="spawn"
    )
    deadline = time.monotonic() + 240
    while not workers.join(timeout=5):
        if time.monotonic() > deadline:
            for process in workers.processes:
                process.kill()
            pytest.fail("the two DDP processes did not finish within 240 s")
    return [torch.load(out / f"rank{rank}.pt") for rank in range(2)]


def test_every_trainable_parameter_gets_a_gradient_in_every_ddp_step(ddp_records):
    for record in ddp_records:
        assert record["without_gradient"] == [[]] * (len(PAIRS) + SAMPLED_STEPS)


def test_each_process_trains_on_whole_episodes_of_its_own(ddp_records, dataset_root):
    dataset = episode_dataset(dataset_root, config_for(dataset_root))
    starts, stops = dataset.meta.episodes["dataset_from_index"], dataset.meta.episodes["dataset_to_index"]
    for record in ddp_records:
        for item in record["items"]:
            episode = item["episode"]
            start, stop = int(starts[episode]), int(stops[episode])
            assert start <= item["index"] < stop and item["length"] == LENGTHS[episode]
            truth = torch.stack([dataset.hf_dataset[i][OBS_STATE] for i in range(start, stop)])
            torch.testing.assert_close(item["states"], truth, rtol=0, atol=0)
    for first, second in zip(*(record["items"] for record in ddp_records), strict=True):
        assert first["index"] != second["index"]  # accelerate gives each process its own share of the sampler


@pytest.fixture(scope="module")
def one_process_gradient(dataset_root):
    """gradient(episodes, step): one process's gradient (all trainable parameters, flattened) at training step
    ``step`` from a batch of the listed episodes, the policy initialised as in the DDP processes."""
    cfg = config_for(dataset_root)
    dataset = episode_dataset(dataset_root, cfg)

    def gradient(episodes: list[int], step: int) -> torch.Tensor:
        torch.manual_seed(0)
        policy = ChronosPolicy(cfg)
        policy.training_noise.step.fill_(step)
        policy.forward(first_frames_batch(dataset, episodes))[0].backward()
        return torch.cat([p.grad.flatten() for p in policy.parameters() if p.requires_grad])

    return gradient


def _flat(gradients: dict[str, torch.Tensor]) -> torch.Tensor:
    return torch.cat([g.flatten() for g in gradients.values()])


def test_two_process_gradient_equals_one_process_on_both_episodes(ddp_records, one_process_gradient):
    """DDP averages the processes' gradients: (g_0 + g_1) / 2, g_r the gradient of the mean loss over process r's
    valid steps. For two episodes of the same length L that is the gradient of the mean over all 2L steps, which one
    process computes from a batch of both. Each episode's random draws are keyed on its sample and the step, not on
    its process (training_noise.py), so both sides draw the same numbers. Tolerance atol 1e-7, rtol 1e-6 (measured:
    1.5e-8 at most): float32 sums taken in another order (matrix products of 1 and 2 rows, DDP's sum then halving).
    The first episode's gradient alone is 75% (in norm) away from the pair's."""
    two_processes, one_process = _flat(ddp_records[0]["gradients"][0]), one_process_gradient(list(PAIRS[0]), step=0)
    torch.testing.assert_close(two_processes, one_process, rtol=1e-6, atol=1e-7)
    first_alone = one_process_gradient([PAIRS[0][0]], step=0)
    assert (first_alone - one_process).norm() > 0.5 * one_process.norm()


def test_with_episodes_of_different_lengths_each_process_mean_weighs_the_same(ddp_records, one_process_gradient):
    """Lengths 13 and 7: two processes average the two episodes' mean losses, (g_a + g_b) / 2, while one process
    holding both takes the mean over all 20 steps, (13 g_a + 7 g_b) / 20 (15.6% away here, in norm). Same tolerance."""
    a, b = PAIRS[1]
    g_a, g_b = one_process_gradient([a], step=1), one_process_gradient([b], step=1)
    two_processes = _flat(ddp_records[0]["gradients"][1])
    torch.testing.assert_close(two_processes, (g_a + g_b) / 2, rtol=1e-6, atol=1e-7)
    one_process = one_process_gradient([a, b], step=1)
    la, lb = LENGTHS[a], LENGTHS[b]
    torch.testing.assert_close(one_process, (la * g_a + lb * g_b) / (la + lb), rtol=1e-6, atol=1e-7)
    assert (two_processes - one_process).norm() > 0.1 * one_process.norm()
