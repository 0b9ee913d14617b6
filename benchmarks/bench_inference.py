"""CPU cost of Chronos beside LeRobot's ACT and Diffusion Policy, measured in one run on one machine.

Sections (each can be skipped):
  1. ``select_action`` latency at batch 1, state only and state + one 480x640 camera, for Chronos
     (a CPU-sized and the paper-sized config; temporal ensembling and queue mode), ACT (temporal
     ensembling and its default queue) and Diffusion Policy (its defaults).
  2. Chronos latency at episode step t ~ 10 vs t ~ 2000 (must be flat: O(1) per step).
  3. The parallel (SSD) scan vs the token-by-token loop over L = 400 tokens.
  4. Peak RSS growth and wall time of one whole-episode training step vs episode length L, one fresh
     subprocess per L.
  5. Where a Chronos ``select_action`` call spends its time (per component).

The machine is shared, so the candidates of a section are interleaved round-robin over repeats, and
the report gives medians and paired ratios (median over repeats of the ratio measured in the same
repeat), not absolute claims. Policies are randomly initialised (no download), in eval mode, and get
the same already-normalised observations directly (the processor pipelines are not timed), inside
``torch.inference_mode()`` as ``lerobot-eval`` calls them.

The report (markdown) goes to stdout, progress to stderr, and every number to --out (JSON):

    .venv/bin/python benchmarks/bench_inference.py --out benchmarks/results/inference_cpu.json \
        > benchmarks/results/inference_cpu.md
"""

import argparse
import contextlib
import copy
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.metadata import version

import psutil
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.modeling_chronos import ACTION_IS_PAD, ChronosPolicy
from lerobot_chronos.ssm import SelectiveSSM, sequential_scan, ssd_scan

# Transfer-cube sizes: 14 joint positions, a 7-d cube pose, 14 joint commands; one ALOHA top camera.
STATE_DIM, ENV_DIM, ACTION_DIM = 14, 7, 14
OBS_IMAGE_TOP = f"{OBS_IMAGES}.top"
IMAGE_SHAPE = (3, 480, 640)  # (C, H, W)

# The CPU-sized Chronos; every other field keeps ChronosConfig's (paper-sized) default.
CPU_CHRONOS = dict(
    token_dim=256,
    ssm_layers=4,
    ssm_state_dim=64,
    ssm_head_dim=32,
    generator_dim=128,
    bridge_hidden_dim=128,
    condition_dim=256,
)
CHRONOS_SIZES = {"cpu": CPU_CHRONOS, "paper": {}}


def log(message: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


# --- Machine ------------------------------------------------------------------------------------------


def machine_info(threads: int) -> dict:
    model = "unknown"
    with contextlib.suppress(OSError), open("/proc/cpuinfo") as f:
        for line in f:
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return {
        "cpu_model": model,
        "logical_cores": os.cpu_count(),
        "affinity_cores": len(os.sched_getaffinity(0)),
        "memory_gib": round(psutil.virtual_memory().total / 2**30, 1),
        "torch_threads": threads,
        "torch": torch.__version__,
        "lerobot": version("lerobot"),
        "diffusers": _version_or_none("diffusers"),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cuda_available": torch.cuda.is_available(),
    }


def _version_or_none(name: str) -> str | None:
    try:
        return version(name)
    except Exception:
        return None


# --- Policies -----------------------------------------------------------------------------------------


def input_features(with_image: bool) -> dict[str, PolicyFeature]:
    features = {
        OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
        OBS_ENV_STATE: PolicyFeature(type=FeatureType.ENV, shape=(ENV_DIM,)),
    }
    if with_image:
        features[OBS_IMAGE_TOP] = PolicyFeature(type=FeatureType.VISUAL, shape=IMAGE_SHAPE)
    return features


def output_features() -> dict[str, PolicyFeature]:
    return {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))}


def observation(with_image: bool, seed: int = 0) -> dict[str, torch.Tensor]:
    """One batch-1 observation, already normalised (z-scored state, image in [0, 1])."""
    g = torch.Generator().manual_seed(seed)
    obs = {
        OBS_STATE: torch.randn(1, STATE_DIM, generator=g),  # (1, 14)
        OBS_ENV_STATE: torch.randn(1, ENV_DIM, generator=g),  # (1, 7)
    }
    if with_image:
        obs[OBS_IMAGE_TOP] = torch.rand(1, *IMAGE_SHAPE, generator=g)  # (1, 3, 480, 640)
    return obs


def chronos_config(with_image: bool, size: str, queue: bool, **overrides) -> ChronosConfig:
    mode = {}
    if queue:  # execute every chunk to its end: one chunk per chunk_size control steps
        mode = dict(temporal_ensemble_coeff=None, n_action_steps=ChronosConfig.chunk_size)
    return ChronosConfig(
        input_features=input_features(with_image),
        output_features=output_features(),
        device="cpu",
        pretrained_backbone_weights=None,
        **CHRONOS_SIZES[size],
        **mode,
        **overrides,
    )


