"""What the CPU measurements share: the transfer-cube policies and observations they time, statistics of
the timings, the machine, and the driver that runs measurements, writes every number to JSON and prints
the markdown report.

Policies are randomly initialised (no download), in eval mode, and get the same already-normalised
observations directly (the processor pipelines are not timed). Chronos comes in two sizes: ``cpu``,
``lerobot_chronos.presets.CPU_PRESET``, and ``paper``, ``ChronosConfig``'s defaults.
"""

import argparse
import contextlib
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import psutil
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_chronos.configuration_chronos import ChronosConfig
from lerobot_chronos.modeling_chronos import ChronosPolicy
from lerobot_chronos.presets import CPU_PRESET

# Transfer-cube sizes: 14 joint positions, a 7-d cube pose, 14 joint commands; one ALOHA top camera.
STATE_DIM, ENV_DIM, ACTION_DIM = 14, 7, 14
OBS_IMAGE_TOP = f"{OBS_IMAGES}.top"
IMAGE_SHAPE = (3, 480, 640)  # (C, H, W)

CHRONOS_SIZES = {"cpu": CPU_PRESET, "paper": {}}  # fields set over ChronosConfig's (paper-sized) defaults

WORK_DIR = Path("outputs/benchmarks")  # default place of the JSON of a run


def log(message: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


# --- Statistics ---------------------------------------------------------------------------------------


def median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def paired_ratio(a: list[float | None], b: list[float | None]) -> float | None:
    """Median over repeats of a[r] / b[r] (both measured in the same round-robin repeat)."""
    ratios = [x / y for x, y in zip(a, b, strict=False) if x is not None and y]
    return median(ratios)


def to_ms(seconds: float | None) -> float | None:
    return None if seconds is None else round(seconds * 1000, 3)


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95% Wilson score interval (z = 1.96) of a success rate of ``successes`` out of ``n``, as fractions."""
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def round_ratio(ratio: float | None) -> float | None:
    return None if ratio is None else round(ratio, 3)


def fmt(value, digits: int = 1) -> str:
    """A figure for the markdown tables: '–' for none, thousands without decimals."""
    if value is None:
        return "–"
    if isinstance(value, float):
        if abs(value) >= 1000:
            return f"{value:,.0f}"
        return f"{value:.{digits}f}"
    return str(value)


# --- Policies and observations ------------------------------------------------------------------------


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
    """Chronos of ``size`` (CHRONOS_SIZES) on the transfer-cube features; ``queue`` executes every chunk to its
    end (one chunk per chunk_size control steps) instead of temporal ensembling."""
    mode = dict(temporal_ensemble_coeff=None, n_action_steps=ChronosConfig.chunk_size) if queue else {}
    return ChronosConfig(
        input_features=input_features(with_image),
        output_features=output_features(),
        device="cpu",
        pretrained_backbone_weights=None,
        **{**CHRONOS_SIZES[size], **mode, **overrides},
    )


def make_chronos(with_image: bool, size: str, queue: bool) -> ChronosPolicy:
    torch.manual_seed(0)
    return ChronosPolicy(chronos_config(with_image, size, queue)).eval()


def n_params(policy) -> float:
    return sum(p.numel() for p in policy.parameters()) / 1e6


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
    except PackageNotFoundError:
        return None


def load_average() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


# --- Driver -------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Measurement:
    """One measurement: its flags, the run that returns its entries of the results JSON, and its part of the
    markdown report (rendered from the whole results of a run, so a saved JSON renders the same again)."""

    key: str  # its name for --skip; its run's main entry in the results
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], dict]
    report: Callable[[dict], list[str]]  # markdown lines; [] when the results hold none of its entries
    check: Callable[[argparse.Namespace], str | None] = lambda args: None  # what is wrong with the flags, if any


def main(module: str, title: str, description: str, measurements: list[Measurement], argv: list[str] | None = None):
    """``python -m <module>``: run ``measurements`` (all but the --skip ones), write every number to --out (JSON)
    and print the report (markdown) to stdout; progress goes to stderr. ``--render FILE.json`` re-prints the
    report of a saved run."""
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(prog=f"python -m {module}", description=description)
    parser.add_argument("--out", default=str(WORK_DIR / f"{module.rsplit('.', 1)[-1]}.json"), help="JSON output path")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads outside section 1")
    if len(measurements) > 1:
        parser.add_argument("--skip", nargs="*", default=[], choices=[m.key for m in measurements])
    for m in measurements:
        m.add_arguments(parser)
    parser.add_argument("--render", default=None, help="only re-render the markdown of a saved JSON")
    args = parser.parse_args(argv)
    for m in measurements:
        if problem := m.check(args):
            parser.error(problem)
    if args.render:
        with open(args.render) as f:
            print(report(title, measurements, json.load(f)))
        return

    torch.set_num_threads(args.threads)
    started = time.time()
    results: dict = {
        "machine": machine_info(args.threads),
        "command": " ".join([os.path.relpath(sys.executable), "-m", module, *argv]),
        "args": vars(args),
        "chronos_sizes": CHRONOS_SIZES,
        "load_start": load_average(),
    }
    for m in measurements:
        if m.key not in getattr(args, "skip", []):
            results.update(m.run(args))
    results["load_end"] = load_average()
    results["wall_s"] = time.time() - started
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
    print(report(title, measurements, results))


def report(title: str, measurements: list[Measurement], results: dict) -> str:
    m = results["machine"]
    threads = str(m["torch_threads"])
    if "latency" in results:
        interleaved = " and ".join(map(str, results["args"]["latency_threads"]))
        threads = f"{interleaved} interleaved in section 1, {m['torch_threads']} elsewhere"
    out = [f"# {title}", ""]
    out.append(
        f"Machine: {m['cpu_model']}, {m['logical_cores']} logical cores ({m['affinity_cores']} usable), "
        f"{m['memory_gib']} GiB RAM; torch {m['torch']}; `torch.set_num_threads`: {threads}; "
        f"lerobot {m['lerobot']}, diffusers {m['diffusers']}, Python {m['python']}; CUDA available: "
        f"{m['cuda_available']}."
    )
    out.append(
        f"Load average at start / end: {results['load_start']} / {results['load_end']} (the machine is shared; "
        f"candidates are interleaved round-robin and ratios are paired per repeat). Wall time of the run: "
        f"{results['wall_s']:.0f} s."
    )
    out.append(f"Command: `{results['command']}`")
    cpu = ", ".join(f"{k} {v}" for k, v in results["chronos_sizes"]["cpu"].items())
    out.append(
        f"Chronos sizes: cpu = `lerobot_chronos.presets.CPU_PRESET` ({cpu}); paper = `ChronosConfig`'s defaults."
    )
    out.append("")
    for measurement in measurements:
        out += measurement.report(results)
    return "\n".join(out)
