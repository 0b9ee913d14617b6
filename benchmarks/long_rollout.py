"""Numerics of a 10,000-step rollout: one Chronos policy stepped closed-loop in the transfer-cube env (state only,
temporal ensembling, a chunk generated every step) for --rollout-steps control steps in one episode, without a
reset. Reported: any NaN or inf (actions every step, SSM state at every sample), the norm of every SSM layer's
recurrent state h_t over time (it must stay bounded, not grow), select_action latency at the start and the end,
and the process's resident memory over time (it must stay flat).

    .venv/bin/python -m benchmarks.long_rollout --rollout-steps 10000 --out benchmarks/results/long_rollout.json \\
        > benchmarks/results/long_rollout.md

The policy is the CPU preset, randomly initialised (seed 0), fed the env's raw observations: the numerics of the
recurrence are under test, not the task. The env's episode cap is raised to the rollout's length.
"""

import time

import gymnasium as gym
import numpy as np
import psutil
import torch
from lerobot.envs.utils import preprocess_observation

from benchmarks import common
from lerobot_chronos.sim.env_configs import GYM_ID


def layer_norms(policy) -> tuple[list[float], list[float]]:
    """Frobenius norm of every SSM layer's h_t and of its conv-input state (batch row 0)."""
    states = policy.ssm_state
    return ([float(c.ssm_state[0].norm()) for c in states], [float(c.conv_state[0].norm()) for c in states])


def run(args) -> dict:
    steps, every = args.rollout_steps, args.rollout_sample_every
    common.log(f"long rollout: {steps} control steps in {GYM_ID} (transfer_cube), a sample every {every}")
    policy = common.make_chronos(False, "cpu", queue=False)
    env = gym.make(GYM_ID, task="transfer_cube", max_episode_steps=steps)
    process = psutil.Process()
    observation, _ = env.reset(seed=0)
    torch.manual_seed(0)
    latencies, samples, non_finite = [], [], []
    with torch.inference_mode():
        for t in range(1, steps + 1):
            batch = preprocess_observation({k: v[None] for k, v in observation.items()})
            start = time.perf_counter()
            action = policy.select_action(batch)
            latencies.append(time.perf_counter() - start)
            if not bool(torch.isfinite(action).all()):
                non_finite.append({"t": t, "what": "action"})
            if t == 1 or t % every == 0:
                h, conv = layer_norms(policy)
                if not all(np.isfinite(h + conv)):
                    non_finite.append({"t": t, "what": "ssm state"})
                samples.append({"t": t, "h_norm": [round(x, 4) for x in h], "conv_norm": [round(x, 4) for x in conv],
                                "rss_mb": round(process.memory_info().rss / 2**20, 1)})
            observation, _, terminated, truncated, _ = env.step(action[0].numpy())
            if (terminated or truncated) and t < steps:
                raise RuntimeError(f"The env ended the episode at step {t} of {steps}.")
    window = args.rollout_window
    early, late = latencies[10 : 10 + window], latencies[-window:]
    h_by_layer = np.array([s["h_norm"] for s in samples])  # (samples, layers)
    half = len(samples) // 2
    rss = [s["rss_mb"] for s in samples]
    return {"rollout": {
        "steps": steps,
        "sample_every": every,
        "non_finite": non_finite,
        "early_ms": common.to_ms(common.median(early)),
        "late_ms": common.to_ms(common.median(late)),
        "late_over_early": round(common.median(late) / common.median(early), 3),
        "window_calls": window,
        "h_norm_max_first_half": [round(float(x), 4) for x in h_by_layer[:half].max(0)],
        "h_norm_max_second_half": [round(float(x), 4) for x in h_by_layer[half:].max(0)],
        "rss_mb_first_sample": rss[0], "rss_mb_max": max(rss), "rss_mb_last": rss[-1],
        "samples": samples,
    }}


def report(results: dict) -> list[str]:
    if "rollout" not in results:
        return []
    r = results["rollout"]
    out = [f"## {r['steps']}-step rollout", ""]
    out.append(f"NaN or inf: {'none' if not r['non_finite'] else r['non_finite'][:5]}.")
    out.append(f"select_action median latency: {r['early_ms']} ms at t = 11-{10 + r['window_calls']}, "
               f"{r['late_ms']} ms over the last {r['window_calls']} steps ({r['late_over_early']}x).")
    out.append(f"Resident memory: {r['rss_mb_first_sample']} MB at t = 1, at most {r['rss_mb_max']} MB, "
               f"{r['rss_mb_last']} MB at the end.")
    out.append("")
    layers = len(r["h_norm_max_first_half"])
    out.append("| t | " + " | ".join(f"layer {i} norm of h_t" for i in range(layers)) + " | RSS (MB) |")
    out.append("|---:|" + "---:|" * (layers + 1))
    shown = r["samples"][:: max(1, len(r["samples"]) // 20)]
    for s in shown:
        out.append(f"| {s['t']} | " + " | ".join(f"{x:.3f}" for x in s["h_norm"]) + f" | {s['rss_mb']} |")
    out.append("")
    out.append("Largest norm of h_t per layer, first half of the samples: "
               f"{r['h_norm_max_first_half']}; second half: {r['h_norm_max_second_half']}.")
    out.append("")
    return out


def add_arguments(parser) -> None:
    parser.add_argument("--rollout-steps", type=int, default=10_000)
    parser.add_argument("--rollout-sample-every", type=int, default=100)
    parser.add_argument("--rollout-window", type=int, default=500, help="steps in each latency median")


MEASUREMENT = common.Measurement(
    "rollout", add_arguments, run, report,
    check=lambda a: None if a.rollout_steps >= 2 * a.rollout_window + 10 else "--rollout-steps must exceed "
    "2 x --rollout-window + 10",
)


def main(argv: list[str] | None = None) -> None:
    common.main("benchmarks.long_rollout", "Chronos over a 10,000-step rollout", __doc__, [MEASUREMENT], argv)


if __name__ == "__main__":
    main()