def make_chronos(with_image: bool, size: str, queue: bool) -> ChronosPolicy:
    torch.manual_seed(0)
    return ChronosPolicy(chronos_config(with_image, size, queue)).eval()


def make_act(with_image: bool, ensemble: bool) -> ACTPolicy:
    mode = dict(n_action_steps=1, temporal_ensemble_coeff=0.01) if ensemble else {}
    cfg = ACTConfig(
        input_features=input_features(with_image),
        output_features=output_features(),
        device="cpu",
        pretrained_backbone_weights=None,
        **mode,
    )
    torch.manual_seed(0)
    return ACTPolicy(cfg).eval()


def make_diffusion(with_image: bool, inference_steps: int | None):
    try:
        from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
        from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    except ImportError as e:  # diffusers missing
        raise ImportError(
            "Diffusion Policy needs `lerobot[diffusion]`: pip install -e '.[bench]'"
        ) from e
    cfg = DiffusionConfig(
        input_features=input_features(with_image),
        output_features=output_features(),
        device="cpu",
        pretrained_backbone_weights=None,
        num_inference_steps=inference_steps,
    )
    torch.manual_seed(0)
    return DiffusionPolicy(cfg).eval()


def will_generate(policy) -> bool:
    """Whether the next select_action call of this policy produces a new action chunk."""
    if isinstance(policy, ChronosPolicy):
        return policy._ensembler is not None or not policy._action_queue
    if isinstance(policy, ACTPolicy):
        return policy.config.temporal_ensemble_coeff is not None or not policy._action_queue
    return len(policy._queues[ACTION]) == 0  # DiffusionPolicy


def n_params(policy) -> float:
    return sum(p.numel() for p in policy.parameters()) / 1e6


# --- 1. select_action latency -------------------------------------------------------------------------


@dataclass
class Measured:
    """Per round-robin repeat: latencies of the generating calls, of the other calls, amortised per step."""

    gen: list[list[float]] = field(default_factory=list)
    other: list[list[float]] = field(default_factory=list)
    per_step: list[float] = field(default_factory=list)


@dataclass
class Candidate:
    key: str
    policy: object
    mode: str  # what a call does, for the report
    cycle: int  # control steps per chunk: 1 when every call generates, else n_action_steps
    calls_per_block: int
    repeats: int
    threads: list[int]
    results: dict[int, Measured] = field(default_factory=dict)


def force_new_chunk(policy) -> None:
    """Empty the action queue, as if its last action had just been executed, so the next call generates."""
    if isinstance(policy, (ChronosPolicy, ACTPolicy)):
        if getattr(policy, "_action_queue", None) is not None:
            policy._action_queue.clear()
    else:  # DiffusionPolicy: observations stay queued
        policy._queues[ACTION].clear()


def run_block(candidate: Candidate, obs: dict, threads: int) -> None:
    """calls_per_block consecutive calls; in queue modes the first one generates a chunk, the others pop."""
    if candidate.cycle > 1:
        force_new_chunk(candidate.policy)
    gen, other = [], []
    with torch.inference_mode():
        for _ in range(candidate.calls_per_block):
            generates = will_generate(candidate.policy)
            batch = dict(obs)  # Diffusion pops / adds keys
            start = time.perf_counter()
            candidate.policy.select_action(batch)
            elapsed = time.perf_counter() - start
            (gen if generates else other).append(elapsed)
    if len(gen) != (candidate.calls_per_block if candidate.cycle == 1 else 1):
        raise RuntimeError(f"{candidate.key}: expected the block to start with one generating call, got {len(gen)}")
    # Amortised cost of one control step: one generating call per `cycle` steps, the rest cheap.
    per_step = median(gen) if candidate.cycle == 1 else (gen[0] + (candidate.cycle - 1) * median(other)) / candidate.cycle
    m = candidate.results.setdefault(threads, Measured())
    m.gen.append(gen)
    m.other.append(other)
    m.per_step.append(per_step)


def warm_up(candidate: Candidate, obs: dict) -> None:
    """One generating call (Diffusion with a single denoising step), then reset."""
    policy = candidate.policy
    diffusion = getattr(policy, "diffusion", None)
    saved = None
    if diffusion is not None:
        saved, diffusion.num_inference_steps = diffusion.num_inference_steps, 1
    with torch.inference_mode():
        policy.reset()
        policy.select_action(dict(obs))
    if diffusion is not None:
        diffusion.num_inference_steps = saved
    policy.reset()


