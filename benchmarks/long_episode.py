"""Chronos ``select_action`` latency at episode step t ~ 10 vs t ~ 2000 (state only, temporal ensembling): it
must stay flat, O(1) per control step, since the SSM carries the history in a fixed-size state.

    .venv/bin/python -m benchmarks.long_episode --flat-steps 2000
"""

import copy
from time import perf_counter

import torch

from benchmarks import common


def run(args) -> dict:
    """One episode of --flat-steps calls, every call timed. A second copy of the policy, reset every 20 calls
    (so always near t = 10), is called alternately with it: a same-moment reference that cancels the machine's
    load drift."""
    common.log(f"flat latency: {args.flat_steps} select_action calls, Chronos {args.flat_size} config, state only")
    obs = common.observation(with_image=False)
    policy = common.make_chronos(False, args.flat_size, queue=False)
    fresh = copy.deepcopy(policy)
    with torch.inference_mode():
        for p in (policy, fresh):  # warm-up, then a fresh episode
            p.select_action(dict(obs))
            p.reset()
        times, fresh_times = [], []
        for t in range(1, args.flat_steps + 1):
            start = perf_counter()
            policy.select_action(dict(obs))
            times.append(perf_counter() - start)
            if (t - 1) % 20 == 0:
                fresh.reset()
            start = perf_counter()
            fresh.select_action(dict(obs))
            fresh_times.append(perf_counter() - start)
    half = args.flat_window // 2
    early = slice(10 - half - 1, 10 + half)  # calls t = 10 - half .. 10 + half (1-based)
    late = slice(args.flat_steps - 2 * half - 1, args.flat_steps)  # the last 2 half + 1 calls
    median = common.median
    early_ms, late_ms = median(times[early]) * 1000, median(times[late]) * 1000
    fresh_early_ms, fresh_late_ms = median(fresh_times[early]) * 1000, median(fresh_times[late]) * 1000
    bucket = max(1, args.flat_steps // 10)
    buckets = [
        {"t_from": i + 1, "t_to": min(i + bucket, args.flat_steps), "median_ms": common.to_ms(median(times[i : i + bucket]))}
        for i in range(0, args.flat_steps, bucket)
    ]
    return {"flat": {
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
    }}


def report(results: dict) -> list[str]:
    if "flat" not in results:
        return []
    f = results["flat"]
    fmt = common.fmt
    return [
        f"## 2. Chronos latency vs episode step ({f['config']} config, state only, temporal ensembling, "
        f"{f['threads']} thread(s))",
        "",
        "| window | this episode (ms) | fresh copy at t <= 20, same moment (ms) |",
        "|---|---:|---:|",
        f"| t = {f['early_window_t'][0]}..{f['early_window_t'][1]} | {fmt(f['early_ms'], 2)} | "
        f"{fmt(f['fresh_early_ms'], 2)} |",
        f"| t = {f['late_window_t'][0]}..{f['late_window_t'][1]} | {fmt(f['late_ms'], 2)} | "
        f"{fmt(f['fresh_late_ms'], 2)} |",
        "",
        f"t~{f['steps']} vs a t<=20 copy at the same moment: **{f['late_over_fresh_same_moment']:.3f}** (flat if "
        f"within 1.2). Ratio of the two windows of this episode, t~{f['steps']} / t~10: {f['late_over_early']:.3f} "
        f"(exposed to the load drift between the two moments); load-corrected, (late / fresh late) / (early / "
        f"fresh early): {f['late_over_early_load_corrected']:.3f}. Medians per {f['buckets'][0]['t_to']} steps: "
        + ", ".join(fmt(b["median_ms"], 2) for b in f["buckets"]) + " ms.",
        "",
    ]


def add_arguments(p) -> None:
    p.add_argument("--flat-steps", type=int, default=2000)
    p.add_argument("--flat-window", type=int, default=11, help="calls per window (odd)")
    p.add_argument("--flat-size", default="cpu", choices=list(common.CHRONOS_SIZES))


def check(args) -> str | None:
    if args.flat_window % 2 == 0 or args.flat_window < 1:
        return f"--flat-window must be odd, got {args.flat_window}"
    if args.flat_steps < 10 + args.flat_window:
        return f"--flat-steps must be at least {10 + args.flat_window}, got {args.flat_steps}"
    return None


MEASUREMENT = common.Measurement("flat", add_arguments, run, report, check)


def main(argv: list[str] | None = None) -> None:
    common.main(__spec__.name, "Chronos latency over a long episode on CPU", __doc__.split("\n\n")[0], [MEASUREMENT], argv)


if __name__ == "__main__":
    main()
