"""Peak RSS growth and wall time of one whole-episode Chronos training step (forward + backward of
``ChronosPolicy.forward``, state only) vs episode length L, each L in a fresh process.

    .venv/bin/python -m benchmarks.training_memory --mem-lengths 50 100 200 400 800
"""

import multiprocessing
import statistics
from concurrent.futures import ProcessPoolExecutor
from time import perf_counter

import torch
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from benchmarks import common
from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.modeling_chronos import ACTION_IS_PAD, SAMPLE_INDEX, ChronosPolicy


def training_batch(cfg: ChronosConfig, batch: int, length: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """The episode window the dataset would return: (B, 2T, ...) per key, T = max_episode_length, with the
    episode's L valid frames at window indices [T, T + L) after T pads (``episodes_from_windows``)."""
    window = 2 * cfg.max_episode_length
    g = torch.Generator().manual_seed(seed)
    is_pad = torch.ones(batch, window, dtype=torch.bool)  # (B, 2T)
    is_pad[:, cfg.max_episode_length : cfg.max_episode_length + length] = False
    return {
        OBS_STATE: torch.randn(batch, window, common.STATE_DIM, generator=g),  # (B, 2T, 14)
        OBS_ENV_STATE: torch.randn(batch, window, common.ENV_DIM, generator=g),  # (B, 2T, 7)
        ACTION: torch.randn(batch, window, common.ACTION_DIM, generator=g),  # (B, 2T, 14)
        ACTION_IS_PAD: is_pad,
        SAMPLE_INDEX: torch.arange(batch) * length,  # (B,) each episode's first frame in a dataset of them
    }


def _status_mb(field_name: str) -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field_name + ":"):
                return int(line.split()[1]) / 1024  # kB
    raise RuntimeError(f"{field_name} not in /proc/self/status")


def _reset_peak_rss() -> bool:
    """Reset VmHWM to the current RSS (Linux clear_refs 5). ru_maxrss cannot be used: after fork + exec it
    keeps the parent's high-water mark."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def train_step(length: int, batch: int, steps: int, size: str, threads: int) -> dict:
    """Runs in a fresh interpreter. Build the policy and the batch, warm up with one step on a 1-frame
    episode in the same window (one-time allocations, oneDNN primitives), reset the peak-RSS mark, then
    `steps` forward+backward passes on the whole L-frame episodes: the first gives the peak-RSS growth,
    all give wall times."""
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = common.chronos_config(False, size, queue=False, max_episode_length=length)
    policy = ChronosPolicy(cfg).train()
    data = training_batch(cfg, batch, length)
    warm = training_batch(cfg, batch, 1)
    loss, _ = policy.forward(warm)
    loss.backward()
    policy.zero_grad(set_to_none=True)
    del loss
    rss_before = _status_mb("VmRSS")
    reset = _reset_peak_rss()
    hwm_before = _status_mb("VmHWM")
    times, losses, hwm_after = [], [], None
    for i in range(steps):
        policy.zero_grad(set_to_none=True)
        start = perf_counter()
        loss, _ = policy.forward(data)
        loss.backward()
        times.append(perf_counter() - start)
        losses.append(loss.item())
        if i == 0:
            hwm_after = _status_mb("VmHWM")
    return {
        "length": length,
        "batch": batch,
        "config": size,
        "rss_before_mb": round(rss_before, 1),
        "hwm_before_mb": round(hwm_before, 1),
        "hwm_after_mb": round(hwm_after, 1),
        "peak_growth_mb": round(hwm_after - rss_before, 1),
        # Without clear_refs the mark may still hold an earlier, higher peak that hides this step's.
        "peak_reset": reset,
        "masked_by_earlier_peak": (not reset) and hwm_after <= hwm_before,
        "step_s": [round(t, 4) for t in times],
        "loss": losses[0],
        "params_m": round(common.n_params(policy), 2),
    }


def run(args) -> dict:
    rows = []
    for length in args.mem_lengths:
        common.log(f"memory: L={length}, B={args.mem_batch}, fresh process")
        # "spawn": a new interpreter, not a fork that would share this process's pages and peak.
        with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as fresh:
            rows.append(
                fresh.submit(train_step, length, args.mem_batch, args.train_steps, args.mem_size, args.threads).result()
            )
    return {"memory": {"config": args.mem_size, "batch": args.mem_batch, "threads": args.threads, "rows": rows}}


def report(results: dict) -> list[str]:
    if "memory" not in results:
        return []
    mem = results["memory"]
    out = [
        f"## 4. One whole-episode training step vs L ({mem['config']} config, state only, B = {mem['batch']} "
        "episodes, forward + backward of `ChronosPolicy.forward`, fresh process per L)",
        "",
        "| L | tokens B*L | peak RSS growth (MB) | MB per token | step (s) |",
        "|---:|---:|---:|---:|---:|",
    ]
    for row in mem["rows"]:
        tokens = row["batch"] * row["length"]
        flag = " (masked)" if row["masked_by_earlier_peak"] else ""
        out.append(
            f"| {row['length']} | {tokens} | {common.fmt(row['peak_growth_mb'], 0)}{flag} | "
            f"{row['peak_growth_mb'] / tokens:.2f} | {statistics.median(row['step_s']):.2f} |"
        )
    out.append("")
    out.append(
        "Peak RSS growth: VmHWM after the first forward+backward (reset to the current RSS just before it with "
        "/proc/self/clear_refs) minus the RSS just before it; model, batch and a warm-up step on a 1-frame "
        "episode already done; gradients included, no optimizer state. 'step': median wall time of "
        f"{results['args']['train_steps']} forward+backward steps, {mem['threads']} thread(s)."
    )
    out.append("")
    return out


def add_arguments(p) -> None:
    p.add_argument("--mem-lengths", type=int, nargs="*", default=[50, 100, 200, 400, 800])
    p.add_argument("--mem-batch", type=int, default=2)
    p.add_argument("--mem-size", default="cpu", choices=list(common.CHRONOS_SIZES))
    p.add_argument("--train-steps", type=int, default=3, help="training steps per L (the first gives memory)")


MEASUREMENT = common.Measurement("memory", add_arguments, run, report)


def main(argv: list[str] | None = None) -> None:
    common.main(__spec__.name, "Chronos training-step memory on CPU", __doc__.split("\n\n")[0], [MEASUREMENT], argv)


if __name__ == "__main__":
    main()