def latency_candidates(with_image: bool, args) -> list[Candidate]:
    repeats = args.repeats_image if with_image else args.repeats_state
    te_calls = args.te_calls_image if with_image else args.te_calls_state
    q_calls = args.queue_calls
    threads = args.latency_threads
    chunk = ChronosConfig.chunk_size
    out = []
    for size in ("cpu", "paper"):
        out.append(Candidate(
            f"chronos_{size}_te", make_chronos(with_image, size, queue=False),
            f"every call: state token + SSM step + IMLE chunk (H={chunk}) + {ChronosConfig.bridge_steps} bridge"
            " steps + temporal ensemble", 1, te_calls, repeats, threads))
        out.append(Candidate(
            f"chronos_{size}_queue", make_chronos(with_image, size, queue=True),
            f"queue, n_action_steps={chunk}: every call makes the state token and steps the SSM; 1 call in {chunk}"
            " also makes the chunk", chunk, q_calls, repeats, threads))
    act_te = make_act(with_image, ensemble=True)
    out.append(Candidate(
        "act_te", act_te,
        f"n_action_steps=1, temporal_ensemble_coeff=0.01: every call predicts a {act_te.config.chunk_size}-step chunk",
        1, te_calls, repeats, threads))
    act_q = make_act(with_image, ensemble=False)
    out.append(Candidate(
        "act_queue", act_q,
        f"defaults (chunk_size={act_q.config.chunk_size}, n_action_steps={act_q.config.n_action_steps}): 1 call in"
        f" {act_q.config.n_action_steps} predicts a chunk, the others pop", act_q.config.n_action_steps, q_calls,
        repeats, threads))
    if not args.skip_diffusion:
        diff = make_diffusion(with_image, args.diffusion_inference_steps)
        steps = diff.diffusion.num_inference_steps
        out.append(Candidate(
            "diffusion", diff,
            f"defaults: 1 call in {diff.config.n_action_steps} runs {steps} {diff.config.noise_scheduler_type} denoising"
            f" steps of the U-Net (horizon {diff.config.horizon}, n_obs_steps {diff.config.n_obs_steps}), the others"
            " queue the observation and pop", diff.config.n_action_steps, q_calls, min(args.diffusion_repeats, repeats),
            threads[:1]))
    return out


def paired_ratio(a: list[float | None], b: list[float | None]) -> float | None:
    """Median over repeats of a[r] / b[r] (both measured in the same round-robin repeat)."""
    ratios = [x / y for x, y in zip(a, b, strict=False) if x is not None and y]
    return median(ratios)


def bench_latency(with_image: bool, args) -> dict:
    setting = "state+image" if with_image else "state"
    log(f"latency [{setting}]: building policies")
    obs = observation(with_image)
    candidates = latency_candidates(with_image, args)
    torch.set_num_threads(args.latency_threads[0])
    for c in candidates:
        log(f"  warm-up {c.key}")
        warm_up(c, obs)
    for r in range(max(c.repeats for c in candidates)):
        for threads in args.latency_threads:
            torch.set_num_threads(threads)
            for c in candidates:
                if r < c.repeats and threads in c.threads:
                    run_block(c, obs, threads)
        log(f"  repeat {r + 1} done")
    torch.set_num_threads(args.threads)

    rows = []
    for threads in args.latency_threads:
        ref = next(c for c in candidates if c.key == "chronos_cpu_te").results[threads]
        ref_gen = [median(g) for g in ref.gen]
        for c in candidates:
            m = c.results.get(threads)
            if m is None:
                continue
            gen = [median(g) for g in m.gen]  # per repeat
            other = [median(o) for o in m.other if o]
            rows.append({
                "key": c.key,
                "threads": threads,
                "mode": c.mode,
                "params_m": round(n_params(c.policy), 2),
                "repeats": len(m.per_step),
                "calls_per_block": c.calls_per_block,
                "generating_call_ms": _ms(median(gen)),
                "other_call_ms": _ms(median(other)),
                "per_step_ms": _ms(median(m.per_step)),
                "generating_call_vs_chronos_cpu_te": _r(paired_ratio(gen, ref_gen)),
                "per_step_vs_chronos_cpu_te": _r(paired_ratio(m.per_step, ref.per_step)),
                "raw_generating_call_s": m.gen,
                "raw_other_call_s": m.other,
                "raw_per_step_s": m.per_step,
            })
    return {"setting": setting, "rows": rows}


def _ms(seconds: float | None) -> float | None:
    return None if seconds is None else round(seconds * 1000, 3)


def _r(ratio: float | None) -> float | None:
    return None if ratio is None else round(ratio, 3)


# --- 2. Flat latency over a long episode --------------------------------------------------------------


def bench_flat(args) -> dict:
    """One episode of --flat-steps calls, every call timed. A second copy of the policy, reset every
    20 calls (so always near t = 10), is called alternately with it: a same-moment reference that
    cancels the machine's load drift."""
    log(f"flat latency: {args.flat_steps} select_action calls, Chronos {args.flat_size} config, state only")
    obs = observation(with_image=False)
    policy = make_chronos(False, args.flat_size, queue=False)
    fresh = copy.deepcopy(policy)
    with torch.inference_mode():
        for p in (policy, fresh):  # warm-up, then a fresh episode
            p.select_action(dict(obs))
            p.reset()
        times, fresh_times = [], []
        for t in range(1, args.flat_steps + 1):
            start = time.perf_counter()
            policy.select_action(dict(obs))
            times.append(time.perf_counter() - start)
            if (t - 1) % 20 == 0:
                fresh.reset()
            start = time.perf_counter()
            fresh.select_action(dict(obs))
            fresh_times.append(time.perf_counter() - start)
    half = args.flat_window // 2
    early = slice(10 - half - 1, 10 + half)  # calls t = 10 - half .. 10 + half (1-based)
    late = slice(args.flat_steps - 2 * half - 1, args.flat_steps)  # the last 2 half + 1 calls
    early_ms, late_ms = median(times[early]) * 1000, median(times[late]) * 1000
    fresh_early_ms, fresh_late_ms = median(fresh_times[early]) * 1000, median(fresh_times[late]) * 1000
    bucket = max(1, args.flat_steps // 10)
    buckets = [
        {"t_from": i + 1, "t_to": min(i + bucket, args.flat_steps), "median_ms": _ms(median(times[i : i + bucket]))}
        for i in range(0, args.flat_steps, bucket)
    ]
    return {
        "config": args.flat_size,
        "threads": args.threads,
        "steps": args.flat_steps,
        "window_calls": 2 * half + 1,
        "early_window_t": [10 - half, 10 + half],
        "late_window_t": [args.flat_steps - 2 * half, args.flat_steps],
        "early_ms": round(early_ms, 3),
        "late_ms": round(late_ms, 3),
        "late_over_early": round(late_ms / early_ms, 3),
        "late_over_fresh_same_moment": round(late_ms / fresh_late_ms, 3),
        "fresh_early_ms": round(fresh_early_ms, 3),
        "fresh_late_ms": round(fresh_late_ms, 3),
        # (late / same-moment fresh copy) / (early / same-moment fresh copy): the load drift cancels.
        "late_over_early_load_corrected": round((late_ms / fresh_late_ms) / (early_ms / fresh_early_ms), 3),
        "buckets": buckets,
        "raw_s": times,
        "raw_fresh_s": fresh_times,
    }


# --- 3. Parallel scan vs token loop -------------------------------------------------------------------


def bench_scan(args) -> dict:
    cfg = chronos_config(False, args.scan_size, queue=False)
    length = args.scan_length
    torch.manual_seed(0)
    ssm = SelectiveSSM(
        d_model=cfg.token_dim, n_layers=cfg.ssm_layers, d_state=cfg.ssm_state_dim, expand=cfg.ssm_expand,
        d_conv=cfg.ssm_conv_width, head_dim=cfg.ssm_head_dim, chunk_size=cfg.ssm_scan_chunk_size,
    ).eval()
    heads, head_dim, d_state = ssm.blocks[0].mixer.n_heads, cfg.ssm_head_dim, cfg.ssm_state_dim
    log(f"scan: L={length}, batches {args.scan_batches}, {args.scan_repeats} repeats")

    def module_forward(x):
        return ssm(x)

    def module_loop(x):
        caches = ssm.alloc(x.shape[0])
        ys = []
        for t in range(x.shape[1]):
            y, caches = ssm.step(x[:, t], caches)  # (b, d)
            ys.append(y)
        return torch.stack(ys, dim=1)  # (b, l, d)

    results = []
    for b in args.scan_batches:
        g = torch.Generator().manual_seed(b)
        tokens = torch.randn(b, length, cfg.token_dim, generator=g)  # (b, l, d)
        xs = torch.randn(b, length, heads, head_dim, generator=g)  # (b, l, h, p)
        dt = torch.nn.functional.softplus(torch.randn(b, length, heads, generator=g) - 3)  # (b, l, h) > 0
        A = -torch.linspace(1.0, 16.0, heads)  # (h,)
        Bm = torch.randn(b, length, d_state, generator=g)  # (b, l, n)
        Cm = torch.randn(b, length, d_state, generator=g)  # (b, l, n)
        pairs = {
            "SelectiveSSM": (lambda: module_forward(tokens), lambda: module_loop(tokens)),
            "raw scan": (
                lambda: ssd_scan(xs, dt, A, Bm, Cm, cfg.ssm_scan_chunk_size, backend="torch")[0],
                lambda: sequential_scan(xs, dt, A, Bm, Cm)[0],
            ),
        }
        with torch.inference_mode():
            for name, (parallel, loop) in pairs.items():
                diff = (parallel() - loop()).abs().max().item()  # also the warm-up
                t_par, t_loop = [], []
                for _ in range(args.scan_repeats):
                    for fn, sink in ((parallel, t_par), (loop, t_loop)):
                        start = time.perf_counter()
                        fn()
                        sink.append(time.perf_counter() - start)
                results.append({
                    "what": name,
                    "batch": b,
                    "length": length,
                    "parallel_ms": _ms(median(t_par)),
                    "loop_ms": _ms(median(t_loop)),
                    "loop_over_parallel": _r(paired_ratio(t_loop, t_par)),
                    "max_abs_diff": diff,
                })
    return {
        "config": args.scan_size,
        "shapes": {"d_model": cfg.token_dim, "layers": cfg.ssm_layers, "heads": heads, "head_dim": head_dim,
                   "d_state": d_state, "scan_chunk": cfg.ssm_scan_chunk_size},
        "rows": results,
    }


# --- 4. Training-step memory vs episode length (child process per L) ----------------------------------


def training_batch(cfg: ChronosConfig, batch: int, length: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """The episode window the dataset would return: (B, 2T, ...) per key, T = max_episode_length, with the
    episode's L valid frames at window indices [T, T + L) after T pads (``episodes_from_windows``)."""
    window = 2 * cfg.max_episode_length
    g = torch.Generator().manual_seed(seed)
    is_pad = torch.ones(batch, window, dtype=torch.bool)  # (B, 2T)
    is_pad[:, cfg.max_episode_length : cfg.max_episode_length + length] = False
    return {
        OBS_STATE: torch.randn(batch, window, STATE_DIM, generator=g),  # (B, 2T, 14)
        OBS_ENV_STATE: torch.randn(batch, window, ENV_DIM, generator=g),  # (B, 2T, 7)
        ACTION: torch.randn(batch, window, ACTION_DIM, generator=g),  # (B, 2T, 14)
        ACTION_IS_PAD: is_pad,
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


def child_train_step(length: int, batch: int, steps: int, size: str) -> dict:
    """Runs in a fresh interpreter. Build the policy and the batch, warm up with one step on a 1-frame
    episode in the same window (one-time allocations, oneDNN primitives), reset the peak-RSS mark, then
    `steps` forward+backward passes on the whole L-frame episodes: the first gives the peak-RSS growth,
    all give wall times."""
    torch.manual_seed(0)
    cfg = chronos_config(False, size, queue=False, max_episode_length=length)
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
        start = time.perf_counter()
        loss, _ = policy.forward(data)
        loss.backward()
        times.append(time.perf_counter() - start)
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
        "params_m": round(n_params(policy), 2),
    }


def bench_memory(args) -> dict:
    rows = []
    for length in args.mem_lengths:
        log(f"memory: L={length}, B={args.mem_batch}, fresh subprocess")
        cmd = [
            sys.executable, os.path.abspath(__file__), "--child-train-step", str(length),
            "--mem-batch", str(args.mem_batch), "--train-steps", str(args.train_steps),
            "--mem-size", args.mem_size, "--threads", str(args.threads),
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"training-step child for L={length} failed:\n{proc.stderr[-4000:]}")
        rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    return {"config": args.mem_size, "batch": args.mem_batch, "threads": args.threads, "rows": rows}


# --- 5. Where select_action spends its time -----------------------------------------------------------


def _timed(store: dict[str, float], name: str, fn: Callable) -> Callable:
    def wrapper(*a, **kw):
        start = time.perf_counter()
        try:
            return fn(*a, **kw)
        finally:
            store[name] = store.get(name, 0.0) + time.perf_counter() - start

    return wrapper


def bench_breakdown(args) -> dict:
    """Wrap the components that ``select_action`` calls (instance attributes only) and time real calls."""
    rows = []
    for with_image in (False, True):
        for size in ("cpu", "paper"):
            obs = observation(with_image)
            policy = make_chronos(with_image, size, queue=False)
            with torch.inference_mode():
                policy.select_action(dict(obs))
                policy.reset()
            m = policy.model
            store: dict[str, float] = {}
            m.tokenizer.forward = _timed(store, "tokenizer (x_t)", m.tokenizer.forward)
            if m.tokenizer.backbone is not None:
                m.tokenizer.backbone.forward = _timed(store, "  of which ResNet18", m.tokenizer.backbone.forward)
            m.ssm.step = _timed(store, "SSM step", m.ssm.step)
            m.condition.forward = _timed(store, "condition c_t", m.condition.forward)
            m.generator.forward = _timed(store, "IMLE generator", m.generator.forward)
            m.refine = _timed(store, f"bridge ({policy.config.bridge_steps} field evals)", m.refine)
            policy._check_inputs = _timed(store, "input checks", policy._check_inputs)
            ensembler = policy._ensembler
            ensembler.update = _timed(store, "temporal ensemble", ensembler.update)
            calls = args.breakdown_calls_image if with_image else args.breakdown_calls_state
            per_call: list[dict[str, float]] = []
            with torch.inference_mode():
                for _ in range(calls):
                    store.clear()
                    start = time.perf_counter()
                    policy.select_action(dict(obs))
                    total = time.perf_counter() - start
                    named = sum(v for k, v in store.items() if not k.startswith("  "))
                    per_call.append({**store, "rest (latent AR(2), glue)": total - named, "total": total})
            parts = {k: _ms(median([c[k] for c in per_call])) for k in per_call[0]}
            rows.append({"setting": "state+image" if with_image else "state", "config": size, "calls": calls,
                         "median_ms": parts})
    return {"rows": rows}


def torch_profile(args) -> str:
    """Top operators of select_action (CPU config, state only), for a quick look; only with --profile."""
    from torch.profiler import ProfilerActivity, profile

    obs = observation(False)
    policy = make_chronos(False, "cpu", queue=False)
    with torch.inference_mode():
        for _ in range(5):
            policy.select_action(dict(obs))
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(20):
                policy.select_action(dict(obs))
    return prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15)


# --- Report -------------------------------------------------------------------------------------------


def fmt(value, digits: int = 1) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        if abs(value) >= 1000:
            return f"{value:,.0f}"
        return f"{value:.{digits}f}"
    return str(value)


LABELS = {
    "chronos_cpu_te": "Chronos CPU config, temporal ensembling (default)",
    "chronos_cpu_queue": "Chronos CPU config, queue (n_action_steps = 16)",
    "chronos_paper_te": "Chronos paper config, temporal ensembling (default)",
    "chronos_paper_queue": "Chronos paper config, queue (n_action_steps = 16)",
    "act_te": "ACT, temporal ensembling",
    "act_queue": "ACT, default queue",
    "diffusion": "Diffusion Policy, defaults",
}


def report(results: dict) -> str:
    args = argparse.Namespace(**results["args"])
    m = results["machine"]
    out = ["# Chronos vs ACT vs Diffusion Policy on CPU", ""]
    out.append(
        f"Machine: {m['cpu_model']}, {m['logical_cores']} logical cores ({m['affinity_cores']} usable), "
        f"{m['memory_gib']} GiB RAM; torch {m['torch']}; `torch.set_num_threads`: "
        f"{' and '.join(map(str, args.latency_threads))} interleaved in section 1, {m['torch_threads']} elsewhere; "
        f"lerobot {m['lerobot']}, diffusers {m['diffusers']}, Python {m['python']}; CUDA available: "
        f"{m['cuda_available']}."
    )
    out.append(
        f"Load average at start / end: {results['load_start']} / {results['load_end']} (the machine is shared; "
        f"candidates are interleaved round-robin and ratios are paired per repeat). Wall time of the run: "
        f"{results['wall_s']:.0f} s."
    )
    out.append(f"Command: `{results['command']}`")
    out.append("")

    for section in results.get("latency", []):
        title = "state only (14 + 7 env)" if section["setting"] == "state" else "state + one 480x640 camera"
        out.append(f"## 1. `select_action` latency at batch 1, {title}, action 14")
        out.append("")
        out.append(
            "| policy | threads | params (M) | generating call (ms) | other calls (ms) | per control step (ms) | "
            "generating call / Chronos-CPU-TE | per step / Chronos-CPU-TE | repeats x calls |"
        )
        out.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for row in section["rows"]:
            out.append(
                f"| {LABELS[row['key']]} | {row['threads']} | {fmt(row['params_m'])} | {fmt(row['generating_call_ms'])} | "
                f"{fmt(row['other_call_ms'], 2)} | {fmt(row['per_step_ms'])} | "
                f"{fmt(row['generating_call_vs_chronos_cpu_te'], 2)}x | {fmt(row['per_step_vs_chronos_cpu_te'], 2)}x | "
                f"{row['repeats']} x {row['calls_per_block']} |"
            )
        out.append("")
    if results.get("latency"):
        out.append("What a row measures:")
        seen = set()
        for row in results["latency"][0]["rows"]:
            if row["key"] not in seen:
                seen.add(row["key"])
                out.append(f"- {LABELS[row['key']]}: {row['mode']}.")
        out.append("")
        out.append(
            "'generating call': latency of a call that produces a new chunk, i.e. the cost of a control step "
            "when a fresh chunk is needed (every call under temporal ensembling). 'other calls': latency of calls that pop a "
            "queued action (Chronos still makes the state token and steps its SSM on those). 'per control step': "
            "the amortised cost, (generating + (n_action_steps - 1) x other) / n_action_steps per repeat. In queue "
            "modes a repeat empties the action queue (as if its last action had just been executed) and makes "
            "'calls' calls, the first of which generates. Each figure is the median within a repeat, then the "
            "median over repeats; ratios are the median over repeats of the ratio to Chronos-CPU-TE measured in the same repeat at the same thread count. Observations are "
            "random, already normalised and the same for every policy; the processor pipelines are not timed; "
            "random init, eval mode, `torch.inference_mode()`."
        )
        out.append("")

    if "flat" in results:
        f = results["flat"]
        out.append(
            f"## 2. Chronos latency vs episode step ({f['config']} config, state only, temporal ensembling, "
            f"{f['threads']} thread(s))"
        )
        out.append("")
        out.append("| window | this episode (ms) | fresh copy at t <= 20, same moment (ms) |")
        out.append("|---|---:|---:|")
        out.append(
            f"| t = {f['early_window_t'][0]}..{f['early_window_t'][1]} | {fmt(f['early_ms'], 2)} | "
            f"{fmt(f['fresh_early_ms'], 2)} |"
        )
        out.append(
            f"| t = {f['late_window_t'][0]}..{f['late_window_t'][1]} | {fmt(f['late_ms'], 2)} | "
            f"{fmt(f['fresh_late_ms'], 2)} |"
        )
        out.append("")
        out.append(
            f"t~{f['steps']} vs a t<=20 copy at the same moment: **{f['late_over_fresh_same_moment']:.3f}** (flat if "
            f"within 1.2). Ratio of the two windows of this episode, t~{f['steps']} / t~10: {f['late_over_early']:.3f} "
            f"(exposed to the load drift between the two moments); load-corrected, (late / fresh late) / (early / "
            f"fresh early): {f['late_over_early_load_corrected']:.3f}. Medians per {f['buckets'][0]['t_to']} steps: "
            + ", ".join(fmt(b["median_ms"], 2) for b in f["buckets"]) + " ms."
        )
        out.append("")

    if "scan" in results:
        s = results["scan"]
        sh = s["shapes"]
        out.append(
            f"## 3. Parallel scan vs token loop ({s['config']} config: d_model {sh['d_model']}, {sh['layers']} layers, "
            f"{sh['heads']} heads x {sh['head_dim']}, state {sh['d_state']}, scan chunk {sh['scan_chunk']}; forward only)"
        )
        out.append("")
        out.append("| what | B | L | parallel (ms) | loop (ms) | loop / parallel | max abs diff |")
        out.append("|---|---:|---:|---:|---:|---:|---:|")
        for row in s["rows"]:
            names = (
                ("`SelectiveSSM.forward`", "`SelectiveSSM.step` x L")
                if row["what"] == "SelectiveSSM"
                else ("`ssd_scan`", "`sequential_scan`")
            )
            out.append(
                f"| {names[0]} vs {names[1]} | {row['batch']} | {row['length']} | {fmt(row['parallel_ms'])} | "
                f"{fmt(row['loop_ms'])} | {fmt(row['loop_over_parallel'], 1)}x | {row['max_abs_diff']:.1e} |"
            )
        out.append("")

    if "memory" in results:
        mem = results["memory"]
        out.append(
            f"## 4. One whole-episode training step vs L ({mem['config']} config, state only, B = {mem['batch']} "
            "episodes, forward + backward of `ChronosPolicy.forward`, fresh process per L)"
        )
        out.append("")
        out.append("| L | tokens B*L | peak RSS growth (MB) | MB per token | step (s) |")
        out.append("|---:|---:|---:|---:|---:|")
        for row in mem["rows"]:
            tokens = row["batch"] * row["length"]
            flag = " (masked)" if row["masked_by_earlier_peak"] else ""
            out.append(
                f"| {row['length']} | {tokens} | {fmt(row['peak_growth_mb'], 0)}{flag} | "
                f"{row['peak_growth_mb'] / tokens:.2f} | {statistics.median(row['step_s']):.2f} |"
            )
        out.append("")
        out.append(
            "Peak RSS growth: VmHWM after the first forward+backward (reset to the current RSS just before it with "
            "/proc/self/clear_refs) minus the RSS just before it; model, batch and a warm-up step on a 1-frame "
            "episode already done; gradients included, no optimizer state. 'step': median wall time of "
            f"{args.train_steps} forward+backward steps, {results['memory']['threads']} thread(s)."
        )
        out.append("")

    if "breakdown" in results:
        out.append("## 5. Where a Chronos `select_action` call goes (temporal ensembling, medians per component)")
        out.append("")
        rows = results["breakdown"]["rows"]
        parts = list(rows[0]["median_ms"])
        for r in rows[1:]:
            parts += [p for p in r["median_ms"] if p not in parts]
        head = [f"{r['setting']}, {r['config']}" for r in rows]
        out.append("| component (ms) | " + " | ".join(head) + " |")
        out.append("|---|" + "---:|" * len(rows))
        for p in parts:
            out.append(f"| {p} | " + " | ".join(fmt(r["median_ms"].get(p), 2) for r in rows) + " |")
        out.append("")
    if "profile" in results:
        out.append("## Operator profile (CPU config, state only, 20 calls)")
        out.append("")
        out.append("```")
        out.append(results["profile"])
        out.append("```")
    return "\n".join(out)


# --- Main ---------------------------------------------------------------------------------------------


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="benchmarks/results/inference_cpu.json", help="JSON output path")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads outside section 1")
    p.add_argument("--latency-threads", type=int, nargs="+", default=[1, 2],
                   help="thread counts interleaved in section 1 (Diffusion runs at the first only)")
    p.add_argument("--skip", nargs="*", default=[], choices=["latency", "flat", "scan", "memory", "breakdown"])
    p.add_argument("--settings", nargs="*", default=["state", "image"], choices=["state", "image"])
    p.add_argument("--repeats-state", type=int, default=10, help="round-robin repeats, state-only latency")
    p.add_argument("--repeats-image", type=int, default=5, help="round-robin repeats, image latency")
    p.add_argument("--te-calls-state", type=int, default=3, help="calls per repeat when every call generates")
    p.add_argument("--te-calls-image", type=int, default=2)
    p.add_argument("--queue-calls", type=int, default=3, help="calls per repeat in queue modes (1 generates)")
    p.add_argument("--diffusion-repeats", type=int, default=1,
                   help="Diffusion queue cycles per setting (a default generation is ~1-2 min on 2 cores)")
    p.add_argument("--diffusion-inference-steps", type=int, default=None,
                   help="override Diffusion's denoising steps (default: its config's, 100 DDPM)")
    p.add_argument("--skip-diffusion", action="store_true")
    p.add_argument("--flat-steps", type=int, default=2000)
    p.add_argument("--flat-window", type=int, default=11, help="calls per window (odd)")
    p.add_argument("--flat-size", default="cpu", choices=list(CHRONOS_SIZES))
    p.add_argument("--scan-size", default="cpu", choices=list(CHRONOS_SIZES))
    p.add_argument("--scan-length", type=int, default=400)
    p.add_argument("--scan-batches", type=int, nargs="*", default=[1, 8])
    p.add_argument("--scan-repeats", type=int, default=5)
    p.add_argument("--mem-lengths", type=int, nargs="*", default=[50, 100, 200, 400, 800])
    p.add_argument("--mem-batch", type=int, default=2)
    p.add_argument("--mem-size", default="cpu", choices=list(CHRONOS_SIZES))
    p.add_argument("--train-steps", type=int, default=3, help="training steps per L (the first gives memory)")
    p.add_argument("--breakdown-calls-state", type=int, default=30)
    p.add_argument("--breakdown-calls-image", type=int, default=5)
    p.add_argument("--profile", action="store_true", help="also print torch.profiler's top operators")
    p.add_argument("--render", default=None, help="only re-render the markdown of a saved JSON")
    p.add_argument("--child-train-step", type=int, default=None, help=argparse.SUPPRESS)
    return p.parse_args(argv)


def main(argv=None) -> None:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.render:
        with open(args.render) as f:
            print(report(json.load(f)))
        return
    if args.child_train_step is not None:
        print(json.dumps(child_train_step(args.child_train_step, args.mem_batch, args.train_steps, args.mem_size)))
        return
    if args.flat_window % 2 == 0 or args.flat_window < 1:
        raise ValueError(f"--flat-window must be odd, got {args.flat_window}")
    if args.flat_steps < 10 + args.flat_window:
        raise ValueError(f"--flat-steps must be at least {10 + args.flat_window}, got {args.flat_steps}")

    started = time.time()
    results: dict = {
        "machine": machine_info(args.threads),
        "command": " ".join([os.path.relpath(sys.executable), *sys.argv]),
        "args": vars(args),
        "load_start": " ".join(f"{x:.2f}" for x in os.getloadavg()),
    }
    if "latency" not in args.skip:
        results["latency"] = [bench_latency(s == "image", args) for s in args.settings]
    if "flat" not in args.skip:
        results["flat"] = bench_flat(args)
    if "scan" not in args.skip:
        results["scan"] = bench_scan(args)
    if "memory" not in args.skip:
        results["memory"] = bench_memory(args)
    if "breakdown" not in args.skip:
        log("breakdown of select_action")
        results["breakdown"] = bench_breakdown(args)
    if args.profile:
        results["profile"] = torch_profile(args)
    results["load_end"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    results["wall_s"] = time.time() - started

    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
    print(report(results))


if __name__ == "__main__":
    main()
